"""Servo models as data: control-table addresses, sizes, resolution, model numbers and speeds.

Vendor differences live here, not in code paths. Each register is `(address, size_bytes)`; `None` where
the model has no such register. Sources: ROBOTIS e-manual (XL430-W250, XM430-W350, XL330-M288,
AX-12A) and the Feetech STS/SCS manuals. `tests/test_drivers_models.py` checks this table against the
emulated bus's own (`poda_hw.sim.servo_tables`), an independent transcription of the same datasheets.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

Reg = tuple[int, int]


@dataclass(frozen=True)
class ServoModel:
    """One servo model. Angles: `ticks` encoder counts span `range_deg` from `min_tick`, `centre_ticks`
    is 0 rad. A hobby PWM servo (protocol "pwm") has no registers: its ticks are µs of pulse width."""

    name: str
    protocol: str  # "2.0" | "1.0" (Dynamixel) | "sts" | "scs" (Feetech) | "lx16a" (HiWonder) | "pwm"
    model_number: int
    ticks: int  # counts over range_deg (4096 over 360°, 1024 over 300°)
    range_deg: float
    centre_ticks: int
    wraps: bool  # True: a full-turn sensor whose count wraps 4095 → 0; False: a dead zone
    max_speed_rad_s: float  # no-load speed at the rated voltage
    model_number_reg: Reg | None = None  # every register: None on a hobby PWM servo (no registers)
    firmware: Reg | None = None
    return_delay: Reg | None = None  # units of 2 µs on every model here
    min_position_limit: Reg | None = None  # AX-12A: CW angle limit
    max_position_limit: Reg | None = None  # AX-12A: CCW angle limit
    torque_enable: Reg | None = None
    goal_position: Reg | None = None
    present_position: Reg | None = None
    temperature: Reg | None = None  # °C
    load: Reg | None = None  # raw, unit in load_unit
    load_unit: str = ""
    operating_mode: Reg | None = None
    position_mode: int = 0  # the operating-mode value that selects position control
    hardware_error: Reg | None = None  # None: errors only in each status packet's error byte
    bus_watchdog: Reg | None = None  # units of 20 ms (Dynamixel X)
    lock: Reg | None = None  # Feetech EEPROM lock: 0 unlocks, 1 locks
    position_sign_bit: int | None = None  # sign-magnitude bit of position fields (STS)
    load_sign_bit: int | None = None  # sign-magnitude bit of the load field; None: two's complement
    bauds: tuple[int, ...] = ()  # the bit rates its Baud Rate register can select, bps
    baud_codes: tuple[int, ...] = ()  # the Baud Rate register's value for each of `bauds`, in order
    id_reg: Reg | None = None  # the ID register (EEPROM)
    baud_rate: Reg | None = None  # the Baud Rate register (EEPROM)
    led: Reg | None = None  # None: no LED the host can switch (Feetech STS/SCS)
    max_id: int = 252  # the highest id its ID register takes (254 is every protocol's broadcast id)
    min_tick: int = 0  # the lowest tick; a hobby PWM servo's ticks are µs of pulse, from its shortest
    fast_read_firmware: int | None = None  # Dynamixel 2.0 Fast Sync Read: from this firmware on; None: never

    def baud_code(self, baud: int) -> int:
        """The Baud Rate register's value for `baud` (one of `bauds`)."""
        return self.baud_codes[self.bauds.index(baud)]

    def baud_of(self, code: int) -> int | None:
        """The bit rate a Baud Rate register value selects, or None for a value not in the table."""
        return self.bauds[self.baud_codes.index(code)] if code in self.baud_codes else None

    def baud_problem(self, baud: int) -> str | None:
        """Why a bus at `baud` cannot reach this model, or None."""
        if baud in self.bauds:
            return None
        return f"{baud} is not a baud rate the {self.name} supports ({', '.join(str(b) for b in self.bauds)})"

    @property
    def max_tick(self) -> int:
        return self.min_tick + self.ticks - 1

    @property
    def ticks_per_rad(self) -> float:
        return self.ticks / math.radians(self.range_deg)


def _rpm(rpm: float) -> float:
    return rpm * 2.0 * math.pi / 60.0


