"""The one driver interface every servo back end implements, and the faults it reports.

Modelled on LeRobot's `MotorsBus` (one object per serial bus, sync reads and writes keyed by servo id)
and Upkie's backends (a per-cycle `write goal / read present` pair the caller paces). A driver is built
from a `BusSpec` (one bus of a rig, or a bare port for `poda scan`) and is used as:

    drv.open(); drv.identify(); drv.configure(); drv.torque(True)
    per frame: drv.write_goal(ticks (n,)); ticks = drv.read_present()
    lower rate: drv.read_health()
    finally:   drv.close()   # torque off, always

Servo order is `bus.servos` order everywhere; tick arrays are (n_servos,) int64. Bus faults are raised
as `BusFault` carrying the servo id and the SDK's own result code; drivers never print and never retry
(the stream counts and retries inside its frame budget).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import PodaError
from .models import ServoModel

#: Kinds of bus fault, from the caller's point of view.
FAULT_KINDS = {
    "timeout": "no status packet",
    "corrupt": "incorrect status packet",
    "error": "servo reported an error",
    "port": "serial port failed",
    "tx": "could not transmit",
    "busy": "port busy",
    "unavailable": "not available on this protocol",
}


class BusFault(PodaError):
    """A failed transaction on a live bus.

    `kind` is a key of FAULT_KINDS; `code` the SDK's result code (e.g. dynamixel_sdk COMM_RX_TIMEOUT
    −3001, COMM_RX_CORRUPT −3002; scservo_sdk −6, −7) or None for an OS-level port failure; `error` the
    status packet's error byte (Dynamixel 2.0: bit 7 = hardware alert); `servo_id` None for a
    broadcast or a bus-wide failure; `what`, where given, says in the transport's own words what
    FAULT_KINDS says for a servo wire (an I²C NACK is a "timeout": no device answered).
    """

    def __init__(self, bus: str, servo_id: int | None, kind: str, code: int | None = None,
                 error: int = 0, detail: str = "", what: str = ""):
        self.bus, self.servo_id, self.kind, self.code, self.error, self.detail = (
            bus, servo_id, kind, code, error, detail)
        who = f"bus '{bus}'" + (f": servo {servo_id}" if servo_id is not None else "")
        what = what or FAULT_KINDS[kind]
        if kind == "error":
            what += f" (error byte 0x{error:02X})"
        if detail:
            what += f" ({detail})"
        super().__init__(f"{who}: {what}")


def try_each(servos, fn: Callable[[ServoSpec], object]) -> None:
    """`fn(s)` on every servo, all tried: a 'port' BusFault is raised at once (the line is gone), any
    other the first one once every servo was tried."""
    first = None
    for s in servos:
        try:
            fn(s)
        except BusFault as f:
            if f.kind == "port":
                raise
            first = first or f
    if first is not None:
        raise first


def off_each(bus: str, servos, off: Callable[[ServoSpec], BusFault | None],
             lost: BusFault | None = None) -> list[BusFault]:
    """Torque off on each servo (`off(s)`: None once confirmed, else its fault) until the port fails
    (or from the start, given the port's fault `lost`): from then on each servo left is named with
    the port's fault, not tried. The faults met, one per servo not confirmed off."""
    faults: list[BusFault] = []
    for s in servos:
        fault = off(s) if lost is None else None
        if fault is not None and fault.kind == "port":
            lost = fault
        if lost is not None:
            fault = BusFault(bus, s.id, "port", None, 0, lost.detail)
        if fault is not None:
            faults.append(fault)
    return faults


@dataclass(frozen=True)
class ServoSpec:
    """One servo on a bus: id, model, the tick range its joint may use (written as position limits),
    and the joint it drives (for messages)."""

    id: int
    model: ServoModel
    min_ticks: int
    max_ticks: int
    joint: str = ""


@dataclass(frozen=True)
class BusSpec:
    """One serial bus: which driver, where, how fast, which protocol, and its servos."""

    name: str
    driver: str
    port: str
    baud: int = 1_000_000
    protocol: str | None = None
    servos: tuple[ServoSpec, ...] = ()
    return_delay_us: int = 0
    watchdog_ms: int = 0  # Dynamixel 2.0 bus watchdog; 0 = off
    # the USB adapter's latency timer (ms) the reply timeouts allow for: the SDKs assume an FTDI's
    # default 16 ms (a silent servo then costs ~34 ms); set the adapter to 1 ms and this to 1
    latency_timer_ms: int = 16
    frequency_hz: float = 50.0  # a PWM board's output frequency (hobby servos: 50 Hz)
    board: str = ""  # the controller board's model where a driver knows several (Driver.boards)
    fast_sync_read: bool = True  # Dynamixel 2.0: read positions by Fast Sync Read where every servo can

    @property
    def ids(self) -> np.ndarray:
        """(n_servos,) int64 servo ids in bus order."""
        return np.array([s.id for s in self.servos], dtype=np.int64)


@dataclass(frozen=True)
class ServoInfo:
    """What a ping found: id, model number and name, firmware version."""

    id: int
    model_number: int
    model: str
    firmware: int


@dataclass(frozen=True)
class Health:
    """Slow-rate servo state, each (n_servos,) in bus order.

    hardware_error: the hardware-error register (Dynamixel X: Hardware Error Status; Feetech: Status),
    or, where the model has none (AX-12A), the status packet's error byte. status_error: the error
    byte of the replies to these reads. load_raw: the signed load register, unit per model
    (`ServoModel.load_unit`). watchdog_tripped: the bus watchdog stopped the servo (goal writes are
    refused until `configure()` clears it); always False where the model has no watchdog.
    voltage_v: the input voltage where the driver reads it (None: not read).
    """

    ids: np.ndarray
    hardware_error: np.ndarray
    status_error: np.ndarray
    temperature_c: np.ndarray
    load_raw: np.ndarray
    watchdog_tripped: np.ndarray
    voltage_v: np.ndarray | None = None


class Driver(ABC):
    """A servo bus back end, found by name through the `poda_hw.drivers` entry-point group.

    Class data the rig loader validates against: `protocols` (None: any), `bauds` (None: any) and
    `max_id` (the highest servo id or channel); `boards` {board model: its highest channel} where the
    driver drives several boards (the rig's `board` key names one, required). `feedback` False: the
    servos report nothing (`read_present` and `read_health` raise BusFault 'unavailable'; the stream
    starts from a declared pose and reads nothing back). `transport`: "serial" or "i2c". `serial_factory`, when given,
    replaces opening `bus.port` with the object it returns (pyserial-like for "serial", smbus2.SMBus-like
    for "i2c": the in-process emulated bus); everything above the transport is unchanged.
    """

    protocols: tuple[str, ...] | None = None
    bauds: tuple[int, ...] | None = None
    max_id: int = 252
    boards: dict[str, int] | None = None
    feedback: bool = True
    transport: str = "serial"

    def __init__(self, bus: BusSpec, serial_factory: Callable[[], object] | None = None):
        self.bus = bus
        self.serial_factory = serial_factory

    @classmethod
    def check_buses(cls, buses: list[BusSpec]) -> list[tuple[int, str]]:
        """Constraints across all of a rig's buses on this driver: (bus index, message) per problem."""
        return []

    @classmethod
    def check_bus(cls, bus: BusSpec) -> list[tuple[str, str]]:
        """Constraints of one bus on this driver: (rig key of the bus, message) per problem."""
        return []

    @classmethod
    def wire_s(cls, bus: BusSpec) -> tuple[float, float] | None:
        """Seconds of wire a frame takes on `bus` at its baud: (the goals' write, the present
        positions' read, replies included); None where the driver does not say (the rate check then
        knows no wire limit for it)."""
        return None

    @abstractmethod
    def open(self) -> None:
        """Open the port; PodaError naming the port if it will not open."""

    @abstractmethod
    def scan(self, ids: range | list[int]) -> list[ServoInfo]:
        """Ping `ids` and describe each servo that answers."""

    @abstractmethod
    def identify(self) -> list[ServoInfo]:
        """Ping every servo of the bus; PodaError naming bus, id, expected and found model."""

    @abstractmethod
    def configure(self) -> None:
        """Torque off, then return delay, position mode, position limits, bus watchdog."""

    @abstractmethod
    def torque(self, on: bool) -> None:
        """Torque on or off on every servo (all are tried; the first fault is raised)."""

    @abstractmethod
    def write_goal(self, ticks: np.ndarray) -> None:
        """Goal positions (n_servos,) in one sync write."""

    def prepare_goal(self, ticks: np.ndarray) -> None:
        """Optional: do now, on the caller's thread, the work of a coming `write_goal(ticks)` (the
        stream calls it in the slack before the slot, while the bus's own thread may be reading), so
        that the write itself only transmits. It must touch nothing the bus's thread uses; a
        `write_goal` of other ticks discards it. Default: nothing to prepare."""
        return None

    @abstractmethod
    def read_present(self) -> np.ndarray:
        """Present positions (n_servos,) int64."""

    @abstractmethod
    def read_health(self) -> Health:
        """Hardware error, temperature and load of every servo."""

    @abstractmethod
    def close(self) -> list[BusFault]:
        """Torque off on every servo, close the port; return the faults met (never raises them)."""

    def __enter__(self) -> Driver:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
