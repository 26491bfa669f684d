"""The one shutdown path (poda_hw.bridge.shutdown, Stream.close, SdkDriver.close) on the in-process emulated
bus: bounded ramps and a first frame that is not finite refused before torque on, options refused by
name, a signal during torque off recorded and never raised, torque off retried and the servos it could
not reach named, SIGHUP and SIGQUIT, waits a signal cuts short, a rate the bus cannot keep up with. Bus
facts are read from the emulator's side."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading

import numpy as np
import pytest

from poda_hw.bridge.safety import Safety
from poda_hw.bridge.shutdown import Interrupted, Signals, exit_code, shielded
from poda_hw.bridge.stream import EXIT_FAULT, Stream, StreamOptions
from poda_hw.errors import PodaError
from poda_hw.locomotion.engine import Engine
from tests.conftest import rig_on_emulated_buses

RATE = 50.0


@pytest.fixture(scope="module")
def unwatched(tmp_path_factory):
    """The shipped rig without its bus watchdog, for tests of the stream's own fault paths: on a loaded
    test machine a > 100 ms stall of the in-process emulator would trip the watchdog first."""
    from poda_hw.bridge.rig import load_rig, resolve_rig
    path = tmp_path_factory.mktemp("rig") / "dxl_quadruped.toml"
    path.write_text(resolve_rig("dxl_quadruped").read_text().replace("watchdog_ms = 100", "watchdog_ms = 0"))
    return load_rig(str(path))


@pytest.fixture(scope="module")
def frames(rig):
    return list(Engine(rig.figure, gait="walk", period=2.5, rate_hz=RATE).run(0.6))


def within(seconds: float, fn):
    """fn() in a daemon thread: its result, or its exception raised here; fails if it takes longer
    (on the code before the fix these calls never returned)."""
    out: list = []

    def call():
        try:
            out.append((True, fn()))
        except BaseException as e:  # noqa: BLE001 - handed to the test
            out.append((False, e))
    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(seconds)
    assert out, f"still running after {seconds} s"
    ok, value = out[0]
    if not ok:
        raise value
    return value


def torque(bus) -> list[bool]:
    return [s.torque_enabled for s in bus.servos]


# -- item 1: every loop bounded, nothing non-finite reaches the servos ------------------------------

def test_a_ramp_is_bounded_and_refuses_a_target_that_is_not_finite(rig):
    sf = Safety(rig, RATE)
    sf.start(np.full(rig.n_servos, 2048))
    target = np.full(rig.n_servos, 2048.0)
    target[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        within(5.0, lambda: list(sf.ramp(target, 10)))
    far = np.where(np.arange(rig.n_servos) % 2, sf.hi, sf.lo).astype(float)
    goals = within(5.0, lambda: [c.goal for c in sf.ramp(far, 0)])
    assert np.array_equal(goals[-1], far)     # the cap-limited tail reaches it ...
    assert len(goals) == int(np.max(-(-np.abs(far - 2048) // sf.cap)))  # ... in the frames counted up front


@pytest.mark.dynamixel
def test_a_first_frame_that_is_not_finite_is_refused_before_torque_on(rig, frames):
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)
    q = frames[0].q.copy()
    q[rig.servos[4].index] = np.nan
    first = dataclasses.replace(frames[0], q=q)
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s:
        s.open()
        with pytest.raises(PodaError, match=f"frame {first.index}.*{rig.servos[4].name}.*torque stays off"):
            within(10.0, lambda: s.run([first, *frames[1:]]))
        assert not any(torque(bus))  # torque never went on


@pytest.mark.parametrize("field, value", [
    ("rate_hz", 0.0), ("rate_hz", float("nan")), ("rate_hz", float("inf")), ("soft_start_s", -1.0),
    ("soft_start_s", float("nan")), ("soft_stop_s", float("inf")), ("retries", -1), ("feedback_every", 0),
    ("silent_frames", 0), ("health_every_s", -1.0), ("health_every_s", float("nan")), ("hang_s", 0.0),
    ("track_ticks", 0), ("rest_q", np.array([np.nan]))])
def test_stream_options_out_of_range_are_refused_naming_the_field(field, value):
    with pytest.raises(PodaError, match=f"stream option {field}"):
        StreamOptions(**{field: value})


# -- item 2: a signal during torque off; torque off retried; who could not be reached ---------------

@pytest.mark.dynamixel
def test_signals_during_torque_off_are_recorded_and_every_servo_ends_off(rig, frames):
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)
    addr = bus.servos[0].model.reg("torque_enable").addr
    sent: list[signal.Signals] = []
    for servo in bus.servos[:3]:  # SIGTERM, SIGINT, SIGHUP as servos 1..3 turn torque off
        def bus_write(a, data, write=servo.bus_write):
            if a == addr and data[0] == 0 and any(torque(bus)) and len(sent) < 3:  # torque off at the end
                sent.append((signal.SIGTERM, signal.SIGINT, signal.SIGHUP)[len(sent)])
                os.kill(os.getpid(), sent[-1])
            return write(a, data)
        servo.bus_write = bus_write
    with Signals() as sig:
        s = Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1))
        s.open()
        result = s.run(frames, sig)
        assert result.reason == "end" and all(torque(bus))
        faults = s.close()
        assert s.close() == []  # idempotent
    assert faults == [] and not any(torque(bus))
    assert sig.received == sent and sig.signum == signal.SIGTERM


@pytest.mark.dynamixel
def test_torque_off_is_retried_and_the_servos_not_reached_are_named(rig, frames):
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)
    find, misses = bus.find, {3: 2, 5: 99}  # servo 3 misses two torque-off writes, servo 5 all of them

    def find_at_close(sid):
        if closing and misses.get(sid, 0) > 0:
            misses[sid] -= 1
            return None
        return find(sid)
    closing = False
    bus.find = find_at_close
    s = Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1))
    s.open()
    s.run(frames)
    closing = True
    faults = s.close()
    assert [(f.servo_id, f.kind) for f in faults] == [(5, "timeout")]
    assert [i for i, on in zip(range(1, 13), torque(bus)) if on] == [5]


@pytest.mark.dynamixel
def test_a_lost_port_fails_torque_off_fast_and_names_every_servo(rig, frames):
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)
    s = Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1))
    s.open()
    s.run(frames[:5])
    bus.vanish()
    faults = s.close()
    assert [f.servo_id for f in faults] == list(range(1, 13)) and {f.kind for f in faults} == {"port"}


# -- item 3: SIGHUP and SIGQUIT -------------------------------------------------------------------

@pytest.mark.parametrize("signum, code", [(signal.SIGHUP, 129), (signal.SIGQUIT, 131)])
def test_sighup_and_sigquit_are_handled_like_sigint(signum, code):
    before = signal.getsignal(signum)      # SIG_DFL, or SIG_IGN under nohup
    with Signals() as sig:
        assert signal.getsignal(signum) == sig._handle
        with pytest.raises(Interrupted) as e:
            signal.raise_signal(signum)
        assert exit_code(e.value.signum) == code
    assert signal.getsignal(signum) == before


def test_the_shield_records_signals_and_hands_them_on_after():
    with Signals() as sig:
        with shielded() as got:
            signal.raise_signal(signal.SIGTERM)
            signal.raise_signal(signal.SIGQUIT)
            assert sig.signum is None
        assert got == [signal.SIGTERM, signal.SIGQUIT]
        assert sig.received == got and sig.signum == signal.SIGTERM  # noted, not raised


# -- item 9: a signal cuts the clock's sleep short -------------------------------------------------

@pytest.mark.dynamixel
def test_a_signal_ends_a_slow_stream_before_its_next_slot(rig, frames):
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)
    slow = [dataclasses.replace(f, q=frames[0].q) for f in frames[:3]]
    with Signals() as sig, Stream(rig, drivers, StreamOptions(rate_hz=0.2, soft_start_s=0.0)) as s:
        s.open()
        timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        result = s.run(slow, sig)  # slot 0 is due 5 s after the start
        ended = __import__("time").perf_counter()
        timer.join()
    assert result.reason == "SIGINT" and result.exit_code == 130 and sig.signum == signal.SIGINT
    assert ended < s._t0  # woken, not slept to the slot
    assert not any(torque(bus))


@pytest.mark.dynamixel
def test_a_signal_that_ends_the_frames_before_the_first_is_the_runs_exit_status(rig):
    """A live source (poda drive's frames' process) gives up on a signal while the stream waits for its
    first frame: the run is that signal's (SIGHUP: 129), not an ordinary end with no frames (it exited 0
    before: `poda drive` hung up 5 s into its start-up said nothing and exited 0)."""
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)

    def source(sig):
        os.kill(os.getpid(), signal.SIGHUP)   # taken while the source waits, then it ends without a frame
        while sig.signum is None:
            pass
        return
        yield

    with Signals() as sig, Stream(rig, drivers, StreamOptions(rate_hz=RATE)) as s:
        s.open()
        result = s.run(source(sig), sig)
    assert (result.reason, result.exit_code) == ("SIGHUP", 129)
    assert not any(torque(bus))


# -- item 12 (the stream's part): a rate the bus cannot keep up with is a fault -------------------

@pytest.mark.slow
@pytest.mark.dynamixel
def test_a_rate_the_bus_cannot_keep_up_with_ends_as_a_fault(unwatched):
    rig = unwatched
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)
    fast = list(Engine(rig.figure, gait="walk", period=2.5, rate_hz=100).run(50))  # sent 1000× faster
    with Stream(rig, drivers, StreamOptions(rate_hz=100_000, soft_start_s=0.0)) as s:
        s.open()
        result = s.run(fast)
    assert result.reason == "fault" and result.exit_code == EXIT_FAULT
    assert "could not keep up with 100000 Hz" in result.message and "lower --rate" in result.message


@pytest.mark.dynamixel
def test_a_run_that_skips_over_a_tenth_of_its_frames_ends_as_a_fault(unwatched, frames, stream_clock):
    rig = unwatched
    (bus,), drivers = rig_on_emulated_buses(rig, instant=True)

    def losing():
        for k, f in enumerate(frames):
            if k % 4 == 1:
                stream_clock.lose(2.5 / RATE)  # that frame's slot is more than a period past: skipped
            yield f
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s:
        s.open()
        result = s.run(losing())
    assert result.skipped > 0.1 * len(frames)
    assert result.reason == "fault" and result.exit_code == EXIT_FAULT
    assert f"{result.skipped} of {result.frames + result.skipped} frames skipped" in result.message
