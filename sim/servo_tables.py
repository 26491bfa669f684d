"""Servo control tables as data: registers, model numbers, resolution, speed, byte order.

`MODELS[name]` is a `ServoModel`; `model.reg("goal_position")` gives a `Register` (address, size,
default, access, EEPROM or RAM). Register names are shared across vendors where the meaning is shared
(`goal_position`, `present_position`, `torque_enable`, `return_delay`, `status_return_level`, ...), so
drivers and the emulator look them up by name, never by vendor branch.

Sources (transcribed by hand; values in brackets are this emulator's choice where a datasheet is silent):
- ROBOTIS e-manual control tables and specifications: XL430-W250 (model 1060; no-load 57 rev/min at
  11.1 V, the recommended voltage), XM430-W350 (1020; 46 rev/min at 12 V), XM430-W210 (1030, firmware 38
  as in the e-manual's Protocol 2.0 ping example; 77 rev/min at 12 V; kept as the golden-test model),
  XL330-M288 (1200; 103 rev/min at 5 V), AX-12A (12; 59 rev/min at 12 V; 1024 ticks over 300°).
- Feetech STS3215 memory table (model 777, little-endian, 4096 ticks/turn, sign-magnitude bit 15 on
  position and speed, bit 10 on load, bit 11 on the offset; no-load 0.222 s/60° at 7.4 V = 45 rev/min).
- Feetech SCS0009 (model 1284, big-endian, 1024 ticks over 300°). Its speed (0.15 s/60° at 6 V) is
  [unverified]: no primary datasheet was at hand.
Firmware numbers other than the XM430-W210's are [illustrative].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

RPM = 2.0 * math.pi / 60.0  # rad/s per rev/min


@dataclass(frozen=True)
class Register:
    """One control-table entry. `access` is "R" or "RW"; `eeprom` entries are the persistent area."""

    name: str
    addr: int
    size: int
    default: int = 0
    access: str = "RW"
    eeprom: bool = False
    sign_bit: int | None = None  # sign-magnitude bit (Feetech); None: unsigned or two's complement
    signed: bool = False  # two's complement (Dynamixel X velocity, load, positions)
    valid: range | frozenset[int] | None = None  # values a wire write may store (else a range error); None: any


@dataclass(frozen=True)
class ServoModel:
    """A servo model. Positions: `ticks_per_turn` counts per 2π rad, valid counts `position_min..max`."""

    name: str
    protocol: str  # "2.0" | "1.0" | "sts" | "scs"
    model_number: int
    firmware: int
    endian: str  # "little" | "big"
    ticks_per_turn: float  # 4096 for X and STS; 1024 * 360/300 = 1228.8 for AX-12A and SCS0009
    position_min: int
    position_max: int
    max_speed_rad_s: float  # no-load speed (see module docstring for the source)
    velocity_unit_rad_s: float  # one LSB of the goal/profile/present velocity registers
    accel_unit_rad_s2: float  # one LSB of the acceleration register; 0 = no acceleration register
    registers: tuple[Register, ...]
    baud_codes: dict[int, int] = field(default_factory=dict)  # register value → bits per second
    offset_sign: int = 0  # present = physical + offset_sign * homing_offset (0: no offset register)
    aliases: dict[str, str] = field(default_factory=dict)
    # Firmware rules where the models differ: the emulator reads these, never the protocol or vendor.
    # (Feetech's Lock only stops saving to flash: its EEPROM writes apply, so it sets neither EEPROM rule.)
    eeprom_torque_lock: bool = False  # EEPROM writes refused (access error) while torque is on: Dynamixel 2.0
    eeprom_lock_register: bool = False  # EEPROM writes refused (range error) while Lock is 1: AX-12A
    clamps_goal: bool = False  # a goal outside the position limits is clamped silently (Feetech), not refused
    position_mode: int = 0  # the Operating Mode value of position control (a model without the register: always)
    zero_limits_wheel: bool = False  # both position limits 0 select wheel mode, velocity control (AX-12A, SCS)
    present_saturates: bool = False  # present position held in position_min..max (the 300° pots: AX, SCS)
    present_velocity_max: int | None = None  # |present velocity| register cap (AX-12A: 1023 + direction bit)
    # Indirect addressing (X series): blocks of (first Indirect Address, first Indirect Data, count); Indirect
    # Data k reads and writes the byte whose address Indirect Address k holds.
    indirect: tuple[tuple[int, int, int], ...] = ()
    # Boot time: after a reboot, factory reset or power cycle the servo answers nothing for this long (bus
    # clock). X: 0.4 s, measured on XC330 (github.com/ROBOTIS-GIT/emanual issue 1698: the status comes at
    # once, then ~0.4 s of silence; ROBOTIS declined to document it) and applied to every X model [choice];
    # AX-12A and Feetech publish nothing either: the same 0.4 s [choice].
    boot_s: float = 0.4
    # Fast Sync Read (0x8A) and Fast Bulk Read (0x9A): the lowest firmware that knows them (e-manual,
    # Protocol 2.0, "Fast Sync Read (0x8A)": X430/540 Fw v45 or above, X330 Fw v46 or above, 2XL/2XC
    # not); None: never. An older servo takes them for an unknown instruction (broadcast: no answer).
    fast_read_firmware: int | None = None
    # A goal-position write with torque off turns torque on (Feetech): Feetech's / Waveshare's SCServo
    # examples (SMS_STS WritePos, RegWritePos, SyncWritePos: "passed the test in ST3215 Servo") write goals
    # without ever enabling torque and move; Torque Enable powers up 0 (memory table initial value). That
    # it then reads 1 is this emulator's inference; SCS0009 by analogy [choice].
    goal_enables_torque: bool = False
    # Feetech STS Torque Enable (40), memory table 2.3: 0 off, 1 on, 2 damping (no position control: the
    # horn is held by the shorted motor, not driven), 128 "set the present position as the middle": a command
    # that rewrites the offset so present position reads 2048, not a torque state (40 keeps its value)
    damping_value: int | None = None
    middle_command: int | None = None
    # Feetech Lock (55): with Lock 0 an EEPROM write is saved to flash; with Lock 1 (power-up) it applies
    # but a power cycle brings back what flash holds (memory table 2.3, "Lock flag")
    lock_saves_eeprom: bool = False
    # STS Phase (18) bits 2 and 3 (memory table 3.1): bit 2 the speed unit (1: 0.0146 rev/min = 1 step/s;
    # 0: 0.732 rev/min = 50 steps/s), bit 3 whether goal speed 0 means full speed (1) or stop (0)
    phase_speed_bits: bool = False
    # Velocity control: the Operating Mode value (X 1, STS 1 "wheel") and the register of its goal; the
    # multi-turn position mode (X 4, extended position: goal within ±multi_turn_ticks, no position limits);
    # STS: both position limits 0 in position mode select multi-turn (memory table 2.2, angle limits)
    velocity_mode: int | None = None
    velocity_goal: str = "goal_velocity"
    multi_turn_mode: int | None = None
    multi_turn_ticks: int = 0
    zero_limits_multi_turn: bool = False
    # present position wraps into one turn in velocity mode (STS: single-turn angle feedback, Phase bit 4 = 0)
    single_turn_feedback: bool = False

    def __post_init__(self):
        object.__setattr__(self, "_by_name", {r.name: r for r in self.registers})
        object.__setattr__(self, "_by_addr", {r.addr: r for r in self.registers})

    @property
    def rad_per_tick(self) -> float:
        return 2.0 * math.pi / self.ticks_per_turn

    @property
    def range_rad(self) -> float:
        """Angle spanned by position_min..position_max."""
        return (self.position_max - self.position_min + 1) * self.rad_per_tick

    @property
    def table_size(self) -> int:
        return max(r.addr + r.size for r in self.registers)

    @property
    def max_speed_ticks_s(self) -> float:
        return self.max_speed_rad_s / self.rad_per_tick

    def has(self, name: str) -> bool:
        return self.aliases.get(name, name) in self._by_name

    def reg(self, name: str) -> Register:
        """The register called `name` (KeyError naming the model if it has none)."""
        try:
            return self._by_name[self.aliases.get(name, name)]
        except KeyError:
            raise KeyError(f"{self.name} has no register {name!r}") from None

    def at(self, addr: int) -> Register | None:
        """The register starting at `addr`, or None."""
        return self._by_addr.get(addr)

    def baud_code(self, baud: int) -> int | None:
        for code, bps in self.baud_codes.items():
            if bps == baud:
                return code
        return None


def _r(name, addr, size, default=0, access="RW", eeprom=False, **kw) -> Register:
    return Register(name, addr, size, default, access, eeprom, **kw)


# --- Dynamixel X series, Protocol 2.0 ------------------------------------------------------------------

X_BAUD = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}
XL330_BAUD = {k: v for k, v in X_BAUD.items() if k <= 6}  # e-manual baudrate_2: XL330 0-6, up to 4 Mbps
#: Operating Mode values per model (e-manual operating_mode_xl / opmode_six_2): XL430 has no current modes
XL430_MODES = frozenset({1, 3, 4, 16})
XM_MODES = frozenset({0, 1, 3, 4, 5, 16})
#: Indirect Address k holds an address (initially Indirect Data k's own) in the RAM area, 64 up to the
#: table's end (EEPROM can't be assigned); e-manual RAM tables and control_table_indirect_data.md:
#: X430 (XL430-W250, XM430-W350/W210): Address 1-28 at 168-223, Data 1-28 at 224-251, 29-56 at 578-633
#: and 634-661; XL330-M288: Address 1-20 at 168-207, Data 1-20 at 208-227.
X430_INDIRECT = ((168, 224, 28), (578, 634, 28))
XL330_INDIRECT = ((168, 208, 20),)


def _x_indirect(blocks: tuple[tuple[int, int, int], ...]) -> list[Register]:
    ram = range(64, blocks[-1][1] + blocks[-1][2])
    regs = []
    for first_addr, first_data, count in blocks:
        k0 = len(regs) // 2
        for i in range(count):
            regs += [_r(f"indirect_address_{k0 + i + 1}", first_addr + 2 * i, 2, first_data + i, valid=ram),
                     _r(f"indirect_data_{k0 + i + 1}", first_data + i, 1, 0)]
    return regs


def _x_table(model_number: int, velocity_limit: int, current: bool, modes: frozenset[int],
             bauds: dict[int, int], indirect: tuple[tuple[int, int, int], ...]) -> tuple[Register, ...]:
    """X-series control table; `current`: XM/XL330 (current registers) vs XL430 (load register).
    `valid`: the Range column of the e-manual table (XL430-W250, XM430-W350, XL330-M288), where the four
    models agree; Goal Position's range (the position limits) is the data-limit check in servo.py."""
    e = dict(eeprom=True)
    bit = range(2)
    regs = [
        _r("model_number", 0, 2, model_number, "R", **e),
        _r("model_information", 2, 4, 0, "R", **e),
        _r("firmware", 6, 1, 0, "R", **e),
        _r("id", 7, 1, 1, valid=range(253), **e),
        _r("baud_rate", 8, 1, 1, valid=frozenset(bauds), **e),
        _r("return_delay", 9, 1, 250, valid=range(255), **e),
        _r("drive_mode", 10, 1, 0, **e),
        _r("operating_mode", 11, 1, 3, valid=modes, **e),
        _r("secondary_id", 12, 1, 255, **e),
        _r("protocol_type", 13, 1, 2, valid=range(1, 3), **e),
        _r("homing_offset", 20, 4, 0, signed=True, valid=range(-1_044_479, 1_044_480), **e),
        _r("moving_threshold", 24, 4, 10, valid=range(1024), **e),
        _r("temperature_limit", 31, 1, 72 if not current else 80, valid=range(101), **e),
        _r("max_voltage_limit", 32, 2, 140, **e),
        _r("min_voltage_limit", 34, 2, 60, **e),
        _r("pwm_limit", 36, 2, 885, valid=range(886), **e),
        _r("velocity_limit", 44, 4, velocity_limit, **e),
        _r("max_position_limit", 48, 4, 4095, valid=range(4096), **e),
        _r("min_position_limit", 52, 4, 0, valid=range(4096), **e),
        _r("startup_configuration", 60, 1, 0, **e),
        _r("shutdown", 63, 1, 52, **e),
        _r("torque_enable", 64, 1, 0, valid=bit),
        _r("led", 65, 1, 0, valid=bit),
        _r("status_return_level", 68, 1, 2, valid=range(3)),
        _r("registered_instruction", 69, 1, 0, "R"),
        _r("hardware_error_status", 70, 1, 0, "R"),
        _r("velocity_i_gain", 76, 2, 1000),
        _r("velocity_p_gain", 78, 2, 100),
        _r("position_d_gain", 80, 2, 4000 if not current else 0),
        _r("position_i_gain", 82, 2, 0),
        _r("position_p_gain", 84, 2, 640 if not current else 800),
        _r("feedforward_2nd_gain", 88, 2, 0),
        _r("feedforward_1st_gain", 90, 2, 0),
        _r("bus_watchdog", 98, 1, 0, valid=range(128)),  # 1-127 arm it, 0 disarms (and clears 0xFF)
        _r("goal_pwm", 100, 2, 885, signed=True),
        _r("goal_velocity", 104, 4, 0, signed=True),
        _r("profile_acceleration", 108, 4, 0, valid=range(32768)),
        _r("profile_velocity", 112, 4, 0, valid=range(32768)),
        _r("goal_position", 116, 4, 0, signed=True),
        _r("realtime_tick", 120, 2, 0, "R"),
        _r("moving", 122, 1, 0, "R"),
        _r("moving_status", 123, 1, 0, "R"),
        _r("present_pwm", 124, 2, 0, "R", signed=True),
        _r("present_current" if current else "present_load", 126, 2, 0, "R", signed=True),
        _r("present_velocity", 128, 4, 0, "R", signed=True),
        _r("present_position", 132, 4, 0, "R", signed=True),
        _r("velocity_trajectory", 136, 4, 0, "R", signed=True),
        _r("position_trajectory", 140, 4, 0, "R", signed=True),
        _r("present_voltage", 144, 2, 120, "R"),
        _r("present_temperature", 146, 1, 32, "R"),
        *_x_indirect(indirect),
    ]
    if current:
        regs += [_r("current_limit", 38, 2, 1193, **e), _r("goal_current", 102, 2, 1193, signed=True)]
    return tuple(sorted(regs, key=lambda r: r.addr))


