"""A `Driver` on a ROBOTIS-shaped vendor SDK (dynamixel_sdk, and scservo_sdk, which is its fork).

Both SDKs expose the same objects — PortHandler, a packet handler with pingN/readNByteTxRx/
writeNByteTxRx, GroupSyncWrite, GroupSyncRead — so one class drives both; `dynamixel.py` and
`feetech.py` supply only what differs: the SDK module, the packet handler, value encoding, and which
protocols have sync read. Every packet is built by the SDK; this module only chooses what to send
and turns the SDK's result codes into `BusFault`s.
"""

from __future__ import annotations

import importlib
import math
import time

try:  # pyserial's termios calls (reset_input_buffer) on an unplugged adapter raise termios.error, not OSError
    import termios
    PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, termios.error)
except ImportError:  # not on POSIX
    PORT_ERRORS = (OSError,)

import numpy as np

from ..errors import PodaError
from .base import BusFault, BusSpec, Driver, Health, ServoInfo, ServoSpec, off_each, try_each
from .models import BY_NUMBER, ServoModel, model_name
from .ports import PortInUse, wait_input

#: how often `close()` tries each servo's torque off
TORQUE_OFF_TRIES = 3
#: Bus Watchdog register value once it has stopped the servo (e-manual: reads 0xFF, i.e. -1).
WATCHDOG_TRIPPED = 0xFF

# SDK result-code constant name -> fault kind.
_CODE_KINDS = {
    "COMM_RX_TIMEOUT": "timeout",
    "COMM_RX_CORRUPT": "corrupt",
    "COMM_RX_FAIL": "corrupt",
    "COMM_TX_FAIL": "tx",
    "COMM_TX_ERROR": "tx",
    "COMM_PORT_BUSY": "busy",
    "COMM_NOT_AVAILABLE": "unavailable",
}


def import_sdk(module: str, extra: str):
    """Import a vendor SDK lazily; PodaError naming the extra to install when it is missing."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise PodaError(f"the {module} package is not installed: pip install 'poda_hw[{extra}]'") from None


#: after a reply timed out, the line counts as quiet once no byte has come for this many of the
#: failed transaction's own reply windows; draining gives up after SETTLE_LIMIT windows in all
SETTLE_QUIET = 1
SETTLE_LIMIT = 8


class Staging:
    """The port a GroupSyncWrite builds on ahead of its slot (`SdkDriver.prepare_goal`): the SDK's
    txPacket hands it the finished packet, which it keeps instead of sending. No line, no state
    shared with the bus's real port."""

    is_using = False
    packet = b""

    def clearPort(self) -> None:
        pass

    def writePort(self, packet) -> int:
        self.packet = bytes(packet)
        return len(packet)


