"""poda_hw.bridge.stream over the in-process emulated bus (the SDKs' own PortHandler on `bus.serial`): the
clock, the per-bus threads, feedback, recording arrays, faults and safe stops, several buses, the CLI."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from poda_hw.bridge.recording import load
from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.bridge.scheduling import realtime, restore_scheduling
from poda_hw.bridge.stream import EXIT_FAULT, Stream, StreamOptions
from poda_hw.cli import main
from poda_hw.locomotion.engine import Engine
from tests.conftest import rig_on_emulated_buses

RATE = 50.0  # the in-process emulator shares this process's CPU: a relaxed rate keeps tests steady


@pytest.fixture(scope="module")
def frames(rig):
    return list(Engine(rig.figure, gait="walk", period=2.5, rate_hz=RATE).run(1.6))


def emulated(rig, faults=None):
    return rig_on_emulated_buses(rig, faults=faults, capture=100_000)


def run(rig, frames, faults=None, **kw):
    buses, drivers = emulated(rig, faults)
    opts = StreamOptions(rate_hz=RATE, soft_start_s=kw.pop("soft_start_s", 0.2), **kw)
    with Stream(rig, drivers, opts) as s:
        s.open()
        armed = [em.servos[0].read(98, 1) for em in buses]
        result = s.run(frames)
    return s, result, buses, armed


@pytest.mark.dynamixel
def test_stream_sends_every_frame_on_absolute_deadlines(rig, frames, stream_clock):
    s, result, (bus,), armed = run(rig, frames, soft_stop_s=0.0)
    assert result.reason == "end" and result.exit_code == 0
    assert armed == [math.ceil(100 / 20)]  # the rig's watchdog_ms = 100 armed before streaming
    a = s.arrays()
    # on time (the stream's clock charges nothing for the work): every frame sent, none skipped
    assert result.skipped == 0
    assert np.array_equal(a["frame_index"], [f.index for f in frames])
    # deadlines are slot k / rate from one origin: no drift, whatever the sends cost
    slots = s.ramp_slots + np.arange(len(frames))
    assert np.allclose(a["deadline_s"], slots / RATE, atol=1e-9)
    assert np.all(a["sent_s"] >= a["deadline_s"]) and np.allclose(result.lateness_s, 0.0, atol=1e-9)
    # the last goal sent is what every servo holds; torque is off after the stream
    for k, sid in enumerate(a["servo_id"]):
        assert bus.servo(int(sid)).goal_ticks == a["cmd_ticks"][-1, k]
        assert not bus.servo(int(sid)).torque_enabled
    # measured angles follow the commanded ones (the emulated servos move at their own speed)
    q_cmd, q_meas = a["q_cmd"], a["q_meas"]
    assert np.isfinite(q_meas).all()
    assert np.nanmax(np.abs(q_meas - q_cmd)) < 2 * np.max(s.safety.cap / np.abs(rig.servo_ticks_per_rad))
    assert np.allclose(q_cmd, np.array([f.q for f in frames if f.index in set(a["frame_index"])]), atol=1e-3)
    assert a["fault_frame"].shape == (0,)


@pytest.mark.dynamixel
def test_overrun_skips_exactly_the_frames_whose_slot_is_a_period_past_and_keeps_the_slew_cap(
        rig, frames, stream_clock):
    """3.5 periods lost before frame 10: the slots of frames 10 and 11 are then more than a period past
    (skipped), frame 12's only half a period (sent that late); the next goal is slewed from frame 9's."""
    def frames_with_an_overrun():
        for f in frames:
            if f.index == frames[10].index:
                stream_clock.lose(3.5 / RATE)
            yield f

    s, result, _, _ = run(rig, frames_with_an_overrun(), soft_stop_s=0.0)
    assert result.reason == "end" and result.skipped == 2
    a = s.arrays()
    kept = [f.index for k, f in enumerate(frames) if k not in (10, 11)]
    assert np.array_equal(a["frame_index"], kept)
    late = result.lateness_s
    assert late[10] == pytest.approx(0.5 / RATE, abs=1e-9)              # frame 12, half a period late
    assert np.allclose(np.delete(late, 10), 0.0, atol=1e-9)
    # the skipped goals were taken back: frame 12's goal is at most one slew step from frame 9's
    assert np.all(np.abs(a["cmd_ticks"][10] - a["cmd_ticks"][9]) <= s.safety.cap)


@pytest.mark.dynamixel
def test_soft_start_begins_at_the_present_positions_and_soft_stop_ends_at_rest(rig, frames):
    buses, drivers = emulated(rig)
    for s_ in buses[0].servos:
        s_.set_present(1900 if s_.id % 3 != 0 else 2300)  # the knees' range is 2048..3755 (or mirrored)
    opts = StreamOptions(rate_hz=RATE, soft_start_s=0.3, soft_stop_s=0.3)
    with Stream(rig, drivers, opts) as s:
        s.open()
        start = s.safety.last.copy()
        result = s.run(frames[:20])
    assert result.reason == "end"
    assert np.array_equal(start, np.clip(s.present_at_start, s.safety.lo, s.safety.hi))
    rest = np.clip(np.rint(rig.ticks(rig.figure.reference_q)), s.safety.lo, s.safety.hi)
    assert np.array_equal(s.safety.last, rest)
    assert s.ramp_slots >= 2 * round(0.3 * RATE)


@pytest.mark.dynamixel
def test_a_skipped_frame_counts_no_clamp_and_leaves_the_slew_state(rig, frames, stream_clock):
    j = rig.joint_names.index("front_right.knee")
    beyond = [dataclasses.replace(f, q=np.where(np.arange(len(f.q)) == j, rig.figure.upper[j] + 0.01, f.q))
              for f in frames[:30]]  # every frame clamped once, at front_right.knee

    def late_at_frame_10():
        for k, f in enumerate(beyond):
            if k == 10:
                stream_clock.lose(2.5 / RATE)  # frame 10's slot is then more than a period past: skipped
            yield f
    s, result, _, _ = run(rig, late_at_frame_10(), soft_stop_s=0.0)
    a = s.arrays()
    assert result.reason == "end" and result.skipped == 1 and beyond[10].index not in set(a["frame_index"])
    # the clamps are those of the frames sent, one each; a skipped frame's are not counted
    assert sorted(a["clamp_frame"]) == sorted(a["frame_index"])
    assert np.all(np.abs(np.diff(a["cmd_ticks"], axis=0)) <= s.safety.cap)


@pytest.mark.dynamixel
def test_drops_and_corrupt_replies_are_counted_per_servo_and_ridden_through(rig, frames):
    s, result, _, _ = run(rig, frames, faults="drop=0.01,corrupt=0.01,seed=3")
    assert result.reason == "end", result.message
    per = s.faults.per_servo()
    assert s.faults.total > 0 and len(per) >= 2
    kinds = {k for c in per.values() for k in c}
    assert kinds <= {"timeout", "corrupt"} and kinds
    a = s.arrays()
    assert len(a["fault_kind"]) == s.faults.total and set(a["fault_servo"]) <= set(range(1, 13))
    assert any(line.startswith("bus 'main': servo") for line in s.faults.summary())


@pytest.mark.dynamixel
def test_a_silent_servo_stops_the_stream_safely_and_the_others_lose_torque(rig, frames):
    s, result, (bus,), _ = run(rig, frames, faults="silence=5@0.5")
    assert result.reason == "fault" and result.exit_code == EXIT_FAULT
    assert "servo 5 (front_right.hip)" in result.message and "no valid status" in result.message
    assert "\n" not in result.message
    assert all(not bus.servo(i).torque_enabled for i in range(1, 13) if i != 5)


@pytest.mark.dynamixel
def test_a_vanished_port_stops_the_stream_at_the_next_slot(rig, frames, stream_clock):
    buses, drivers = emulated(rig)
    # no feedback reads after the soft start's first slot: frame 10's write is the first transaction on the
    # vanished port (a read of frame 9's feedback could otherwise race the vanish)
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.2, feedback_every=10_000)) as s:
        s.open()
        t_vanish = []

        def frames_then_vanish():
            for k, f in enumerate(frames):
                if k == 10:
                    buses[0].vanish()
                    t_vanish.append(stream_clock.perf_counter())
                yield f
        result = s.run(frames_then_vanish())
        t_stopped = stream_clock.perf_counter()
    assert result.reason == "fault" and "serial port failed" in result.message
    # frame 10's write fails at its slot (a period after the vanish), the stream stops at the next one
    assert t_stopped - t_vanish[0] == pytest.approx(2 / RATE, abs=1e-9)
    assert np.array_equal(s.arrays()["frame_index"], [f.index for f in frames[:11]])


@pytest.mark.dynamixel
def test_a_hardware_error_stops_with_the_servo_and_its_bits(rig, frames):
    s, result, (bus,), _ = run(rig, frames, faults="error=7:0x20@0.4", health_every_s=0.2)
    assert result.reason == "fault"
    assert "servo 7 (rear_left.abduct)" in result.message and "overload" in result.message


@pytest.mark.dynamixel
def test_several_buses_each_have_a_thread_and_get_every_frame(tmp_path):
    text = resolve_rig("dxl_quadruped").read_text()
    text = text.replace("[buses.main]", "[buses.left]")
    head, joints = text.split("[joints.front_left]", 1)
    right = head.split("[buses.left]", 1)[1].replace("/dev/ttyUSB0", "/dev/ttyUSB1")
    text = head + "[buses.right]" + right + "[joints.front_left]" + joints
    lines, side = [], "left"
    for ln in text.splitlines():
        side = "right" if re.match(r"\[joints\.\w+_right\]", ln) else "left" if ln.startswith("[joints.") else side
        lines.append(ln.replace(" }", f', bus = "{side}" }}') if "shaft =" in ln else ln)
    text = "\n".join(lines)
    p = tmp_path / "two_buses.toml"
    p.write_text(text)
    rig2 = load_rig(p)
    assert [len(b.servos) for b in rig2.buses] == [6, 6]
    frames = list(Engine(rig2.figure, gait="walk", period=2.5, rate_hz=RATE).run(0.5))
    s, result, buses, _ = run(rig2, frames)
    assert result.reason == "end"
    a = s.arrays()
    assert sorted(set(a["servo_bus"])) == ["left", "right"]
    for em, b in zip(buses, rig2.buses):
        k = [i for i, name in enumerate(a["servo_bus"]) if name == b.name]
        assert [em.servo(int(a["servo_id"][i])).goal_ticks for i in k] == list(a["cmd_ticks"][-1, k])
        assert em.stats["sync_write"] >= len(a["frame_index"])


@pytest.mark.dynamixel
def test_cli_walk_to_the_in_process_emulated_bus(tmp_path, capsys, stream_clock):
    out = tmp_path / "walk.npz"
    code = main(["walk", "servo_quadruped", "--rig", "dxl_quadruped", "--port", "emulated", "--seconds", "0.6",
                 "--period", "2.5", "--rate", str(RATE), "--soft-start", "0.1", "--record", str(out)])
    text = capsys.readouterr()
    assert code == 0, text.err
    assert "frames sent" in text.out and "bus faults: 0" in text.out
    rec = load(out)
    assert rec.cmd_ticks.shape == (30, 12) and rec.settings["stream"]["skipped"] == 0
    assert rec.settings["stream"]["reason"] == "end"


def test_cli_walk_refuses_a_gait_too_fast_for_the_servos(capsys):
    code = main(["walk", "servo_quadruped", "--rig", "dxl_quadruped", "--port", "emulated", "--seconds", "1",
                 "--period", "1.0"])
    err = capsys.readouterr().err
    assert code == 1 and "pre-flight: joint" in err and "rad/s at t =" in err and "--force" in err
    assert err.count("\n") == 1


@pytest.mark.dynamixel
def test_cli_walk_with_faults_exits_3_with_one_message(capsys):
    code = main(["walk", "servo_quadruped", "--rig", "dxl_quadruped", "--port", "emulated", "--seconds", "1",
                 "--period", "2.5", "--rate", str(RATE), "--soft-start", "0.1", "--emulate-faults", "vanish@0.5"])
    text = capsys.readouterr()
    assert code == EXIT_FAULT
    assert "stopped safely:" in text.err and "serial port failed" in text.err and "Traceback" not in text.err


@pytest.mark.realtime
def test_realtime_scheduling_is_asked_for_and_given_back():
    import os
    assert realtime(0) is None  # 0: ordinary scheduling, nothing changed
    policy = os.sched_getscheduler(0)
    before = realtime(1)
    if before is None:
        pytest.skip("real-time scheduling not permitted here")
    assert os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 1
    restore_scheduling(before)
    assert os.sched_getscheduler(0) == policy


@pytest.mark.dynamixel
def test_the_clock_threads_scheduling_is_taken_before_torque_on_and_given_back(rig, frames, monkeypatch):
    # the bus watchdog counts from torque on: a clock thread still under ordinary scheduling could be
    # starved past it before the first frame (trips at frame -1 seen on a loaded machine)
    import poda_hw.bridge.stream as stream_module
    buses, drivers = emulated(rig)
    seen: list[tuple[str, int]] = []

    def torque_now() -> int:
        return int(buses[0].servos[0].read(64, 1))
    monkeypatch.setattr(stream_module, "realtime", lambda p: seen.append(("realtime", torque_now())) or "token")
    monkeypatch.setattr(stream_module, "restore_scheduling", lambda b: seen.append((f"restore {b}", torque_now())))
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1, soft_stop_s=0.0,
                                            realtime_priority=5)) as s:
        s.open()
        result = s.run(frames[:20])
    assert result.reason == "end"
    assert seen == [("realtime", 0), ("restore token", 1)]