def _x_model(name, number, firmware, rpm, velocity_limit, current, modes, bauds=X_BAUD,
             indirect=X430_INDIRECT, fast_read_firmware=45) -> ServoModel:
    return ServoModel(
        name=name, protocol="2.0", model_number=number, firmware=firmware, endian="little",
        ticks_per_turn=4096, position_min=0, position_max=4095,
        max_speed_rad_s=rpm * RPM, velocity_unit_rad_s=0.229 * RPM,
        accel_unit_rad_s2=214.577 * RPM / 60.0,  # 214.577 rev/min² per LSB
        registers=_x_table(number, velocity_limit, current, modes, bauds, indirect), baud_codes=bauds,
        offset_sign=+1,
        aliases={"present_load": "present_current"} if current else {},
        eeprom_torque_lock=True, position_mode=3, indirect=indirect,
        # e-manual Operating Mode: 1 velocity control (Goal Velocity 104), 4 extended position (multi-turn,
        # Goal Position -1 048 575 ~ 1 048 575, the position limits unused)
        velocity_mode=1, multi_turn_mode=4, multi_turn_ticks=1_048_575, fast_read_firmware=fast_read_firmware,
    )


# --- Dynamixel AX-12A, Protocol 1.0 ---------------------------------------------------------------------

AX_BAUD = {1: 1_000_000, 3: 500_000, 4: 400_000, 7: 250_000, 9: 200_000, 16: 115200, 34: 57600, 103: 19200, 207: 9600}

