"""A rig's drivers for a command: the `--port` overrides, the in-process emulated bus behind
`--port emulated`, and the one factory that builds a driver per bus (walk, replay, calibrate, demo)."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, TypeAlias

from ..bridge.rig import Rig
from ..drivers.base import BusSpec, Driver
from ..drivers.registry import load_driver
from ..errors import PodaError

if TYPE_CHECKING:  # the emulator (termios, a pty server) loads only for --port emulated
    from ..sim.bus import EmulatedBus
    from ..sim.maestro import EmulatedMaestro
    from ..sim.pca9685 import EmulatedSMBus


#: what `--port emulated` serves a bus with
Emulated: TypeAlias = "EmulatedBus | EmulatedMaestro | EmulatedSMBus"


def port_overrides(rig: Rig, args: Sequence[str]) -> dict[str, str]:
    """{bus name: port} from `--port P` (one-bus rigs) and `--port NAME=P` arguments."""
    names = [b.name for b in rig.buses]
    out = {}
    for a in args:
        name, eq, port = a.partition("=")
        if not eq:
            if len(names) != 1:
                raise PodaError(f"--port {a}: the rig has buses {', '.join(names)}: say which, as NAME=PORT")
            name, port = names[0], a
        if name not in names:
            raise PodaError(f"--port {a}: no bus '{name}' in the rig (buses: {', '.join(names)})")
        out[name] = port
    return out


def emulated_bus(bus: BusSpec, faults: str | None = None, instant: bool = False,
                 wire_timing: bool = False) -> EmulatedBus | EmulatedMaestro:
    """The emulated servos of `bus` (which speaks a wire protocol), or its emulated Maestro board."""
    from ..sim.bus import EmulatedBus
    if bus.driver == "maestro":
        return emulated_maestro(bus, faults, instant)
    assert bus.protocol is not None, "the callers refuse a bus without a servo protocol"
    return EmulatedBus(bus.protocol, {s.id: s.model.name for s in bus.servos}, instant=instant,
                       wire_timing=wire_timing, faults=faults, baud=bus.baud)


def emulated_maestro(bus: BusSpec, faults: str | None = None, instant: bool = False) -> EmulatedMaestro:
    """The bus's Maestro board (sim/maestro.py) with each channel's Min and Max set to its servo's pulse
    range, as the Control Center would; its device number that of the port's '@N' (default 12)."""
    from ..drivers.maestro import parse_port
    from ..sim.maestro import DEFAULT_DEVICE, EmulatedMaestro
    device = parse_port(bus.port)[1]
    return EmulatedMaestro(bus.board, device_number=DEFAULT_DEVICE if device is None else device,
                           ranges_us={s.id: (s.model.min_tick, s.model.max_tick + 1) for s in bus.servos},
                           instant=instant, faults=faults)


def emulated_buses(rig: Rig, faults: str | None = None, instant: bool = False,
                   wire_timing: bool = False) -> dict[str, EmulatedBus | EmulatedMaestro]:
    """{bus name: EmulatedBus or EmulatedMaestro} for every bus of the rig on a serial wire."""
    out = {bus.name: emulated_bus(bus, faults, instant, wire_timing) for bus in rig.buses
           if bus.protocol is not None or bus.driver == "maestro"}
    if not out:
        raise PodaError(f"{rig.path}: no bus of this rig speaks a servo protocol: nothing to emulate")
    return out


def emulated_i2c(faults: str | None) -> EmulatedSMBus:
    """An I²C bus with one emulated PCA9685 at its default address (sim/pca9685.py)."""
    from ..drivers.pca9685 import DEFAULT_ADDRESS
    from ..sim.pca9685 import PCA9685, EmulatedSMBus
    if faults:
        raise PodaError(f"--emulate-faults {faults}: the emulated I²C bus injects no faults")
    return EmulatedSMBus({DEFAULT_ADDRESS: PCA9685()})


def make_drivers(rig: Rig, ports: dict[str, str], driver: str | None = None, faults: str | None = None,
                 instant: bool = False, emulated: dict[str, Emulated] | None = None
                 ) -> tuple[list[Driver], dict[str, Emulated]]:
    """One driver per rig bus, not yet opened: `driver` (if given) replaces every bus's driver and
    `ports` {bus name: port} their ports. A bus on port 'emulated' is served in process by an
    `EmulatedBus` (a wire protocol's servos, with `faults` and `instant`), an `EmulatedMaestro` for the
    maestro driver, or, for an I²C driver, an
    `EmulatedSMBus` with a PCA9685 on it; returned by bus name for the caller to close. Given
    `emulated` (those of an earlier call: the studio arming again), a bus already in it is served by
    the same emulated servos, in their state; new ones are added to it."""
    drivers: list[Driver] = []
    emulated = {} if emulated is None else emulated
    for bus in rig.buses:
        spec = dataclasses.replace(bus, driver=driver or bus.driver, port=ports.get(bus.name, bus.port))
        cls = load_driver(spec.driver)
        if spec.port != "emulated":
            drivers.append(cls(spec))
            continue
        if cls.transport == "i2c":
            i2c = emulated[bus.name] = emulated.get(bus.name) or emulated_i2c(faults)
            drivers.append(cls(spec, serial_factory=lambda i2c=i2c: i2c))
            continue
        if spec.protocol is None and spec.driver != "maestro":
            raise PodaError(f"--port emulated: bus '{bus.name}' has no servo protocol to emulate")
        em = emulated[bus.name] = emulated.get(bus.name) or emulated_bus(spec, faults, instant)
        # in-process: no USB adapter latency
        drivers.append(cls(dataclasses.replace(spec, latency_timer_ms=1), serial_factory=em.serial))
    return drivers, emulated


@contextlib.contextmanager
def torque_off(drivers: list[Driver], emulated: dict[str, Emulated]) -> Iterator[list[Driver]]:
    """The drivers opened, their servos identified and torque off (the puppet moved by hand: calibrate);
    on exit every opened driver is closed (torque off again) and the emulated buses with them."""
    opened: list[Driver] = []
    try:
        for d in drivers:
            d.open()
            opened.append(d)
        for d in drivers:
            d.identify()
            d.torque(False)
        yield drivers
    finally:
        for d in opened:
            d.close()
        for em in emulated.values():
            em.close()
