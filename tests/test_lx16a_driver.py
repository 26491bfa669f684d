"""Driver lx16a through the stream on the emulated LX-16A bus: the goals on the wire are the rig's
conversion, torque is off on every exit (a normal end, SIGINT, a fault), faults are reported, the rate
check knows the wire limit, and bad rig input is one line naming file, line and key."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.bridge.shutdown import Signals
from poda_hw.bridge.stream import EXIT_FAULT, Stream, StreamOptions
from poda_hw.drivers import lx16a_wire as w
from poda_hw.drivers.base import BusFault
from poda_hw.drivers.lx16a import OVER_TEMPERATURE, Lx16aDriver
from poda_hw.errors import ConfigError, PodaError
from tests.conftest import emulated_bus

RATE = 25.0


@pytest.fixture(scope="module")
def rig():
    return load_rig("lx16a_hexapod")


def frames(rig, seconds: float) -> list:
    """Small swings about the reference pose, (n_joints,) rad a frame, inside every limit."""
    t = np.arange(int(seconds * RATE)) / RATE
    q0 = rig.figure.reference_q
    qs = q0 + 0.15 * np.sin(2 * np.pi * 0.8 * t)[:, None] * np.cos(np.arange(len(q0)))[None, :]
    assert not rig.out_of_limits(qs).any()
    return [SimpleNamespace(index=k, t=k / RATE, q=q) for k, q in enumerate(qs)]


def on_bus(rig, **kw):
    """The rig's one bus emulated in process (`kw` to EmulatedBus) and an lx16a driver on it, as
    `--port emulated` makes them (no USB latency timer)."""
    spec = dataclasses.replace(rig.buses[0], latency_timer_ms=1)
    bus = emulated_bus(spec, instant=True, **kw)
    return bus, [Lx16aDriver(spec, serial_factory=bus.serial)]


def moves(bus) -> list[dict[int, int]]:
    """Each SERVO_MOVE_TIME_WRITE burst the bus received: {servo id: position}, in order."""
    out: list[dict[int, int]] = []
    for raw in bus.requests():
        if raw[4] == w.MOVE_TIME_WRITE:
            assert raw[7:9] == b"\x00\x00"  # time 0: the servo's own speed
            if not out or raw[2] in out[-1]:
                out.append({})
            out[-1][raw[2]] = int.from_bytes(raw[5:7], "little")
    return out


def loaded(bus) -> list[bool]:
    return [s.torque_enabled for s in bus.servos]


@pytest.mark.realtime
def test_streamed_goals_are_the_rigs_conversion_and_torque_ends_off(rig):
    bus, drivers = on_bus(rig, capture=100_000)
    run = frames(rig, 1.6)
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.2)) as s:
        s.open()
        assert not any(loaded(bus))                     # configure unloaded them
        result = s.run(run)
    assert result.exit_code == 0 and s.faults.total == 0
    ids = [sv.id for sv in rig.buses[0].servos]
    expected = [dict(zip(ids, rig.to_ticks(f.q)[0].tolist())) for f in run]
    sent = moves(bus)
    assert all(set(m) == set(ids) for m in sent)        # every servo in every burst
    tail = sent[-(len(run) - result.skipped):]          # the frames sent, after the soft start's
    rest = iter(expected)
    assert all(any(m == e for e in rest) for m in tail)  # each a frame's conversion, in order
    assert tail[-1] == expected[-1]
    assert [bus.servo(i).angle_limits for i in ids] == [(sv.min_ticks, sv.max_ticks) for sv in rig.buses[0].servos]
    assert not any(loaded(bus))                         # unloaded on close
    assert [bus.servo(i).present_ticks for i in ids] == list(expected[-1].values())


@pytest.mark.realtime
def test_sigint_ends_the_stream_with_every_servo_unloaded(rig):
    bus, drivers = on_bus(rig)
    streaming: list[bool] = []

    def interrupt() -> None:
        streaming.append(all(loaded(bus)))
        os.kill(os.getpid(), signal.SIGINT)

    with Signals() as sig, Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s:
        s.open()
        timer = threading.Timer(0.8, interrupt)
        timer.start()
        result = s.run(frames(rig, 30.0), sig)
        timer.join()
    assert streaming == [True] and sig.signum == signal.SIGINT
    assert result.reason == "SIGINT" and result.exit_code == 130
    assert not any(loaded(bus))


def test_an_over_temperature_stops_the_run_naming_the_servo_and_unloads_all(rig):
    servo = rig.buses[0].servos[4]
    bus, drivers = on_bus(rig, faults=f"error={servo.id}:1@0.8")
    # no error byte on the LX-16A's replies: the health reads (temperature, voltage, load) see it
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1, health_every_s=0.4)) as s:
        s.open()
        result = s.run(frames(rig, 3.0))
    assert result.exit_code == EXIT_FAULT, result.message
    assert f"servo {servo.id} ({servo.joint})" in result.message and "hardware error" in result.message
    assert not any(loaded(bus))


def test_a_silent_servo_is_named_and_the_rest_unloaded(rig):
    servo = rig.buses[0].servos[7]
    bus, drivers = on_bus(rig, faults=f"silence={servo.id}@0.6")
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s:
        s.open()
        result = s.run(frames(rig, 3.0))
    assert result.exit_code == EXIT_FAULT and f"servo {servo.id} ({servo.joint})" in result.message
    assert "gave no valid status" in result.message
    assert [x.torque_enabled for x in bus.servos if x.id != servo.id] == [False] * 17


def driver_on(rig, **kw):
    bus, (d,) = on_bus(rig, **kw)
    bus.step(0.0)
    d.open()
    return bus, d


@pytest.mark.parametrize("spec,kind", [("corrupt=1", "corrupt"), ("drop=1", "timeout")])
def test_reply_faults_are_bus_faults_of_their_kind(rig, spec, kind):
    bus, d = driver_on(rig, faults=spec)
    with pytest.raises(BusFault) as e:
        d.read_present()
    assert (e.value.kind, e.value.servo_id) == (kind, 1)
    d.close()


def test_health_reads_voltage_and_temperature_against_the_limits(rig):
    bus, d = driver_on(rig)
    d.configure()
    d.torque(True)
    h = d.read_health()
    assert np.all(h.hardware_error == 0) and np.allclose(h.voltage_v, 7.4) and np.allclose(h.temperature_c, 25)
    bus.servo(3).raise_hardware_error(1)
    h = d.read_health()
    assert h.hardware_error[2] == OVER_TEMPERATURE | 0x80 and h.temperature_c[2] == 95   # unloaded itself
    with pytest.raises(BusFault) as e:
        d.torque(True)                                   # the servo keeps its motor unloaded
    assert e.value.servo_id == 3 and e.value.kind == "error"
    assert d.close() == [] and not any(loaded(bus))


def test_a_supply_outside_the_working_range_is_refused_at_set_up(rig):
    bus, d = driver_on(rig)
    bus.servo(5).vin_mv = 5400                          # a flat battery
    with pytest.raises(PodaError) as e:
        d.configure()
    assert not isinstance(e.value, BusFault)            # not retried: the stream's set-up ends with it
    assert str(e.value) == ("bus 'main': servo 5 (middle_left.femur): input 5.40 V, outside the LX-16A's "
                            "6-8.4 V working range: check its supply")
    assert d.close() == []


def test_close_after_the_port_vanished_names_every_servo(rig):
    bus, d = driver_on(rig)
    d.torque(True)
    bus.vanish()
    faults = d.close()
    assert [f.servo_id for f in faults] == [s.id for s in rig.buses[0].servos]
    assert all(f.kind == "port" for f in faults)


def test_the_rate_check_knows_the_wire_limit(rig):
    write_s, read_s = Lx16aDriver.wire_s(rig.buses[0])
    assert write_s == pytest.approx(18 * 10 * 10 / 115_200) and read_s == pytest.approx(18 * 14 * 10 / 115_200)
    rig.check_rate(26.0)                                 # 37.5 ms a frame: 26.6 Hz
    with pytest.raises(PodaError, match=r"stream at 26\.6 Hz or less.*64 Hz"):
        rig.check_rate(100.0)
    rig.check_rate(40.0, feedback_every=4)               # 15.6 + 21.9 / 4 = 21.1 ms
    with pytest.raises(PodaError):
        rig.check_rate(60.0, feedback_every=100)         # two periods no longer hold a frame that reads


@pytest.mark.parametrize("old,new,key", [
    ("baud = 115_200", "baud = 1_000_000", "buses.main.baud"),
    ("coxa   = { id =  1,", "coxa   = { id = 254,", "joints.front_left.coxa.id"),
    ('protocol = "lx16a"', 'protocol = "sts"', "buses.main.protocol"),
])
def test_bad_rig_input_is_one_line_naming_file_line_and_key(tmp_path, old, new, key):
    text = resolve_rig("lx16a_hexapod").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    line = 1 + next(i for i, ln in enumerate(text.splitlines()) if old in ln)
    with pytest.raises(ConfigError) as e:
        load_rig(path)
    (problem,) = [str(p) for p in e.value.problems if key in str(p)][:1]
    assert problem.startswith(f"{path}:{line}: {key}") and "\n" not in problem


def test_on_a_pty_through_pyserial_as_on_a_real_adapter(rig):
    pytest.importorskip("serial")
    spec = rig.buses[0]  # a 16 ms latency timer: ~34 ms for each reply, ample for the pty thread under load
    with emulated_bus(spec, instant=True) as bus:
        d = Lx16aDriver(dataclasses.replace(spec, port=bus.open_pty()))
        d.open()                                       # pyserial, exclusive, at 115 200 baud
        try:
            assert [i.id for i in d.identify()] == [s.id for s in spec.servos]
            d.torque(True)
            goal = np.array([s.min_ticks + 7 for s in spec.servos])
            d.write_goal(goal)
            assert np.array_equal(d.read_present(), goal)
        finally:
            assert d.close() == []
        assert not any(loaded(bus))


@pytest.mark.sim
def test_the_mujoco_twin_moves_the_emulated_lx16a_servos(rig):
    from poda_hw.sim.twin import Twin
    bus, (d,) = on_bus(rig)
    twin = Twin(rig, {"main": bus})
    d.open()
    d.configure()
    d.torque(True)
    q = rig.figure.reference_q.copy()
    q[0] += 0.3                                          # front_left.coxa swings 0.3 rad
    goal = rig.to_ticks(q)[0]
    d.write_goal(goal)
    for _ in range(50):
        twin.step(0.01)
    present = d.read_present()
    assert abs(present[0] - goal[0]) <= 3 and present[0] - rig.to_ticks(rig.figure.reference_q)[0][0] > 60
    assert d.close() == [] and not any(loaded(bus))


def test_port_emulated_serves_the_rig_in_process_with_faults(rig):
    from poda_hw.cli._drivers import make_drivers
    (d,), emulated = make_drivers(rig, {"main": "emulated"}, faults="silence=18")
    assert isinstance(d, Lx16aDriver) and emulated["main"].protocol == "lx16a"
    d.open()
    with pytest.raises(BusFault) as e:
        d.identify()
    assert (e.value.kind, e.value.servo_id) == ("timeout", 18)
    assert [f.servo_id for f in d.close()] == [18]