#: `valid`: the value ranges of the AX-12A e-manual's register descriptions (outside: the range error bit)
_AX_TABLE = tuple(
    _r(*row[:5], eeprom=row[1] < 24, **(row[5] if len(row) > 5 else {}))  # EEPROM: below 24
    for row in [
        ("model_number", 0, 2, 12, "R"),
        ("firmware", 2, 1, 0, "R"),
        ("id", 3, 1, 1, "RW", {"valid": range(254)}),
        ("baud_rate", 4, 1, 1, "RW"),
        ("return_delay", 5, 1, 250, "RW", {"valid": range(255)}),
        ("min_position_limit", 6, 2, 0, "RW", {"valid": range(1024)}),  # CW angle limit
        ("max_position_limit", 8, 2, 1023, "RW", {"valid": range(1024)}),  # CCW angle limit
        ("temperature_limit", 11, 1, 70, "RW"),
        ("min_voltage_limit", 12, 1, 60, "RW"),
        ("max_voltage_limit", 13, 1, 140, "RW"),
        ("max_torque", 14, 2, 1023, "RW", {"valid": range(1024)}),
        ("status_return_level", 16, 1, 2, "RW", {"valid": range(3)}),
        ("alarm_led", 17, 1, 36, "RW"),
        ("shutdown", 18, 1, 36, "RW"),
        ("torque_enable", 24, 1, 0, "RW", {"valid": range(2)}),
        ("led", 25, 1, 0, "RW", {"valid": range(2)}),
        ("cw_compliance_margin", 26, 1, 1, "RW"),
        ("ccw_compliance_margin", 27, 1, 1, "RW"),
        ("cw_compliance_slope", 28, 1, 32, "RW"),
        ("ccw_compliance_slope", 29, 1, 32, "RW"),
        ("goal_position", 30, 2, 0, "RW", {"valid": range(1024)}),
        # "moving speed": 0.111 rev/min per LSB; joint mode 0-1023, 0 = no limit; wheel mode 0-1023 CCW,
        # 1024-2047 CW (bit 10 the direction)
        ("goal_speed", 32, 2, 0, "RW", {"valid": range(-1023, 1024), "sign_bit": 10}),  # raw 0-2047
        ("torque_limit", 34, 2, 1023, "RW", {"valid": range(1024)}),
        ("present_position", 36, 2, 0, "R"),
        ("present_velocity", 38, 2, 0, "R", {"sign_bit": 10}),  # bit 10: CW direction
        ("present_load", 40, 2, 0, "R", {"sign_bit": 10}),
        ("present_voltage", 42, 1, 120, "R"),
        ("present_temperature", 43, 1, 32, "R"),
        ("registered_instruction", 44, 1, 0, "R"),
        ("moving", 46, 1, 0, "R"),
        ("lock", 47, 1, 0, "RW", {"valid": range(2)}),
        ("punch", 48, 2, 32, "RW", {"valid": range(1024)}),
    ]
)


