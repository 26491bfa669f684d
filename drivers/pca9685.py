"""Hobby PWM servos on an NXP PCA9685 16-channel, 12-bit PWM board over I²C (`smbus2`, Linux i2c-dev).

A servo's id is its channel (0-15); its ticks are µs of pulse width (`drivers.models.pwm_servo`), turned
here into 12-bit counts of the PWM period. The bus's port is the i2c-dev node with an optional
address, `/dev/i2c-1` (address 0x40, the board's default) or `/dev/i2c-1@0x41`. Registers and
behaviour: NXP PCA9685 product data sheet, rev. 4 (2015), §7.3 "Register definitions":

    MODE1 0x00 (AI = auto-increment bit 5, SLEEP bit 4; reset value 0x11)
    MODE2 0x01 (OUTDRV bit 2: totem-pole outputs, the reset value 0x04)
    LEDn_ON_L/H, LEDn_OFF_L/H at 0x06 + 4n (12-bit counts; bit 4 of LEDn_OFF_H is "full off")
    ALL_LED_ON_L/H, ALL_LED_OFF_L/H 0xFA-0xFD (written to every channel at once)
    PRE_SCALE 0xFE = round(25 MHz / (4096 · f)) − 1, 3..255, writable only in SLEEP (§7.3.5)

Torque on = each channel's pulse; torque off = full off on every channel (ALL_LED_OFF_H bit 4): the
servo goes limp. Hobby servos report nothing back (`feedback = False`).
"""

from __future__ import annotations

import errno
import time

import numpy as np

from ..errors import PodaError
from .base import BusFault, BusSpec, ServoInfo
from .pwmboard import PwmBoardDriver

MODE1, MODE2, LED0_ON_L, ALL_LED_OFF_H, PRE_SCALE = 0x00, 0x01, 0x06, 0xFD, 0xFE
AI, SLEEP = 0x20, 0x10
OUTDRV = 0x04
FULL_OFF = 0x10  # bit 4 of LEDn_OFF_H / ALL_LED_OFF_H
OSC_HZ = 25_000_000
COUNTS = 4096
PRESCALE_MIN, PRESCALE_MAX = 3, 255  # §7.3.5: the hardware forces at least 3
DEFAULT_ADDRESS = 0x40
CHANNELS = 16
#: SMBus block transfers carry at most 32 data bytes: 8 channels of 4 registers
BLOCK_CHANNELS = 8
OSCILLATOR_START_S = 500e-6  # §7.3.1.1: 500 µs for the oscillator after SLEEP is cleared


def prescale(frequency_hz: float) -> int:
    """PRE_SCALE for `frequency_hz` (§7.3.5), unclamped."""
    return round(OSC_HZ / (COUNTS * frequency_hz)) - 1


def actual_hz(frequency_hz: float) -> float:
    """The output frequency the board makes for `frequency_hz` (PRE_SCALE rounds it)."""
    return OSC_HZ / (COUNTS * (prescale(frequency_hz) + 1))


def counts(pulse_us: np.ndarray, frequency_hz: float) -> np.ndarray:
    """Pulse widths (n,) µs → (n,) int64 OFF counts (ON at count 0) at the board's actual frequency."""
    return np.rint(np.asarray(pulse_us, dtype=float) * 1e-6 * actual_hz(frequency_hz) * COUNTS).astype(np.int64)


def parse_port(port: str) -> tuple[str, int]:
    """'/dev/i2c-1' or '/dev/i2c-1@0x41' → (device path, 7-bit address); PodaError if malformed."""
    path, at, addr = port.partition("@")
    if not at:
        return path, DEFAULT_ADDRESS
    try:
        a = int(addr, 0)
    except ValueError:
        a = -1
    if not 0x03 <= a <= 0x77:
        raise PodaError(f"port '{port}': the I²C address after '@' must be 0x03..0x77 (e.g. /dev/i2c-1@0x40)")
    return path, a


