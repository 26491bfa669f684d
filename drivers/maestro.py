"""Hobby PWM servos on a Pololu Maestro (Micro Maestro 6, Mini Maestro 12/18/24) over its USB Command Port
(pyserial).

A servo's id is its channel; its ticks are µs of pulse width (`drivers.models.pwm_servo`), sent as
quarter-µs. The port is the Command Port, `/dev/ttyACM0` (compact protocol), or `/dev/ttyACM0@12` (the
Pololu protocol to device number 12, for Maestros daisy-chained in "USB Chained" mode). No vendor Python
SDK speaks the serial protocol and no PyPI library fits (maestro-servo 0.2.0, 2021, talks pyusb control
transfers, not these commands), so the packets are built here from Pololu's Maestro Servo Controller
User's Guide (pololu.com/docs/0J40), §5.c "Command Protocols" and §5.e "Serial Servo Commands":

    0x84 ch lo hi            Set Target (quarter-µs, 7 bits a byte, low first; 0 = no pulses)
    0x9F n ch (lo hi)×n      Set Multiple Targets (Mini Maestro 12, 18, 24)
    0x87 / 0x89 ch lo hi     Set Speed / Set Acceleration (0 = no limit)
    0xA1                     Get Errors → 2 bytes, low first; clears the register (§4.e bits)
    Pololu protocol: 0xAA, device number, the command byte & 0x7F, its data

Torque on = each channel's pulse; torque off = target 0 (no pulses: the servo goes limp) on every
channel. On an error (§4.e: a garbled command, an overrun) the Maestro sends every channel home — off,
by default — so the error register is read after configuring and every ERRORS_EVERY_S of goals; bits
set are a BusFault "error" (the stream stops). The Maestro's Get Position is the pulse it sends, not
where the servo is: there is no feedback (`feedback = False`), so the stream starts from the figure's
reference pose and reads nothing back.
"""

from __future__ import annotations

import termios
import time

import numpy as np

from ..errors import PodaError
from .base import BusFault, BusSpec, ServoInfo
from .pwmboard import PwmBoardDriver

SET_TARGET, SET_MULTIPLE, SET_SPEED, SET_ACCEL, GET_POSITION, GET_ERRORS, POLOLU = (
    0x84, 0x9F, 0x87, 0x89, 0x90, 0xA1, 0xAA)
#: board → its highest channel (§1: 6, 12, 18, 24 channels)
BOARDS = {"Micro Maestro 6": 5, "Mini Maestro 12": 11, "Mini Maestro 18": 17, "Mini Maestro 24": 23}
#: the targets are 14 bits of quarter-µs (§5.e): 0..16383, 4095.75 µs
MAX_TARGET_Q = 0x3FFF
#: the fastest TTL serial line (§5.b): in "USB Chained" mode the Command Port's baud is the TX line's
MAX_TTL_BAUD = 250_000
#: the error register's bits (§4.e)
ERROR_BITS = ("serial signal error", "serial overrun error", "serial buffer full", "serial CRC error",
              "serial protocol error", "serial timeout", "script stack error", "script call stack error",
              "script program counter error")
#: a reply over USB comes within ~1 ms; this covers a loaded host
REPLY_S = 0.05
#: while streaming, the error register is read this often (s): a Maestro that met an error has sent
#: every channel home (by default: off) and the run must stop
ERRORS_EVERY_S = 0.2


def parse_port(port: str) -> tuple[str, int | None]:
    """'/dev/ttyACM0' → (path, None: compact protocol); '/dev/ttyACM0@12' → (path, device number 12)."""
    path, at, dev = port.partition("@")
    if not at:
        return path, None
    if not (dev.isdigit() and 0 <= int(dev) <= 127):
        raise PodaError(f"port '{port}': the device number after '@' must be 0..127 (e.g. /dev/ttyACM0@12)")
    return path, int(dev)