def port_class(base: type, serial_factory, latency_timer_ms: float = 16.0) -> type:
    """The SDK's PortHandler on a port no other process can open, or on an in-process transport.

    `serial_factory()`, when given, replaces opening the port (same settings otherwise); else the port
    is opened exclusively (`ports.open_exclusive`: a second process gets `PortInUse` naming the
    holder, and nothing reaches the line). Reply timeouts use `latency_timer_ms` where the SDKs
    hard-code 16 ms (`LATENCY_TIMER`).

    Late replies: `clearPort()` (which both SDKs call before every transmit) discards unread input
    (scservo_sdk's own only flushes output), and after a reply window ran out `settle()` drains the
    line until it has been quiet for one more such window, so a status that comes after its timeout
    is not taken as the answer to the next instruction to the same servo.
    """

    class Port(base):
        timed_out = False
        late_bytes = 0  # bytes the last `settle()` discarded: a reply came after its timeout

        def setupPort(self, cflag_baud):
            if self.is_open:
                self.closePort()
            if serial_factory is not None:
                self.ser = serial_factory()
            else:
                from .ports import open_exclusive
                self.ser = open_exclusive(self.port_name, self.baudrate)
            self.is_open = True
            self.ser.reset_input_buffer()
            self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
            return True

        def closePort(self):
            if serial_factory is None and self.ser is not None:
                from .ports import release
                release(self.ser)
            super().closePort()

        def setPacketTimeout(self, packet_length):
            # the SDKs' own formula with the bus's latency timer in place of their fixed 16 ms
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = self.tx_time_per_byte * packet_length + latency_timer_ms * 2.0 + 2.0

        def isPacketTimeout(self):
            window = self.packet_timeout
            if super().isPacketTimeout():
                self.timed_out, self._window_ms = True, window
                return True
            return False

        def getCurrentTime(self):
            # ms on the monotonic clock: the SDKs' time.time() jumps with the wall clock, and a
            # step forward would end a reply's window early
            return time.monotonic() * 1000.0

        def _wait(self, left_s: float) -> bool:
            return wait_input(self.ser, left_s)

        def readPort(self, length):
            # The SDKs poll readPort in a loop until their packet timeout; wait instead for the bytes
            # still missing (up to that timeout), so the bus thread leaves the CPU and the GIL to the
            # rest of the bridge while the reply is on the wire. Same bytes, same timeouts.
            data = self.ser.read(length)
            deadline_ms = self.packet_start_time + self.packet_timeout
            while len(data) < length:
                left_s = (deadline_ms - self.getCurrentTime()) / 1000.0
                if left_s <= 0 or not self._wait(left_s):
                    break
                data += self.ser.read(length - len(data))
            return data

        def clearPort(self):
            self.ser.reset_input_buffer()
            self.ser.flush()

        def settle(self) -> int:
            """After a timeout, discard input until the line has been quiet for one reply window
            (at most SETTLE_LIMIT windows); the number of bytes discarded (0: nothing came late)."""
            self.late_bytes = 0
            if not self.timed_out:
                return 0
            self.timed_out = False
            quiet_s = max(self._window_ms, 1.0) * SETTLE_QUIET / 1000.0
            now = time.monotonic()
            give_up, last, n = now + quiet_s * SETTLE_LIMIT, now, 0
            while True:
                got = len(self.ser.read(4096))
                now = time.monotonic()
                if got:
                    n, last = n + got, now
                left = min(last + quiet_s, give_up) - now
                if left <= 0:
                    break
                self._wait(left)
            self.late_bytes = n
            return n

    return Port