# --- Feetech STS / SCS -----------------------------------------------------------------------------------

# Feetech STS memory table, Baud Rate (6): 0-7 = 1 M, 500 k, 250 k, 128 k, 115 200, 76 800, 57 600, 38 400
# (the STS3215 datasheet: 38 400 bps to 1 Mbps)
STS_BAUD = {0: 1_000_000, 1: 500_000, 2: 250_000, 3: 128_000, 4: 115200, 5: 76800, 6: 57600, 7: 38400}


def _feetech_table(number: int, sts: bool) -> tuple[Register, ...]:
    e = dict(eeprom=True)
    pos_sign = {"sign_bit": 15} if sts else {}
    regs = [
        _r("firmware", 0, 1, 0, "R", **e),  # firmware major
        _r("firmware_minor", 1, 1, 0, "R", **e),
        _r("model_number", 3, 2, number, "R", **e),
        _r("id", 5, 1, 1, **e),
        _r("baud_rate", 6, 1, 0, **e),
        _r("return_delay", 7, 1, 0, **e),
        _r("status_return_level", 8, 1, 1, **e),  # 0: answer only ping and read; 1: answer all
        _r("min_position_limit", 9, 2, 0, **e),
        _r("max_position_limit", 11, 2, 4095 if sts else 1023, **e),
        _r("temperature_limit", 13, 1, 70, **e),
        _r("max_voltage_limit", 14, 1, 80 if sts else 90, **e),
        _r("min_voltage_limit", 15, 1, 40, **e),
        _r("max_torque", 16, 2, 1000, **e),
        _r("phase", 18, 1, 12 if sts else 0, **e),
        _r("unloading_condition", 19, 1, 44 if sts else 37, **e),
        _r("led_alarm_condition", 20, 1, 47 if sts else 37, **e),
        _r("p_coefficient", 21, 1, 32 if sts else 15, **e),
        _r("d_coefficient", 22, 1, 32 if sts else 0, **e),
        _r("i_coefficient", 23, 1, 0, **e),
        _r("minimum_startup_force", 24, 2, 16, **e),
        _r("cw_dead_zone", 26, 1, 1, **e),
        _r("ccw_dead_zone", 27, 1, 1, **e),
        _r("torque_enable", 40, 1, 0, valid=frozenset({0, 1, 2, 128}) if sts else range(2)),
        _r("acceleration", 41, 1, 0),  # STS: 100 ticks/s² per LSB, 0 = no limit
        _r("goal_position", 42, 2, 0, **pos_sign),
        _r("goal_time", 44, 2, 0),
        _r("goal_speed", 46, 2, 0, sign_bit=15),  # ticks/s, 0 = no limit
        _r("present_position", 56, 2, 0, "R", **pos_sign),
        _r("present_velocity", 58, 2, 0, "R", sign_bit=15),
        _r("present_load", 60, 2, 0, "R", sign_bit=10),
        _r("present_voltage", 62, 1, 74 if sts else 60, "R"),
        _r("present_temperature", 63, 1, 30, "R"),
        _r("registered_instruction", 64, 1, 0, "R"),
        _r("status", 65, 1, 0, "R"),
        _r("moving", 66, 1, 0, "R"),
    ]
    if sts:
        # the rest of the STS memory table (Feetech "Magnetic Encoder STS Servo - Memory Table", 2.1-2.5;
        # the addresses as Feetech's SMS_STS.h and lerobot's STS_SMS_SERIES_CONTROL_TABLE list them):
        # version bytes 2-4, the speed loop (37-39), and the factory parameters 80-86 (read-write, kept in
        # EEPROM; their initial values are not published: [illustrative], see docs/emulated-bus.md)
        regs += [
            _r("end", 2, 1, 0, "R", **e),  # 0: little-endian storage
            _r("protection_current", 28, 2, 500, **e),
            _r("angular_resolution", 30, 1, 1, **e),
            _r("homing_offset", 31, 2, 0, sign_bit=11, **e),
            _r("operating_mode", 33, 1, 0, valid=range(4), **e),  # 0 position, 1 wheel, 2 PWM, 3 step
            _r("protective_torque", 34, 1, 20, **e),
            _r("protection_time", 35, 1, 200, **e),
            _r("overload_torque", 36, 1, 80, **e),
            _r("speed_p_coefficient", 37, 1, 10, **e),
            _r("overcurrent_protection_time", 38, 1, 200, **e),
            _r("speed_i_coefficient", 39, 1, 200, **e),
            _r("torque_limit", 48, 2, 1000),
            _r("lock", 55, 1, 1),  # the memory table's initial value
            _r("present_current", 69, 2, 0, "R", sign_bit=15),
            _r("moving_threshold", 80, 1, 1, **e),
            _r("dts", 81, 1, 20, **e),  # ms
            _r("speed_unit_factor", 82, 1, 50, **e),
            _r("hts", 83, 1, 0, **e),  # ns; 0 below firmware 2.54
            _r("maximum_speed_limit", 84, 1, 254, **e),
            _r("maximum_acceleration", 85, 1, 254, **e),
            _r("acceleration_multiplier", 86, 1, 0, **e),
        ]
    else:
        regs += [
            _r("protective_torque", 37, 1, 20, **e),
            _r("protection_time", 38, 1, 200, **e),
            _r("lock", 48, 1, 0),
        ]
    return tuple(sorted(regs, key=lambda r: r.addr))