# Baud Rate register settings (the value for each rate in `baud_codes`, same order). X series: e-manual,
# control table "Baud Rate (8)" (ROBOTIS-GIT/emanual
# _includes/en/dxl/control_table_baudrate_2.md: XL330 0-6 up to 4M, the other X models 0-7 up to 4.5M).
# AX-12A: "Baud Rate (4)", 2 Mbps / (value + 1), the e-manual's listed settings up to its 1 Mbps maximum
# (_includes/dxl/control_table_baudrate.md). Feetech STS and SCS, Baud Rate (6): 0 = 1 M, 1 = 500 k,
# 2 = 250 k, 3 = 128 k, 4 = 115 200, 5 = 76 800, 6 = 57 600, 7 = 38 400 — every Feetech source agrees:
# the SMS_STS.h and SCSCL.h baud defines of Feetech's FTServo library (SMS_STS_1M = 0 ... SMS_STS_38400 = 7,
# e.g. its 2021.12.8 SMS_STS.h) and of its Python SDK's sms_sts.py, the STS memory table's Baud Rate row,
# and the STS3215 datasheet's "38400bps ~ 1 Mbps". lerobot's feetech tables (5 = 57 600, 6 = 38 400,
# 7 = 19 200) contradict that datasheet (19 200 is below its slowest rate) and are not followed.
X430_BAUDS = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000)
XL330_BAUDS = X430_BAUDS[:-1]
AX_BAUDS = (9600, 19200, 57600, 115200, 200_000, 250_000, 400_000, 500_000, 1_000_000)
FEETECH_BAUDS = (38400, 57600, 76800, 115200, 128_000, 250_000, 500_000, 1_000_000)
X430_CODES = (0, 1, 2, 3, 4, 5, 6, 7)
XL330_CODES = X430_CODES[:-1]
AX_CODES = tuple(round(2_000_000 / b) - 1 for b in AX_BAUDS)  # 207, 103, 34, 16, 9, 7, 4, 3, 1
FEETECH_CODES = (7, 6, 5, 4, 3, 2, 1, 0)  # SMS_STS_38400 = 7 ... SMS_STS_1M = 0
# IDs: X series ID (7) 0-252 (e-manual control_table_id: 253 is reserved, 254 broadcast); AX-12A ID (3)
# and Feetech ID (5) 0-253 (AX-12A e-manual; Feetech memory table: 254 = 0xFE broadcast); LX-16A 0-253
# (HiWonder's protocol: 254 broadcast).


def _x_series(name: str, model_number: int, rpm: float, load_unit: str, bauds: tuple[int, ...],
              codes: tuple[int, ...], fast_read_firmware: int) -> ServoModel:
    return ServoModel(
        name=name, protocol="2.0", model_number=model_number, ticks=4096, range_deg=360.0,
        centre_ticks=2048, wraps=True, max_speed_rad_s=_rpm(rpm),
        model_number_reg=(0, 2), firmware=(6, 1), return_delay=(9, 1),
        min_position_limit=(52, 4), max_position_limit=(48, 4), torque_enable=(64, 1),
        goal_position=(116, 4), present_position=(132, 4), temperature=(146, 1), load=(126, 2),
        load_unit=load_unit, operating_mode=(11, 1), position_mode=3, hardware_error=(70, 1),
        bus_watchdog=(98, 1), bauds=bauds, baud_codes=codes, id_reg=(7, 1), baud_rate=(8, 1), led=(65, 1),
        fast_read_firmware=fast_read_firmware,
    )


def _feetech(name: str, protocol: str, model_number: int, ticks: int, range_deg: float,
             speed_rad_s: float, **kw) -> ServoModel:
    return ServoModel(
        name=name, protocol=protocol, model_number=model_number, ticks=ticks, range_deg=range_deg,
        centre_ticks=ticks // 2, wraps=ticks == 4096, max_speed_rad_s=speed_rad_s,
        model_number_reg=(3, 2), firmware=(0, 1), return_delay=(7, 1),
        min_position_limit=(9, 2), max_position_limit=(11, 2), torque_enable=(40, 1),
        goal_position=(42, 2), present_position=(56, 2), temperature=(63, 1), load=(60, 2),
        load_unit="0.1 %", hardware_error=(65, 1), load_sign_bit=10, bauds=FEETECH_BAUDS,
        baud_codes=FEETECH_CODES, id_reg=(5, 1), baud_rate=(6, 1), max_id=253,
        **kw,
    )