class SdkDriver(Driver):
    """Shared implementation; subclasses set `sdk_module`, `extra`, `sync_read_protocols`,
    `broadcast_ping_protocols` and implement `_packet_handler`, `_encode`, `_decode`."""

    sdk_module: str = ""
    extra: str = ""
    byteorder: str = "little"  # of register values in the SDK's packets
    sync_read_protocols: tuple[str, ...] = ()
    broadcast_ping_protocols: tuple[str, ...] = ()

    def __init__(self, bus: BusSpec, serial_factory=None):
        super().__init__(bus, serial_factory)
        self.sdk = None
        self.port = None
        self.ph = None
        self.ids = bus.ids
        self._sync_write = None
        self._sync_read = None
        self._stage = Staging()  # `prepare_goal`'s port: the SDK's packet kept, not sent
        self._stage_write = None  # a GroupSyncWrite of the goals on it
        self._staged: tuple[np.ndarray, bytes] | None = None  # (ticks, the SDK's packet for them)
        self._codes: dict[int, tuple[str, str]] = {}

    # -- subclass hooks ------------------------------------------------------------------------
    def _packet_handler(self):
        raise NotImplementedError

    def _encode(self, value: int, size: int, sign_bit: int | None) -> list[int]:
        """Bytes of a register value in the SDK's byte order."""
        raise NotImplementedError

    def _decode(self, raw: int, size: int, sign_bit: int | None) -> int:
        """A register value read by the SDK, as a signed int."""
        raise NotImplementedError

    # -- helpers -------------------------------------------------------------------------------
    def _fault(self, servo_id: int | None, result: int, error: int = 0) -> BusFault:
        if result == self.sdk.COMM_SUCCESS:
            return BusFault(self.bus.name, servo_id, "error", None, error)
        kind, name = self._codes.get(result, ("corrupt", "unknown result"))
        return BusFault(self.bus.name, servo_id, kind, result, error, f"{name} {result}")

    def _port_fault(self, servo_id: int | None, exc: BaseException) -> BusFault:
        self.port.is_using = False  # the SDK leaves the port marked busy when the OS call raised
        return BusFault(self.bus.name, servo_id, "port", None, 0, f"{self.bus.port}: {exc}")

    def _call(self, servo_id: int | None, fn, *args, settle: bool = True):
        """Run one SDK transaction, then, if a reply timed out, let the line go quiet (`settle`;
        not after a broadcast ping, whose window always runs out); an OS-level serial failure
        becomes a 'port' BusFault."""
        try:
            out = fn(*args)
            if settle:
                self.port.settle()
            else:
                self.port.timed_out = False
            return out
        except PORT_ERRORS as e:
            raise self._port_fault(servo_id, e) from None

    def _read(self, sid: int, reg: tuple[int, int], sign_bit: int | None = None,
              settle: bool = True) -> tuple[int, int]:
        """(value, status error byte) of one register; BusFault on a failed transaction."""
        addr, size = reg
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}[size]
        raw, result, error = self._call(sid, fn, self.port, sid, addr, settle=settle)
        if result != self.sdk.COMM_SUCCESS:
            raise self._fault(sid, result, error)
        return self._decode(raw, size, sign_bit), error

    def _write(self, sid: int, reg: tuple[int, int], value: int) -> int:
        """Write one register and wait for its status; BusFault on failure or a nonzero error byte."""
        addr, size = reg
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}[size]
        result, error = self._call(sid, fn, self.port, sid, addr, value)
        if result != self.sdk.COMM_SUCCESS or self._failure_bits(error):
            raise self._fault(sid, result, error)
        return error

    def read_register(self, sid: int, reg: tuple[int, int]) -> int:
        """One register of servo `sid` (any id, on the bus or not: the set-up tools); BusFault on failure."""
        return self._read(sid, reg)[0]

    def write_register(self, sid: int, reg: tuple[int, int], value: int) -> None:
        """Write one register of servo `sid` and wait for its status; BusFault on failure. EEPROM rules
        (torque off, Feetech's Lock) are the caller's."""
        self._write(sid, reg, value)

    def _uniform(self, attr: str) -> tuple[int, int]:
        regs = {getattr(s.model, attr) for s in self.bus.servos}
        if len(regs) > 1:
            raise PodaError(f"bus '{self.bus.name}': servos disagree on the {attr} register {sorted(regs)}")
        return regs.pop()

    # -- Driver --------------------------------------------------------------------------------
    def open(self) -> None:
        self.sdk = import_sdk(self.sdk_module, self.extra)
        self._codes = {getattr(self.sdk, n): (k, n) for n, k in _CODE_KINDS.items() if hasattr(self.sdk, n)}
        self.ph = self._packet_handler()
        self.port = port_class(self.sdk.PortHandler, self.serial_factory, self.bus.latency_timer_ms)(self.bus.port)
        try:
            ok = self.port.setBaudRate(self.bus.baud)
        except PortInUse as e:
            raise PodaError(f"bus '{self.bus.name}': {e.strerror}") from None
        except (*PORT_ERRORS, ValueError) as e:
            raise PodaError(f"bus '{self.bus.name}': cannot open port {self.bus.port}: {e}") from None
        if not ok:
            raise PodaError(f"bus '{self.bus.name}': port {self.bus.port}: baud {self.bus.baud} "
                            f"is not one the {self.sdk_module} supports")
        if self.bus.servos:
            goal = self._uniform("goal_position")
            self._goal_sign = self.bus.servos[0].model.position_sign_bit
            self._sync_write = self.sdk.GroupSyncWrite(self.port, self.ph, *goal)
            self._stage_write = self.sdk.GroupSyncWrite(self._stage, self.ph, *goal)
            for s in self.bus.servos:
                for group in (self._sync_write, self._stage_write):
                    group.addParam(s.id, self._encode(s.model.centre_ticks, goal[1], self._goal_sign))
            if self.bus.protocol in self.sync_read_protocols:
                self._present = self._uniform("present_position")
                self._sync_read = self.sdk.GroupSyncRead(self.port, self.ph, *self._present)
                for s in self.bus.servos:
                    self._sync_read.addParam(s.id)

    def _info(self, sid: int, model_number: int, model: ServoModel | None) -> ServoInfo:
        firmware = self._read(sid, model.firmware)[0] if model else -1
        return ServoInfo(sid, model_number, model_name(self.bus.protocol, model_number), firmware)

    def _model_of(self, model_number: int) -> ServoModel | None:
        return BY_NUMBER.get((self.bus.protocol, model_number))

    def scan(self, ids) -> list[ServoInfo]:
        found = []
        if self.bus.protocol in self.broadcast_ping_protocols:
            data, result = self._call(None, self.ph.broadcastPing, self.port, settle=False)
            if result not in (self.sdk.COMM_SUCCESS, self.sdk.COMM_RX_TIMEOUT):
                raise self._fault(None, result)
            wanted = set(ids)
            for sid in sorted(data):
                if sid in wanted:
                    number, firmware = data[sid]
                    found.append(ServoInfo(sid, number, model_name(self.bus.protocol, number), firmware))
            return found
        for sid in ids:
            info = self.ping(sid)
            if info is not None:
                found.append(info)
        return found

    def ping(self, sid: int) -> ServoInfo | None:
        """One servo's ping (never a broadcast): what answered at `sid`, None if nothing; BusFault on a
        corrupt or failed reply."""
        number, result, error = self._ping(sid)
        if result == self.sdk.COMM_RX_TIMEOUT:
            return None
        if result != self.sdk.COMM_SUCCESS:
            raise self._fault(sid, result, error)
        return self._info(sid, number, self._model_of(number))

    def _ping(self, sid: int) -> tuple[int, int, int]:
        """(model number, result, error) of a ping; asked once more when the reply came only after
        its timeout (`settle` found it), so a slow servo is not taken for an absent one."""
        out = self._call(sid, self.ph.ping, self.port, sid)
        if out[1] == self.sdk.COMM_RX_TIMEOUT and self.port.late_bytes:
            out = self._call(sid, self.ph.ping, self.port, sid)
        return out

    def identify(self) -> list[ServoInfo]:
        out = []
        for s in self.bus.servos:
            number, result, error = self._ping(s.id)
            if result == self.sdk.COMM_SUCCESS and number != s.model.model_number:
                # a late status to an earlier instruction can pass for this ping's answer: ask again
                # (the line quiet now) before blaming the rig
                number, result, error = self._ping(s.id)
            if result != self.sdk.COMM_SUCCESS:
                raise self._fault(s.id, result, error)
            if number != s.model.model_number:
                raise PodaError(
                    f"bus '{self.bus.name}': servo {s.id}" + (f" ({s.joint})" if s.joint else "") +
                    f": expected {s.model.name} (model number {s.model.model_number}), found "
                    f"{model_name(self.bus.protocol, number)} (model number {number})")
            out.append(self._info(s.id, number, s.model))
        return out

    def configure(self) -> None:
        self.torque(False)
        delay = int(round(self.bus.return_delay_us / 2.0))
        for s in self.bus.servos:
            m = s.model
            eeprom = [(m.return_delay, delay), (m.min_position_limit, s.min_ticks),
                      (m.max_position_limit, s.max_ticks)]
            if m.operating_mode is not None:
                eeprom.append((m.operating_mode, m.position_mode))
            changes = [(reg, v) for reg, v in eeprom if self._read(s.id, reg)[0] != v]
            if changes:
                if m.lock is not None:
                    self._write(s.id, m.lock, 0)
                for reg, v in changes:
                    self._write(s.id, reg, v)
                if m.lock is not None:
                    self._write(s.id, m.lock, 1)
            if m.bus_watchdog is not None:
                # Writing 0 first clears a watchdog error left by an earlier run.
                self._write(s.id, m.bus_watchdog, 0)
                if self.bus.watchdog_ms:
                    self._write(s.id, m.bus_watchdog, max(1, math.ceil(self.bus.watchdog_ms / 20.0)))

    def torque(self, on: bool) -> None:
        try_each(self.bus.servos, lambda s: self._write(s.id, s.model.torque_enable, int(on)))

    def _fill(self, group, ticks: np.ndarray) -> None:
        """The goals (n,) into a GroupSyncWrite's parameters (the SDK's changeParam)."""
        size = group.data_length
        for sid, t in zip(self.ids.tolist(), np.asarray(ticks).tolist()):
            group.changeParam(sid, self._encode(int(t), size, self._goal_sign))

    def prepare_goal(self, ticks: np.ndarray) -> None:
        """The SDK builds the coming goals' sync write now (GroupSyncWrite.txPacket: parameters,
        stuffing, CRC) on a staging copy whose port keeps the packet (`Staging`); `write_goal` of the
        same ticks then only transmits it. Nothing of the bus's port or of its own group is touched."""
        if self._stage_write is None:  # no servos, or not open
            return
        ticks = np.array(ticks, dtype=np.int64)
        self._fill(self._stage_write, ticks)
        ok = self._stage_write.txPacket() == self.sdk.COMM_SUCCESS
        self._staged = (ticks, self._stage.packet) if ok else None

    def write_goal(self, ticks: np.ndarray) -> None:
        staged, self._staged = self._staged, None
        if staged is not None and np.array_equal(staged[0], ticks):
            result = self._call(None, self._transmit, staged[1])
        else:
            self._fill(self._sync_write, ticks)
            result = self._call(None, self._sync_write.txPacket)
        if result != self.sdk.COMM_SUCCESS:
            raise self._fault(None, result)

    def _transmit(self, packet: bytes) -> int:
        """Send a packet the SDK built (`prepare_goal`) as its txPacket would: the port's clearPort,
        then writePort; the SDK's result code."""
        if self.port.is_using:
            return self.sdk.COMM_PORT_BUSY
        self.port.clearPort()
        return self.sdk.COMM_SUCCESS if self.port.writePort(packet) == len(packet) else self.sdk.COMM_TX_FAIL

    def read_present(self) -> np.ndarray:
        """Present positions; a reply whose status error byte is set raises a BusFault "error"
        naming the servo and its hardware-error bits (`_error_bits`), so a servo that dropped
        torque on an error is reported by the feedback reads themselves, moving or not.

        No `settle` after a timeout here: in the stream's frame a drain would cost a second reply
        window, and a late reply can only be taken for the same servo's next read of this same
        register (the SDKs skip status packets of other ids) — a present position one frame old."""
        out, errors = self._positions()
        for s, e in zip(self.bus.servos, errors.tolist()):
            if e:
                raise BusFault(self.bus.name, s.id, "error", None, self._error_bits(s, e))
        return out

    def _positions(self) -> tuple[np.ndarray, np.ndarray]:
        """((n,) present positions, (n,) their status error bytes), in bus order; BusFault naming the
        servo whose reply failed."""
        out = np.empty(len(self.ids), dtype=np.int64)
        errors = np.zeros(len(self.ids), dtype=np.int64)
        if self._sync_read is None:
            for i, s in enumerate(self.bus.servos):
                out[i], errors[i] = self._read(s.id, s.model.present_position, s.model.position_sign_bit,
                                               settle=False)
        else:
            addr, size = self._present
            sign = self.bus.servos[0].model.position_sign_bit if self.bus.servos else None
            result = self._call(None, self._sync_read.txPacket, settle=False)
            if result != self.sdk.COMM_SUCCESS:
                raise self._fault(None, result)
            for i, sid in enumerate(self.ids.tolist()):
                # the SDK's GroupSyncRead.rxPacket, one readRx per servo in id order, keeping the
                # error byte it drops
                data, result, errors[i] = self._call(sid, self.ph.readRx, self.port, sid, size, settle=False)
                if result != self.sdk.COMM_SUCCESS:
                    raise self._fault(sid, result)
                out[i] = self._decode(int.from_bytes(bytes(data[:size]), self.byteorder), size, sign)
        return out, errors

    def _failure_bits(self, error: int) -> int:
        """The bits of a status error byte that mean the instruction was not carried out: all of
        them, except where the byte also flags a latched hardware error (Dynamixel 2.0's alert)."""
        return error

    def _error_bits(self, s: ServoSpec, error: int) -> int:
        """The hardware-error bits behind a status error byte: the byte itself, where it carries
        them (Dynamixel 1.0, Feetech); DynamixelDriver reads the register behind 2.0's alert bit."""
        return error

    def read_health(self) -> Health:
        n = len(self.ids)
        hw, st = np.zeros(n, np.uint8), np.zeros(n, np.uint8)
        temp, load, tripped = np.zeros(n), np.zeros(n, np.int64), np.zeros(n, bool)
        for i, s in enumerate(self.bus.servos):
            m = s.model
            temp[i], e1 = self._read(s.id, m.temperature)
            load[i], e2 = self._read(s.id, m.load, m.load_sign_bit)
            e3 = e4 = 0
            if m.hardware_error is not None:
                hw[i], e3 = self._read(s.id, m.hardware_error)
            else:
                hw[i] = e1 | e2
            if m.bus_watchdog is not None:
                wd, e4 = self._read(s.id, m.bus_watchdog)
                tripped[i] = wd == WATCHDOG_TRIPPED
            st[i] = e1 | e2 | e3 | e4
        return Health(self.ids.copy(), hw, st, temp, load, tripped)

    def close(self) -> list[BusFault]:
        """Torque off on every servo, each tried `TORQUE_OFF_TRIES` times; once the port fails, the rest
        are not tried. One fault per servo not confirmed off (a port failure names them all)."""
        faults: list[BusFault] = []
        if self.port is None or not self.port.is_open:
            return faults
        self.port.is_using = False  # a transaction cut short (a signal during set-up) leaves it marked busy
        lost: BusFault | None = None
        try:
            self.port.ser.reset_input_buffer()  # the reply to a transaction cut short
        except PORT_ERRORS as e:
            lost = BusFault(self.bus.name, None, "port", None, 0, f"{self.bus.port}: {e}")
        faults += off_each(self.bus.name, self.bus.servos, self._torque_off, lost)
        lost = lost or next((f for f in faults if f.kind == "port"), None)
        try:
            self.port.closePort()
        except PORT_ERRORS as e:
            if lost is None:
                faults.append(BusFault(self.bus.name, None, "port", None, 0, f"{self.bus.port}: {e}"))
        return faults

    def _torque_off(self, s: ServoSpec) -> BusFault | None:
        """Torque off on servo `s`; None once confirmed (a reply with an error byte is
        checked by reading the register back), else the last fault."""
        fault: BusFault | None = None
        for _ in range(TORQUE_OFF_TRIES):
            try:
                self._write(s.id, s.model.torque_enable, 0)
                return None
            except BusFault as f:
                fault = f
            try:
                if fault.kind == "error" and self._read(s.id, s.model.torque_enable)[0] == 0:
                    return None
            except BusFault as f:
                fault = f
            if fault.kind == "port":
                break
        return fault
