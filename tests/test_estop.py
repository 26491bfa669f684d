"""E-STOP's shortest path: an `estop` put in the inbox turns torque off through the stream in the
putting thread (`Inbox.on_estop` → `Stream.estop`), not when the frame loop next takes the inbox — so
a frame loop busy computing (or waiting for its slot) does not delay it; the run then ends raising the
E-STOP, nothing sent after it, torque off and confirmed at the close. On the emulated Dynamixel bus,
in process. The studio's E-STOP button puts it from viser's event loop itself (no hop to its thread
pool)."""

from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest

from poda_hw.bridge.stream import Stream, StreamOptions
from poda_hw.live.commands import Command
from poda_hw.live.inbox import Inbox
from poda_hw.live.performer import EStop
from tests.conftest import rig_on_emulated_buses

RATE = 50.0
#: the longest the frame loop stays busy (s) if the test never releases it
BUSY_CAP_S = 10.0


@dataclass(frozen=True)
class _Frame:
    """What the stream needs of a frame: index, t (s), q (n_joints,) rad."""

    index: int
    t: float
    q: np.ndarray


@pytest.fixture
def frames(rig) -> list[_Frame]:
    """1 s of frames, each joint swaying 0.05 rad about the reference pose."""
    q0 = np.asarray(rig.figure.reference_q, dtype=float)
    return [_Frame(k, k / RATE, q0 + 0.05 * np.sin(2 * np.pi * k / RATE)) for k in range(int(RATE))]


def _watched(bus) -> list[tuple[float, str, int, int]]:
    """Every torque and goal write the servos of `bus` take: (perf_counter, "torque" | "goal", servo id,
    the first byte written)."""
    writes: list[tuple[float, str, int, int]] = []
    for s in bus.servos:
        torque, goal, write = s.model.reg("torque_enable").addr, s.model.reg("goal_position").addr, s.bus_write

        def bus_write(addr, data, write=write, torque=torque, goal=goal, sid=s.id):
            if addr in (torque, goal):
                writes.append((time.perf_counter(), "torque" if addr == torque else "goal", sid, data[0]))
            return write(addr, data)
        s.bus_write = bus_write
    return writes


@pytest.mark.dynamixel
def test_an_e_stop_put_in_the_inbox_cuts_torque_at_once_while_the_frame_loop_is_busy(rig, frames):
    (bus,), drivers = rig_on_emulated_buses(rig)
    writes = _watched(bus)
    busy, release, ended = threading.Event(), threading.Event(), {}

    def source():
        for i, frame in enumerate(frames):
            if i == 10:               # computing: the GIL held but for the switch intervals
                busy.set()
                t_end = time.perf_counter() + BUSY_CAP_S
                while not release.is_set() and time.perf_counter() < t_end:
                    pass
            yield frame

    stream = Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.2))
    inbox = Inbox()
    inbox.on_estop = lambda who: stream.estop(EStop(who))       # as cli/_bridge.stream_run wires it

    def run():
        try:
            ended["result"] = stream.run(source())
        except BaseException as e:  # noqa: BLE001 - the E-STOP, looked at below
            ended["raised"] = e
    with stream:
        stream.open()
        t = threading.Thread(target=run, daemon=True)
        t.start()
        assert busy.wait(30)
        assert {s.torque_enabled for s in bus.servos} == {True}
        put_at = time.perf_counter()
        inbox.put(Command.make("estop"), "test")
        back_at = time.perf_counter()
        # back from `put`: torque is off on every servo, the frame loop still busy
        assert {s.torque_enabled for s in bus.servos} == {False} and not release.is_set() and t.is_alive()
        cut = [sid for at, kind, sid, value in writes if put_at < at < back_at and kind == "torque" and value == 0]
        assert sorted(cut) == sorted(s.id for s in bus.servos)                       # each servo's torque off, in `put`
        assert [a.command.kind for a in inbox.take()] == ["estop"]     # left for the frame loop too
        release.set()
        t.join(10)
        assert not t.is_alive() and isinstance(ended.get("raised"), EStop) and ended["raised"].source == "test"
        # no goal after the E-STOP, and torque never on again (the close turns it off once more)
        assert {(kind, value) for at, kind, _, value in writes if at > put_at} == {("torque", 0)}
    assert {s.torque_enabled for s in bus.servos} == {False}            # and off after the close
    assert not stream.estop(EStop("test"))                               # after the close: nothing to do


@pytest.mark.dynamixel
def test_an_e_stop_before_torque_on_keeps_torque_off_and_the_run_raises_it(rig, frames):
    (bus,), drivers = rig_on_emulated_buses(rig)
    writes = _watched(bus)
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.2)) as stream:
        stream.open()
        stream.estop(EStop("test"))
        with pytest.raises(EStop, match="e-stop from test"):
            stream.run(iter(frames))
    assert {s.torque_enabled for s in bus.servos} == {False}
    assert {(kind, value) for _, kind, _, value in writes} == {("torque", 0)}   # not even the start goal


def test_an_inbox_without_on_estop_keeps_the_e_stop_for_the_frame_loop_alone():
    inbox, called = Inbox(), []
    inbox.put(Command.make("estop"), "osc")
    inbox.on_estop = called.append
    inbox.put(Command.make("stop"), "osc")
    assert not called and [a.command.kind for a in inbox.take()] == ["estop", "stop"]
    inbox.put(Command.make("estop"), "keyboard")
    assert called == ["keyboard"] and [a.command.kind for a in inbox.take()] == ["estop"]


def test_the_studio_s_e_stop_is_put_from_viser_s_event_loop_itself():
    viser = pytest.importorskip("viser")
    from poda_hw.studio.panels import Panels
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        inbox, seen = Inbox(), []

        def cut(source: str) -> None:
            try:
                seen.append((source, asyncio.get_running_loop()))
            except RuntimeError:           # no event loop in this thread: viser's pool, or the caller's
                seen.append((source, None))
        inbox.on_estop = cut
        p = Panels(server, inbox, gaits=["walk"], postures=[], speed_mps=0.03, period_s=1.2, duty=0.75)
        p.estop.value = True               # a click (the page's is awaited by the loop as it takes it)
        end = time.monotonic() + 10
        while not seen and time.monotonic() < end:
            time.sleep(0.01)
        assert len(seen) == 1 and seen[0][0] == "studio" and seen[0][1] is not None, seen
        assert [a.command.kind for a in inbox.take()] == ["estop"]
    finally:
        server.stop()
