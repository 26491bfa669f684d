"""A bare servo bus for the set-up tools (`poda setup`, `poda scan`): one port, one protocol, one baud,
no rig; the servos found on it at every baud their protocol allows.

All packets go through the protocol's driver (drivers/dynamixel.py, drivers/feetech.py: the vendor
SDKs; drivers/lx16a.py: HiWonder's commands). The bauds tried for a protocol are those its SDK can open
that some servo model of the protocol can select (drivers/models.py `ServoModel.bauds`): Dynamixel 2.0
9600 … 4 M (4.5 M is beyond dynamixel_sdk), AX-12A 9600 … 1 M, Feetech 38 400 … 1 M without 76 800
(not in scservo_sdk), LX-16A 115 200 only.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..drivers.base import BusFault, BusSpec, ServoInfo
from ..drivers.models import MODELS, ServoModel, protocol_max_id
from ..drivers.registry import driver_names, load_driver
from ..errors import PodaError

if TYPE_CHECKING:  # drivers.sdkbus loads termios: only when a bus opens
    from ..drivers.lx16a import Lx16aDriver
    from ..drivers.sdkbus import SdkDriver

#: the servo protocols, in the order `poda scan` and `poda setup` try them without --protocol
PROTOCOLS = ("2.0", "1.0", "sts", "scs")
#: up to this many ids are pinged one by one (a broadcast ping's window is ~0.8 s, a unicast ping's ~2 ms)
FEW_IDS = 8


def driver_for(protocol: str) -> str:
    """The installed driver that speaks `protocol` (found from the drivers' own data)."""
    for name in driver_names():
        try:
            cls = load_driver(name)
        except PodaError:
            continue
        if cls.protocols and protocol in cls.protocols:
            return name
    raise PodaError(f"no installed driver speaks protocol {protocol}")


def models_of(protocol: str) -> list[ServoModel]:
    return [m for m in MODELS.values() if m.protocol == protocol]


def bauds_for(protocol: str) -> list[int]:
    """Every baud a servo of `protocol` may be set to that its SDK can open, fastest first."""
    sdk = load_driver(driver_for(protocol)).bauds or ()
    return sorted({b for m in models_of(protocol) for b in m.bauds if b in sdk}, reverse=True)


def sdk_of(protocol: str) -> str:
    """The name of the vendor SDK the protocol's driver speaks through (for messages)."""
    return getattr(load_driver(driver_for(protocol)), "sdk_module", driver_for(protocol))


def max_id(protocol: str) -> int:
    """The highest id any servo model of `protocol` takes."""
    top = protocol_max_id(protocol)
    assert top is not None, protocol
    return top


@contextlib.contextmanager
def bus(port: str, protocol: str, baud: int, latency_timer_ms: int = 16,
        serial_factory: Callable[[], object] | None = None) -> Iterator[SdkDriver | Lx16aDriver]:
    """The protocol's driver open on `port` at `baud`, with no servos of its own (closing it sends
    nothing); `serial_factory` as for any driver (the in-process emulated bus). A register protocol's
    driver (SdkDriver: `read_register`, `write_register`) or the LX-16A's (its commands)."""
    from ..drivers.lx16a import Lx16aDriver
    from ..drivers.sdkbus import SdkDriver
    name = driver_for(protocol)
    drv = load_driver(name)(BusSpec("setup", name, port, baud, protocol, latency_timer_ms=latency_timer_ms),
                            serial_factory=serial_factory)
    if not isinstance(drv, (SdkDriver, Lx16aDriver)):
        raise PodaError(f"protocol {protocol}: driver '{name}' cannot set servos up (no id or register access)")
    drv.open()
    try:
        yield drv
    finally:
        drv.close()


@dataclass(frozen=True)
class Found:
    """A servo that answered: its ping, the baud it answered at, and its model (None: unknown)."""

    info: ServoInfo
    protocol: str
    baud: int
    collided: bool = False  # replies garbled: more than one servo answers at this id

    @property
    def model(self) -> ServoModel | None:
        m = MODELS.get(self.info.model)
        return m if m is not None and m.protocol == self.protocol else None

    def line(self) -> str:
        if self.collided:
            return (f"{self.info.id:>3}  replies collide: more than one servo answers at this id "
                    f"(protocol {self.protocol}, {self.baud} baud)")
        return (f"{self.info.id:>3}  {self.info.model:<12} firmware {self.info.firmware:<4} "
                f"protocol {self.protocol:<4} {self.baud} baud")


def find(drv: SdkDriver | Lx16aDriver, ids: list[int], baud: int) -> list[Found]:
    """Ping `ids` on an open bus (a few ids one by one, many by the driver's scan: Protocol 2.0's
    broadcast ping); an id whose replies arrive corrupt is reported as collided (two servos at one id
    answer at once), not as a fault."""
    protocol = drv.bus.protocol
    assert protocol is not None
    if len(ids) > FEW_IDS:
        try:
            return [Found(i, protocol, baud) for i in drv.scan(ids)]
        except BusFault as f:
            if f.kind != "corrupt":
                raise
    out = []
    for sid in ids:
        try:
            info = drv.ping(sid)
        except BusFault as f:
            if f.kind != "corrupt":
                raise
            out.append(Found(ServoInfo(sid, -1, "?", -1), protocol, baud, collided=True))
            continue
        if info is not None:
            out.append(Found(info, protocol, baud))
    return out


def find_everywhere(port: str, protocols: list[str], ids: list[int] | None = None,
                    bauds: list[int] | None = None, latency_timer_ms: int = 16,
                    serial_factory: Callable[[], object] | None = None) -> list[Found]:
    """`find` at every baud of each protocol (`bauds` instead, where given), pinging `ids` (default:
    every id the protocol takes; those above it are skipped)."""
    out: list[Found] = []
    for protocol in protocols:
        top = max_id(protocol)
        for baud in bauds or bauds_for(protocol):
            with bus(port, protocol, baud, latency_timer_ms, serial_factory) as drv:
                out += find(drv, list(range(top + 1)) if ids is None else [i for i in ids if i <= top], baud)
    return read_right(out)


def read_right(found: list[Found]) -> list[Found]:
    """Drop the misreadings of a servo found under several protocols: Dynamixel 1.0 and Feetech share
    one framing, so an STS3215 answers a 1.0 ping too (and an SCS ping, read big-endian), with the model
    number read from the wrong register or in the wrong byte order. Where one protocol names a known
    model at an id and baud, the unknown ones there are dropped."""
    known = {(f.info.id, f.baud) for f in found if f.model is not None}
    return [f for f in found if f.model is not None or f.collided or (f.info.id, f.baud) not in known]
