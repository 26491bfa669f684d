"""Shared fixtures and helpers: the optional extras, the in-process emulated buses of a rig, shipped
figures and engine recordings, and an exact clock for the stream.

Extras: a test marked `dynamixel`, `feetech`, `sim` or `live` is skipped (pytest.importorskip) when that extra's
package is missing, and `-m "not sim"` deselects it; a file that imports an extra at its top calls
`pytest.importorskip` itself, before that import.
"""

from __future__ import annotations

import functools
import io
import os
import signal
import threading
import time
import types
import warnings
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.bridge import stream as stream_module
from poda_hw.bridge import worker as worker_module
from poda_hw.bridge.recording import Recorder
from poda_hw.bridge.rig import Rig, load_rig
from poda_hw.drivers.base import BusSpec, Driver
from poda_hw.drivers.registry import load_driver
from poda_hw.figure.model import Figure
from poda_hw.locomotion.engine import Engine
from poda_hw.sim.bus import EmulatedBus

# headless rendering for every MuJoCo import after this (none of the imports above loads MuJoCo)
os.environ.setdefault("MUJOCO_GL", "egl")

#: marker -> (module the extra installs, pip extra)
EXTRAS = {
    "dynamixel": ("dynamixel_sdk", "dynamixel"),
    "feetech": ("scservo_sdk", "feetech"),
    "sim": ("mujoco", "sim"),
    "live": ("pythonosc", "live"),
    "studio": ("viser", "studio"),
}


def needs(marker: str) -> types.ModuleType:
    """The extra's module, or skip the calling test (or module) naming the pip extra."""
    module, extra = EXTRAS[marker]
    return pytest.importorskip(module, reason=f"{module} not installed: pip install 'poda_hw[{extra}]'")


def pytest_configure(config: pytest.Config) -> None:
    """Ctrl-C as Python's default in this process and the processes it starts: a shell without job control
    starts a background `make test &` (and nohup its command) with SIGINT ignored, which every child
    inherits — then the tests that stop `poda emulate` or a walk with SIGINT, and the ones that check the
    handlers a run leaves, fail on the caller's setting, not the code's."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_runtest_setup(item: pytest.Item) -> None:
    for marker in EXTRAS:
        if item.get_closest_marker(marker) is not None:
            needs(marker)


# -- figures and engine recordings ---------------------------------------------------------------------

@functools.cache
def shipped_figure(name: str) -> Figure:
    """A shipped figure, loaded once per process (tests read it, never change it)."""
    return load_figure(name)


def record(engine: Engine, seconds: float) -> dict[str, np.ndarray]:
    """The Recorder arrays of `seconds` of `engine`'s frames."""
    rec = Recorder(engine.figure.joint_names, engine.figure.leg_names, engine.rate_hz)
    for frame in engine.run(seconds):
        rec.add(frame)
    return rec.arrays()


# -- rigs on the in-process emulated bus ---------------------------------------------------------------

@pytest.fixture(scope="module")
def rig() -> Rig:
    """The shipped Dynamixel quadruped rig (one bus, 12 XL430-W250)."""
    return load_rig("dxl_quadruped")


def emulated_bus(spec: BusSpec, **kw) -> EmulatedBus:
    """An in-process emulated bus holding `spec`'s servos (same ids and models); `kw` go to EmulatedBus."""
    return EmulatedBus(spec.protocol, {s.id: s.model.name for s in spec.servos}, **kw)


def driver_on(spec: BusSpec, bus: EmulatedBus) -> Driver:
    """`spec`'s registered driver talking to `bus` in process (not opened)."""
    return load_driver(spec.driver)(spec, serial_factory=bus.serial)


def rig_on_emulated_buses(rig: Rig, **kw) -> tuple[list[EmulatedBus], list[Driver]]:
    """One emulated bus per rig bus and the rig's driver on each, in `rig.buses` order."""
    buses = [emulated_bus(b, **kw) for b in rig.buses]
    return buses, [driver_on(b, em) for b, em in zip(rig.buses, buses)]


def cli_with_emulated_buses(argv: list[str], mp: pytest.MonkeyPatch) -> tuple[int, list[str], list[EmulatedBus]]:
    """(exit code, stderr lines, the emulated buses `--port emulated` built) of `poda ARGV` run in process
    with warnings as errors (a warning would be a second line); `mp` may patch more before the call."""
    from poda_hw.cli import _drivers as drivers_cli
    from poda_hw.cli import main
    buses: list[EmulatedBus] = []
    build = drivers_cli.emulated_bus

    def keep(*args, **kw):
        buses.append(build(*args, **kw))
        return buses[-1]

    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("error")
        mp.setattr(drivers_cli, "emulated_bus", keep)
        code = main(argv)
    return code, err.getvalue().splitlines(), buses


def sdk_bus(protocol: str = "2.0", servos: dict[int, str] | None = None, sdk: types.ModuleType | None = None,
            **kw) -> tuple[EmulatedBus, object]:
    """(EmulatedBus, the SDK's PortHandler opened on it in process); by default two XL430-W250 (ids 1, 2)
    and dynamixel_sdk. `kw` go to EmulatedBus."""
    from poda_hw.sim.transport import sdk_port
    bus = EmulatedBus(protocol, servos or {1: "XL430-W250", 2: "XL430-W250"}, **kw)
    port = sdk_port(bus, sdk or needs("dynamixel"))
    assert port.openPort()
    return bus, port


# -- an exact clock for the stream ---------------------------------------------------------------------

class StreamClock:
    """The stream's clock made exact: `perf_counter` reads a virtual time that moves only by the stream's
    own sleeps (each still waits as long on the wall clock, so the emulated servos get the time they
    move in) and by `lose(dt_s)`. Time the stream spends working is then free, so a frame is late or
    skipped only where a test loses time on purpose — whatever else loads the machine."""

    def __init__(self) -> None:
        self._now = time.perf_counter()
        self._lock = threading.Lock()

    def perf_counter(self) -> float:
        with self._lock:
            return self._now

    def sleep(self, dt_s: float) -> None:
        time.sleep(dt_s)
        with self._lock:
            self._now += dt_s

    def lose(self, dt_s: float) -> None:
        """Let `dt_s` pass on the stream's clock at once (an overrun of that length)."""
        with self._lock:
            self._now += dt_s


@pytest.fixture
def stream_clock(monkeypatch) -> StreamClock:
    """Runs poda_hw.bridge.stream and its bus workers (poda_hw.bridge.worker) on a StreamClock."""
    clock = StreamClock()
    for module in (stream_module, worker_module):
        monkeypatch.setattr(module, "time", types.SimpleNamespace(perf_counter=clock.perf_counter,
                                                                  sleep=clock.sleep))
    return clock