def seven_bit(value: int) -> list[int]:
    """A 14-bit value as the Maestro's two data bytes, low 7 bits first (§5.e)."""
    return [value & 0x7F, (value >> 7) & 0x7F]


def error_names(bits: int) -> str:
    return ", ".join(name for k, name in enumerate(ERROR_BITS) if bits >> k & 1) or f"0x{bits:04X}"


class MaestroDriver(PwmBoardDriver):
    """One Maestro board. Channel order is `bus.servos` order; goals (n,) int64 µs."""

    max_id = max(BOARDS.values())
    boards = BOARDS
    board_name = "the Maestro"
    ser = None  # the pyserial port (or emulated) while open

    @classmethod
    def check_pulses(cls, bus: BusSpec) -> list[tuple[str, str]]:
        out = []
        if "@" in bus.port and bus.baud > MAX_TTL_BAUD:
            out.append(("baud", f"{bus.baud}: with a device number ('@N', \"USB Chained\" mode) the port's baud is "
                                f"the TX line's, at most {MAX_TTL_BAUD} (e.g. baud = 115200)"))
        for lo_us, hi_us in cls.pulse_ranges(bus):
            if 4 * hi_us > MAX_TARGET_Q:
                out.append(("pulse_us", f"[{lo_us}, {hi_us}] µs: a Maestro target is at most "
                                        f"{MAX_TARGET_Q / 4} µs (14 bits of quarter-µs)"))
        return out

    def open(self) -> None:
        self.path, self.device = parse_port(self.bus.port)
        self.ser = self.serial_factory() if self.serial_factory is not None else self._command_port()
        self.channels = np.array([s.id for s in self.bus.servos], dtype=np.int64)
        self.mini = self.bus.board != "Micro Maestro 6"
        self.goal_us = None
        self.torque_on = False
        self._errors_read_at = time.monotonic()

    def _command_port(self):
        """The Command Port, taken for this process (`ports.open_exclusive`); PodaError if it will not open."""
        from .ports import PortInUse, open_exclusive
        try:
            ser = open_exclusive(self.path, self.bus.baud)
            ser.timeout = REPLY_S  # a read waits for its reply (the in-process port has wait_readable)
        except ImportError:
            raise PodaError("driver maestro needs pyserial: pip install 'poda_hw[maestro]'") from None
        except PortInUse as e:
            raise PodaError(f"bus '{self.bus.name}': {e.strerror}") from None
        except OSError as e:
            raise PodaError(f"bus '{self.bus.name}': cannot open {self.path}: {e}") from None
        return ser

    # -- packets ---------------------------------------------------------------------------------------
    def _packet(self, cmd: int, data: list[int]) -> bytes:
        head = [cmd] if self.device is None else [POLOLU, self.device, cmd & 0x7F]
        return bytes(head + data)

    def _send(self, data: bytes) -> None:
        try:
            self.ser.reset_input_buffer()  # a late reply must not pass for the next one
            self.ser.write(data)
        except (OSError, termios.error) as e:  # pyserial on an unplugged board (SerialException is an OSError)
            raise BusFault(self.bus.name, None, "port", detail=f"{self.path}: {e}") from None

    def _reply(self, n: int) -> bytes:
        deadline = time.monotonic() + REPLY_S
        got = bytearray()
        try:
            while True:
                got += self.ser.read(n - len(got))
                left = deadline - time.monotonic()
                if len(got) == n or left <= 0:
                    break
                wait = getattr(self.ser, "wait_readable", None)  # the in-process port; pyserial's read waits
                if wait is not None:
                    wait(left)
        except (OSError, termios.error) as e:
            raise BusFault(self.bus.name, None, "port", detail=f"{self.path}: {e}") from None
        if len(got) < n:
            raise BusFault(self.bus.name, None, "timeout", detail=f"no answer from the Maestro on {self.path}")
        return bytes(got)

    def _pulses(self, pulse_us: np.ndarray) -> None:
        self._targets(self.channels, 4 * pulse_us)

    def _targets(self, channels: np.ndarray, quarter_us: np.ndarray) -> None:
        """One write: Set Multiple Targets per run of adjacent channels (Mini Maestro), else Set Target
        per channel."""
        order = np.argsort(channels)
        out = bytearray()
        k = 0
        while k < len(order):
            run = 1
            while (self.mini and k + run < len(order)
                   and channels[order[k + run]] == channels[order[k]] + run):
                run += 1
            values = [v for j in order[k:k + run] for v in seven_bit(int(quarter_us[j]))]
            if run > 1:
                out += self._packet(SET_MULTIPLE, [run, int(channels[order[k]])] + values)
            else:
                out += self._packet(SET_TARGET, [int(channels[order[k]])] + values)
            k += run
        self._send(bytes(out))

    def _errors(self) -> int:
        """Get Errors (which clears them)."""
        self._send(self._packet(GET_ERRORS, []))
        r = self._reply(2)
        self._errors_read_at = time.monotonic()
        return r[0] | r[1] << 8

    def _check_errors(self, what: str) -> None:
        bits = self._errors()
        if bits:
            raise BusFault(self.bus.name, None, "error", error=bits,
                           detail=f"{error_names(bits)} {what}: the Maestro sent every channel home")

    # -- the set-up tools (poda setup --board maestro) -----------------------------------------------
    def errors(self) -> list[str]:
        """The error register's bits by name (Get Errors, which clears them); [] when none."""
        bits = self._errors()
        return [name for k, name in enumerate(ERROR_BITS) if bits >> k & 1]

    def board_model(self) -> str | None:
        """Which Maestro this is: Get Position of each board's last channel, fewest channels first, up
        to the first the board does not have (§5.e; a channel it lacks is a serial protocol error,
        §4.e: every channel goes home, and no answer comes). None: not even a Micro Maestro's channel 5
        answered. The protocol error it causes is cleared (Get Errors)."""
        found = None
        for board, last in sorted(BOARDS.items(), key=lambda kv: kv[1]):
            self._send(self._packet(GET_POSITION, [last]))
            try:
                self._reply(2)
            except BusFault as f:
                if f.kind != "timeout":
                    raise
                break
            found = board
        self._errors()
        return found

    # -- the Driver interface ------------------------------------------------------------------------
    def identify(self) -> list[ServoInfo]:
        """The board answers Get Errors (clearing what an earlier session left); the servos cannot be
        asked."""
        self._errors()
        return self._infos()

    def configure(self) -> None:
        """Every channel off, no speed or acceleration limit (the stream shapes every move), and a
        clean error register: a refused command (a channel the board does not have, Set Multiple
        Targets on a Micro Maestro) shows as a protocol error here."""
        self._all_off()
        self._send(b"".join(self._packet(cmd, [int(ch), 0, 0]) for ch in self.channels
                            for cmd in (SET_SPEED, SET_ACCEL)))
        self._check_errors(f"after configuring the {self.bus.board} (is it that board?)")
        self.torque_on = False

    def _all_off(self) -> None:
        self._targets(self.channels, np.zeros(len(self.channels), dtype=np.int64))

    def write_goal(self, ticks: np.ndarray) -> None:
        """Pulse widths (n,) µs in one write (with torque on); every ERRORS_EVERY_S the error register
        is read after it."""
        super().write_goal(ticks)
        if self.torque_on and time.monotonic() - self._errors_read_at >= ERRORS_EVERY_S:
            self._check_errors("while streaming")

    def _is_open(self) -> bool:
        return self.ser is not None

    def _close_port(self) -> list[BusFault]:
        faults = []
        if self.serial_factory is None:
            from .ports import release
            release(self.ser)
        try:
            self.ser.close()
        except (OSError, termios.error) as e:
            faults.append(BusFault(self.bus.name, None, "port", detail=str(e)))
        self.ser = None
        return faults