def _all() -> dict[str, ServoModel]:
    models = [
        _x_model("XL430-W250", 1060, 46, 57.0, 265, current=False, modes=XL430_MODES),
        _x_model("XM430-W350", 1020, 46, 46.0, 200, current=True, modes=XM_MODES),
        _x_model("XM430-W210", 1030, 38, 77.0, 330, current=True, modes=XM_MODES),
        _x_model("XL330-M288", 1200, 46, 103.0, 445, current=True, modes=XM_MODES, bauds=XL330_BAUD,
                 indirect=XL330_INDIRECT, fast_read_firmware=46),
        ServoModel(
            name="AX-12A", protocol="1.0", model_number=12, firmware=24, endian="little",
            ticks_per_turn=1024 * 360 / 300, position_min=0, position_max=1023,
            max_speed_rad_s=59.0 * RPM, velocity_unit_rad_s=0.111 * RPM, accel_unit_rad_s2=0.0,
            registers=_AX_TABLE, baud_codes=AX_BAUD, eeprom_lock_register=True, zero_limits_wheel=True,
            velocity_goal="goal_speed", single_turn_feedback=True,
            present_saturates=True, present_velocity_max=1023,
        ),
        ServoModel(
            name="STS3215", protocol="sts", model_number=777, firmware=3, endian="little",
            ticks_per_turn=4096, position_min=0, position_max=4095,
            max_speed_rad_s=(math.pi / 3) / 0.222, velocity_unit_rad_s=2 * math.pi / 4096,
            accel_unit_rad_s2=100 * 2 * math.pi / 4096,
            registers=_feetech_table(777, sts=True), baud_codes=STS_BAUD, offset_sign=-1,
            clamps_goal=True, goal_enables_torque=True, damping_value=2, middle_command=128,
            lock_saves_eeprom=True, phase_speed_bits=True, velocity_mode=1, velocity_goal="goal_speed",
            zero_limits_multi_turn=True, multi_turn_ticks=32767, single_turn_feedback=True,
        ),
        ServoModel(
            name="SCS0009", protocol="scs", model_number=1284, firmware=1, endian="big",
            ticks_per_turn=1024 * 360 / 300, position_min=0, position_max=1023,
            max_speed_rad_s=(math.pi / 3) / 0.15, velocity_unit_rad_s=2 * math.pi / (1024 * 360 / 300),
            accel_unit_rad_s2=0.0,
            registers=_feetech_table(1284, sts=False), baud_codes=STS_BAUD,
            clamps_goal=True, zero_limits_wheel=True, present_saturates=True, goal_enables_torque=True,
        ),
    ]
    return {m.name: m for m in models}


MODELS: dict[str, ServoModel] = _all()


def model_by_number(protocol: str, model_number: int) -> ServoModel | None:
    """The model speaking `protocol` with this model number, or None."""
    for m in MODELS.values():
        if m.protocol == protocol and m.model_number == model_number:
            return m
    return None