class PCA9685Driver(PwmBoardDriver):
    """One PCA9685 board. Channel order is `bus.servos` order; goals (n,) int64 µs."""

    max_id = CHANNELS - 1
    board_name = "the PCA9685"
    transport = "i2c"
    i2c = None  # the smbus2.SMBus (or emulated) while open

    @classmethod
    def check_pulses(cls, bus: BusSpec) -> list[tuple[str, str]]:
        f = bus.frequency_hz
        p = prescale(f)
        if not PRESCALE_MIN <= p <= PRESCALE_MAX:
            lo, hi = OSC_HZ / (COUNTS * (PRESCALE_MAX + 1)), OSC_HZ / (COUNTS * (PRESCALE_MIN + 1))
            return [("frequency_hz", f"{f:g} Hz is beyond the PCA9685's {lo:.1f}..{hi:.0f} Hz (PRE_SCALE 3..255)")]
        period_us = 1e6 / actual_hz(f)
        out = []
        for lo_us, hi_us in cls.pulse_ranges(bus):
            c = counts(np.array([lo_us, hi_us]), f)
            if c[0] < 1 or c[1] >= COUNTS:
                out.append(("pulse_us", f"[{lo_us}, {hi_us}] µs: the PCA9685 at {f:g} Hz makes pulses of "
                                        f"1..{COUNTS - 1} counts of {period_us / COUNTS:.2f} µs "
                                        f"(up to {period_us * (COUNTS - 1) / COUNTS:.0f} µs)"))
        return out

    def open(self) -> None:
        self.path, self.address = parse_port(self.bus.port)
        if self.serial_factory is not None:
            self.i2c = self.serial_factory()
        else:
            try:
                from smbus2 import SMBus
            except ImportError:
                raise PodaError("driver pca9685 needs smbus2: pip install 'poda_hw[pwm]'") from None
            try:
                self.i2c = SMBus(self.path)
            except OSError as e:
                raise PodaError(f"bus '{self.bus.name}': cannot open I²C bus {self.path}: {e}") from None
        self.channels = np.array([s.id for s in self.bus.servos], dtype=np.int64)
        self.goal_us = None
        self.torque_on = False

    def _io(self, fn, *args):
        """One I²C transaction; OSError → BusFault: a NACK (i2c-dev's EREMOTEIO, ENXIO or EIO) is a
        'timeout' saying that nothing answers at the address, any other error a 'port' fault."""
        try:
            return fn(self.address, *args)
        except OSError as e:
            where = f"I²C bus {self.path}, address 0x{self.address:02X}"
            if e.errno in (errno.EREMOTEIO, errno.ENXIO, errno.EIO):
                raise BusFault(self.bus.name, None, "timeout", what=f"no device answers at {where}", detail=(
                    f"{e.strerror or e}: check the PCA9685's power (VCC), SDA/SCL and its address jumpers; "
                    f"i2cdetect -y {self.path.rsplit('-', 1)[-1]} lists the addresses that answer")) from None
            raise BusFault(self.bus.name, None, "port", detail=f"{where}: {e}") from None

    def identify(self) -> list[ServoInfo]:
        """The board answers at its address (a read of MODE1); the servos cannot be asked."""
        self._io(self.i2c.read_byte_data, MODE1)
        return self._infos()

    def state(self) -> tuple[int, int]:
        """(MODE1, PRE_SCALE) as the board holds them (`poda setup --board pca9685`); BusFault when
        nothing answers at the address."""
        return self._io(self.i2c.read_byte_data, MODE1), self._io(self.i2c.read_byte_data, PRE_SCALE)

    def configure(self) -> None:
        """Every channel full off, then PRE_SCALE (in SLEEP), totem-pole outputs, auto-increment."""
        self._all_off()
        self._io(self.i2c.write_byte_data, MODE1, SLEEP | AI)
        self._io(self.i2c.write_byte_data, PRE_SCALE, prescale(self.bus.frequency_hz))
        self._io(self.i2c.write_byte_data, MODE2, OUTDRV)
        self._io(self.i2c.write_byte_data, MODE1, AI)
        time.sleep(OSCILLATOR_START_S)
        self.torque_on = False

    def _all_off(self) -> None:
        """Full off on every channel: one byte, whatever MODE1's auto-increment (§7.3.3: full off wins)."""
        self._io(self.i2c.write_byte_data, ALL_LED_OFF_H, FULL_OFF)

    def _pulses(self, pulse_us: np.ndarray) -> None:
        """LEDn_ON = 0, LEDn_OFF = counts, in one auto-increment block per run of adjacent channels."""
        off = counts(pulse_us, self.bus.frequency_hz)
        order = np.argsort(self.channels)
        run: list[int] = []
        first = -1
        for k in order:
            ch = int(self.channels[k])
            if run and (ch != first + len(run) // 4 or len(run) == 4 * BLOCK_CHANNELS):
                self._io(self.i2c.write_i2c_block_data, LED0_ON_L + 4 * first, run)
                run = []
            if not run:
                first = ch
            c = int(off[k])
            run += [0, 0, c & 0xFF, c >> 8]
        if run:
            self._io(self.i2c.write_i2c_block_data, LED0_ON_L + 4 * first, run)

    def _is_open(self) -> bool:
        return self.i2c is not None

    def _close_port(self) -> list[BusFault]:
        faults = []
        try:
            self.i2c.close()
        except OSError as e:
            faults.append(BusFault(self.bus.name, None, "port", detail=str(e)))
        self.i2c = None
        return faults