# Fast Sync Read (0x8A): e-manual, Protocol 2.0, "Fast Sync Read (0x8A)": X430/540 firmware v45 or
# above, X330 v46 or above (2XL/2XC, AX and Protocol 1.0: none).
MODELS: dict[str, ServoModel] = {m.name: m for m in (
    _x_series("XL430-W250", 1060, 57.0, "0.1 %", X430_BAUDS, X430_CODES, 45),
    _x_series("XM430-W350", 1020, 46.0, "2.69 mA", X430_BAUDS, X430_CODES, 45),
    _x_series("XL330-M288", 1200, 103.0, "1 mA", XL330_BAUDS, XL330_CODES, 46),
    ServoModel(
        name="AX-12A", protocol="1.0", model_number=12, ticks=1024, range_deg=300.0,
        centre_ticks=512, wraps=False, max_speed_rad_s=_rpm(59.0),
        model_number_reg=(0, 2), firmware=(2, 1), return_delay=(5, 1),
        min_position_limit=(6, 2), max_position_limit=(8, 2), torque_enable=(24, 1),
        goal_position=(30, 2), present_position=(36, 2), temperature=(43, 1), load=(40, 2),
        load_unit="0.1 %", load_sign_bit=10, bauds=AX_BAUDS, baud_codes=AX_CODES, id_reg=(3, 1),
        baud_rate=(4, 1), led=(25, 1), max_id=253,
    ),
    # STS3215: 0.222 s/60° at 7.4 V; SCS0009: 0.15 s/60° at 6 V (unverified: no primary datasheet).
    _feetech("STS3215", "sts", 777, 4096, 360.0, math.radians(60.0) / 0.222,
             operating_mode=(33, 1), position_mode=0, lock=(55, 1), position_sign_bit=15),
    _feetech("SCS0009", "scs", 1284, 1024, 300.0, math.radians(60.0) / 0.15, lock=(48, 1)),
    # HiWonder/LewanSoul LX-16A: a command protocol, no registers (drivers/lx16a_wire.py); positions
    # 0..1000 over 240° (0.24° a unit: 1001 positions span 240.24°), fixed at 115 200 baud; no model
    # number on the wire (0 here). Speed: 0.18 s/60° at 6 V (0.16 s at 7.4 V: the slower rating is kept;
    # HiWonder's LX-16A specifications).
    ServoModel(name="LX-16A", protocol="lx16a", model_number=0, ticks=1001, range_deg=240.24, centre_ticks=500,
               wraps=False, max_speed_rad_s=math.radians(60.0) / 0.18, bauds=(115_200,), max_id=253),
)}

BY_NUMBER: dict[tuple[str, int], ServoModel] = {(m.protocol, m.model_number): m for m in MODELS.values()}


def protocol_max_id(protocol: str) -> int | None:
    """The highest servo id any model of `protocol` takes (None: no servo model speaks it, e.g. "pwm")."""
    return max((m.max_id for m in MODELS.values() if m.protocol == protocol and m.protocol != "pwm"), default=None)


def model_name(protocol: str, model_number: int) -> str:
    """The model's name, or 'model N' for a number not in the table."""
    m = BY_NUMBER.get((protocol, model_number))
    return m.name if m else f"model {model_number}"


def pwm_servo(base: ServoModel, pulse_us: tuple[int, int], range_deg: float) -> ServoModel:
    """`base` (a hobby PWM model) turning `range_deg` over pulses pulse_us[0]..pulse_us[1] µs: ticks are
    µs, min_tick the shortest pulse, 0 rad at the middle pulse."""
    lo, hi = pulse_us
    return dataclasses.replace(base, ticks=hi - lo, min_tick=lo, centre_ticks=(lo + hi) // 2, range_deg=range_deg)


#: Hobby PWM servos, ticks = µs of pulse width (no registers, no feedback). MG996R (TowerPro datasheet):
#: 0.17 s/60° at 4.8 V (0.14 s at 6 V: the slower rating is the one kept), 500-2500 µs over ~180°.
PWM_MODELS: dict[str, ServoModel] = {m.name: m for m in (
    ServoModel(name="MG996R", protocol="pwm", model_number=0, ticks=2000, range_deg=180.0, centre_ticks=1500,
               wraps=False, max_speed_rad_s=math.radians(60.0) / 0.17, min_tick=500),
)}
