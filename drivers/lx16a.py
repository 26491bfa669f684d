"""HiWonder/LewanSoul LX-16A serial bus servos (frames: `lx16a_wire`), on a half-duplex adapter.

No registers and no sync write: a frame's goals are one SERVO_MOVE_TIME_WRITE per servo (10 bytes
each, sent in one write()), time 0 (the servo's own speed: the safety layer's slew cap spaces the
goals); present positions are one SERVO_POS_READ per servo (6 bytes out, 8 back). Writes are not
answered, so torque (LOAD_OR_UNLOAD_WRITE) is read back with LOAD_OR_UNLOAD_READ until it is
confirmed, and `close()` first unloads every servo on the wire at once (broadcast id 254), then each
of the rig's, confirmed.

Health (HiWonder's protocol has no error byte): temperature (TEMP_READ), input voltage (VIN_READ) and
the motor's load state (LOAD_OR_UNLOAD_READ), against the limits `configure()` read
(TEMP_MAX_LIMIT_READ, VIN_LIMIT_READ). `Health.hardware_error` bits: OVER_TEMPERATURE and
OVER_VOLTAGE as the servo's LED_ERROR codes (1, 2), and UNLOADED: the motor is unloaded although this
driver loaded it (the servo's protection against heat, voltage or a locked rotor drops the load).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import PodaError
from . import lx16a_wire as w
from .base import BusFault, BusSpec, Driver, Health, ServoInfo, ServoSpec, off_each, try_each
from .models import model_name
from .ports import PortInUse, open_exclusive, release, wait_input
from .sdkbus import PORT_ERRORS, TORQUE_OFF_TRIES

#: HiWonder's LX-16A specifications: working voltage 6-8.4 V (the rig's speeds are its 6 V ones)
SUPPLY_MV = (6000, 8400)
#: Health.hardware_error bits
OVER_TEMPERATURE, OVER_VOLTAGE, UNLOADED = 0x01, 0x02, 0x80
#: bits on the wire for one byte (8N1)
BITS_PER_BYTE = 10
#: a MOVE_TIME_WRITE is 10 bytes; a read request 6 (no parameters), its reply 6 + its parameters
MOVE_BYTES, READ_REQUEST_BYTES = 10, 6


def reply_window_s(n_bytes: int, latency_timer_ms: float) -> float:
    """How long to wait for a reply once a request went out: `n_bytes` (request and reply) on the wire
    plus two USB latency-timer periods and 2 ms (the vendor SDKs' formula, `sdkbus.port_class`)."""
    return n_bytes * BITS_PER_BYTE / w.BAUD + (2.0 * latency_timer_ms + 2.0) / 1000.0


class Lx16aDriver(Driver):
    """One LX-16A bus; servo order is `bus.servos` order, ticks are positions 0..1000 (int64)."""

    protocols = ("lx16a",)
    bauds = (w.BAUD,)
    max_id = w.MAX_ID

    def __init__(self, bus: BusSpec, serial_factory=None):
        super().__init__(bus, serial_factory)
        self.ser = None
        self._rx = bytearray()
        self.ids = bus.ids
        self._loaded = False
        self._temp_limit_c = np.full(len(bus.servos), np.inf)
        self._vin_limits_mv = np.tile([0.0, np.inf], (len(bus.servos), 1))

    @classmethod
    def wire_s(cls, bus: BusSpec) -> tuple[float, float]:
        """One MOVE_TIME_WRITE per servo; one POS_READ and its reply per servo (18 servos: 15.6 ms of
        goals, 21.9 ms of reads at 115 200 baud)."""
        byte_s = BITS_PER_BYTE / bus.baud
        n = len(bus.servos)
        pos_read = 2 * READ_REQUEST_BYTES + w.REPLY_PARAMS[w.POS_READ]
        return n * MOVE_BYTES * byte_s, n * pos_read * byte_s

    # -- the line ------------------------------------------------------------------------------
    def _port_fault(self, servo_id: int | None, exc: BaseException) -> BusFault:
        return BusFault(self.bus.name, servo_id, "port", None, 0, f"{self.bus.port}: {exc}")

    def _send(self, data: bytes, servo_id: int | None = None) -> None:
        """Discard unread input (a late answer), then transmit."""
        try:
            self.ser.reset_input_buffer()
            self._rx.clear()
            self.ser.write(data)
        except PORT_ERRORS as e:
            raise self._port_fault(servo_id, e) from None

    def _ask(self, servo_id: int, cmd: int) -> w.Reply:
        """One read command and its reply; BusFault timeout, corrupt or port."""
        self._send(w.frame(servo_id, cmd), servo_id)
        n = 2 * READ_REQUEST_BYTES + w.REPLY_PARAMS[cmd]  # the request and its reply
        deadline = time.monotonic() + reply_window_s(n, self.bus.latency_timer_ms)
        try:
            while True:
                self._rx += self.ser.read(4096)
                try:
                    reply, used = w.find_reply(self._rx, servo_id, cmd)
                except w.BadChecksum as e:
                    del self._rx[:e.args[1]]
                    raise BusFault(self.bus.name, servo_id, "corrupt", detail=f"bad checksum: {e.args[0]}") \
                        from None
                del self._rx[:used]
                if reply is not None:
                    return reply
                left = deadline - time.monotonic()
                if left <= 0 or not wait_input(self.ser, left):
                    raise BusFault(self.bus.name, servo_id, "timeout", detail=f"no reply to command {cmd}")
        except PORT_ERRORS as e:
            raise self._port_fault(servo_id, e) from None

    # -- Driver --------------------------------------------------------------------------------
    def open(self) -> None:
        if self.bus.baud != w.BAUD:
            raise PodaError(f"bus '{self.bus.name}': the LX-16A talks at {w.BAUD} baud only, not {self.bus.baud}")
        try:
            if self.serial_factory is not None:
                self.ser = self.serial_factory()
                self.ser.baudrate = w.BAUD  # as pyserial's open sets it
            else:
                self.ser = open_exclusive(self.bus.port, w.BAUD)
        except PortInUse as e:
            raise PodaError(f"bus '{self.bus.name}': {e.strerror}") from None
        except (*PORT_ERRORS, ValueError) as e:
            raise PodaError(f"bus '{self.bus.name}': cannot open port {self.bus.port}: {e}") from None

    def scan(self, ids) -> list[ServoInfo]:
        return [info for info in map(self.ping, ids) if info is not None]

    # -- the set-up tools (poda setup): any id, on the bus or not -------------------------------
    def ping(self, sid: int) -> ServoInfo | None:
        """SERVO_ID_READ to `sid`: what answered (the protocol names no model: an LX-16A), None if
        nothing did; BusFault 'corrupt' when the reply is garbled (two servos at one id answer at once)."""
        try:
            reply = self._ask(sid, w.ID_READ)
        except BusFault as f:
            if f.kind == "timeout":
                return None
            raise
        return ServoInfo(reply.params[0], 0, model_name("lx16a", 0), 0)

    def change_id(self, sid: int, new_id: int) -> None:
        """Unload servo `sid`, then SERVO_ID_WRITE `new_id` (kept in the servo's flash; not answered:
        the caller pings `new_id` to confirm)."""
        self._send(w.frame(sid, w.LOAD_OR_UNLOAD_WRITE, b"\x00"), sid)
        self._send(w.frame(sid, w.ID_WRITE, bytes([new_id])), sid)

    def led(self, sid: int, on: bool) -> None:
        """SERVO_LED_CTRL_WRITE: the LED on (0) or off (1) (not answered)."""
        self._send(w.frame(sid, w.LED_CTRL_WRITE, bytes([0 if on else 1])), sid)

    def led_is_on(self, sid: int) -> bool:
        """SERVO_LED_CTRL_READ: 0 = on, 1 = off."""
        return self._ask(sid, w.LED_CTRL_READ).params[0] == 0

    def identify(self) -> list[ServoInfo]:
        """ID_READ to every servo (the protocol names no model: any servo speaking it passes)."""
        return [ServoInfo(self._ask(s.id, w.ID_READ).params[0], s.model.model_number, s.model.name, 0)
                for s in self.bus.servos]

    def configure(self) -> None:
        """Unload; position (servo) mode; angle limits written where they differ (the servo keeps them
        in flash); the temperature and voltage limits read for `read_health`; a servo whose input
        voltage is outside the LX-16A's working range (SUPPLY_MV) is refused (PodaError)."""
        self.torque(False)
        for i, s in enumerate(self.bus.servos):
            mode = self._ask(s.id, w.OR_MOTOR_MODE_READ)
            if mode.params[0] != 0:
                self._send(w.frame(s.id, w.OR_MOTOR_MODE_WRITE, bytes(4)), s.id)
            limits = self._ask(s.id, w.ANGLE_LIMIT_READ)
            if (limits.u16(0), limits.u16(1)) != (s.min_ticks, s.max_ticks):
                self._send(w.frame(s.id, w.ANGLE_LIMIT_WRITE, w.u16(s.min_ticks) + w.u16(s.max_ticks)), s.id)
                limits = self._ask(s.id, w.ANGLE_LIMIT_READ)
                if (limits.u16(0), limits.u16(1)) != (s.min_ticks, s.max_ticks):
                    raise BusFault(self.bus.name, s.id, "error", detail=(
                        f"angle limits read back {limits.u16(0)}..{limits.u16(1)}, not {s.min_ticks}..{s.max_ticks}"))
            self._temp_limit_c[i] = self._ask(s.id, w.TEMP_MAX_LIMIT_READ).params[0]
            vin = self._ask(s.id, w.VIN_LIMIT_READ)
            self._vin_limits_mv[i] = vin.u16(0), vin.u16(1)
            mv = self._ask(s.id, w.VIN_READ).u16()
            if not SUPPLY_MV[0] <= mv <= SUPPLY_MV[1]:
                raise PodaError(f"bus '{self.bus.name}': servo {s.id}" + (f" ({s.joint})" if s.joint else "") +
                                f": input {mv / 1000:.2f} V, outside the LX-16A's {SUPPLY_MV[0] / 1000:g}-"
                                f"{SUPPLY_MV[1] / 1000:g} V working range: check its supply")

    def _load(self, s: ServoSpec, on: bool) -> None:
        """LOAD_OR_UNLOAD_WRITE, confirmed by LOAD_OR_UNLOAD_READ; BusFault 'error' if the servo
        keeps the other state (a protection holding the motor unloaded)."""
        self._send(w.frame(s.id, w.LOAD_OR_UNLOAD_WRITE, bytes([int(on)])), s.id)
        if self._ask(s.id, w.LOAD_OR_UNLOAD_READ).params[0] != int(on):
            raise BusFault(self.bus.name, s.id, "error", error=UNLOADED if on else 0,
                           detail=f"the motor stayed {'unloaded' if on else 'loaded'}")

    def torque(self, on: bool) -> None:
        self._loaded = bool(on)
        try_each(self.bus.servos, lambda s: self._load(s, on))

    def write_goal(self, ticks: np.ndarray) -> None:
        """One SERVO_MOVE_TIME_WRITE per servo, time 0, all in one write (no reply)."""
        self._send(b"".join(w.move(sid, int(t)) for sid, t in zip(self.ids.tolist(), np.asarray(ticks).tolist())))

    def read_present(self) -> np.ndarray:
        """SERVO_POS_READ of every servo: signed (the protocol says a position may read negative)."""
        return np.array([self._ask(int(sid), w.POS_READ).s16() for sid in self.ids], dtype=np.int64)

    def read_health(self) -> Health:
        n = len(self.ids)
        temp, volts, hw = np.zeros(n), np.zeros(n), np.zeros(n, np.uint8)
        for i, sid in enumerate(self.ids.tolist()):
            temp[i] = self._ask(sid, w.TEMP_READ).params[0]
            mv = self._ask(sid, w.VIN_READ).u16()
            volts[i] = mv / 1000.0
            loaded = self._ask(sid, w.LOAD_OR_UNLOAD_READ).params[0]
            lo, hi = self._vin_limits_mv[i]
            hw[i] = ((OVER_TEMPERATURE if temp[i] >= self._temp_limit_c[i] else 0)
                     | (OVER_VOLTAGE if not lo <= mv <= hi else 0)
                     | (UNLOADED if self._loaded and not loaded else 0))
        return Health(self.ids.copy(), hw, np.zeros(n, np.uint8), temp, np.zeros(n, np.int64),
                      np.zeros(n, bool), volts)

    def close(self) -> list[BusFault]:
        """Unload every servo on the wire (broadcast), then each of the bus's, confirmed, each tried
        TORQUE_OFF_TRIES times; once the port fails, the rest are named, not tried."""
        if self.ser is None:
            return []
        lost: BusFault | None = None
        self._loaded = False
        try:
            self._send(w.frame(w.BROADCAST_ID, w.LOAD_OR_UNLOAD_WRITE, b"\x00"))
        except BusFault as f:
            lost = f
        faults = off_each(self.bus.name, self.bus.servos, self._unload, lost)
        lost = lost or next((f for f in faults if f.kind == "port"), None)
        try:
            if self.serial_factory is None:
                release(self.ser)
            self.ser.close()
        except PORT_ERRORS as e:
            if lost is None:
                faults.append(self._port_fault(None, e))
        self.ser = None
        return faults

    def _unload(self, s: ServoSpec) -> BusFault | None:
        fault: BusFault | None = None
        for _ in range(TORQUE_OFF_TRIES):
            try:
                self._load(s, False)
                return None
            except BusFault as f:
                fault = f
                if f.kind == "port":
                    break
        return fault
