"""The MuJoCo twin behind the emulated bus, and the mujoco driver."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from poda_hw.bridge.rig import load_rig
from poda_hw.bridge.stream import EXIT_FAULT
from poda_hw.cli._drivers import emulated_buses
from poda_hw.drivers.dynamixel import DynamixelDriver
from poda_hw.drivers.registry import load_driver
from poda_hw.errors import PodaError
from poda_hw.sim.transport import sdk_port
from tests.conftest import needs

pytestmark = pytest.mark.sim
needs("sim")

from poda_hw.sim.twin import Twin, servo_profile_of  # noqa: E402  (imports MuJoCo)

GOAL, PRESENT, TORQUE, LOAD = 116, 132, 64, 126   # XL430 control table


@pytest.fixture
def twin():
    rig = load_rig("dxl_quadruped")
    buses = emulated_buses(rig)
    t = Twin(rig, buses)
    yield t
    for b in buses.values():
        b.close()


def test_twin_starts_standing_and_reports_the_pose_as_present_positions(twin):
    rig = twin.rig
    feet = twin.mjf.feet()
    radius = min(c.foot_radius_m for c in rig.figure.legs)
    assert feet[:, 2].min() == pytest.approx(radius, abs=1e-9)
    bus = twin.buses["main"]
    present = np.array([bus.servo(s.id).present_ticks for s in rig.buses[0].servos])
    assert np.array_equal(present, rig.to_ticks(rig.figure.reference_q)[0])
    assert servo_profile_of(rig) == "XL430-W250"


@pytest.mark.dynamixel
def test_lock_step_goal_through_the_sdk_moves_the_simulated_joint_and_reads_back(twin):
    """A goal written with dynamixel_sdk moves the MuJoCo joint toward it; present position, read
    back through the SDK, is the simulated angle; torque off leaves the joint to gravity."""
    sdk = needs("dynamixel")
    rig, bus = twin.rig, twin.buses["main"]
    port = sdk_port(bus, sdk)
    assert port.openPort()
    ph = sdk.PacketHandler(2.0)
    j = rig.joint_names.index("front_left.abduct")
    sid = rig.buses[0].servos[list(rig.bus_joint_index(0)).index(j)].id
    for s in rig.buses[0].servos:
        assert ph.write1ByteTxRx(port, s.id, TORQUE, 1)[0] == sdk.COMM_SUCCESS
    q = rig.figure.reference_q.copy()
    q[j] += 0.25
    goal = int(rig.to_ticks(q)[0][list(rig.bus_joint_index(0)).index(j)])
    assert ph.write4ByteTxRx(port, sid, GOAL, goal)[0] == sdk.COMM_SUCCESS
    for _ in range(100):
        twin.step(0.01)
    angle = twin.mjf.joint_angles()[j]
    assert angle == pytest.approx(q[j], abs=0.05)       # tracks within the servo's load-dependent error
    present, res, err = ph.read4ByteTxRx(port, sid, PRESENT)
    assert res == sdk.COMM_SUCCESS
    assert present == int(rig.to_ticks(twin.mjf.joint_angles())[0][list(rig.bus_joint_index(0)).index(j)])
    assert abs(present - goal) <= 0.05 * 4096 / (2 * np.pi)
    load, res, _ = ph.read2ByteTxRx(port, sid, LOAD)
    assert res == sdk.COMM_SUCCESS
    # torque off: the actuators exert nothing, the legs fold under the body's weight
    for s in rig.buses[0].servos:
        ph.write1ByteTxRx(port, s.id, TORQUE, 0)
    z0 = twin.mjf.root_pose()[2, 3]
    for _ in range(150):
        twin.step(0.01)
    assert np.all(twin.mjf.data.actuator_force == 0.0)
    assert twin.mjf.root_pose()[2, 3] < z0 - 0.01
    t = bus.now()
    twin.step(0.25)
    assert bus.now() - t == pytest.approx(0.25, abs=1e-9)   # lock-step: bus time is simulated time


@pytest.mark.dynamixel
def test_dynamixel_driver_streams_to_the_twin_and_the_figure_stands(twin):
    """The chain of `make demo` in lock-step: the Dynamixel driver writes the reference pose each
    frame; the twin holds the figure up and the driver's present positions follow."""
    rig, bus = twin.rig, twin.buses["main"]
    drv = DynamixelDriver(rig.buses[0], serial_factory=bus.serial)
    drv.open()
    drv.identify()
    drv.configure()
    goal = rig.to_ticks(rig.figure.reference_q)[0]
    drv.write_goal(goal)
    drv.torque(True)
    for _ in range(100):
        drv.write_goal(goal)
        twin.step(0.01)
    present = drv.read_present()
    assert np.abs(present - goal).max() < 0.15 * 4096 / (2 * np.pi)   # loaded servos sag a little
    assert twin.mjf.root_pose()[2, 2] > 0.99                         # upright
    drv.close()
    twin.step(0.01)
    assert not any(bus.servo(s.id).torque_enabled for s in rig.buses[0].servos)


@pytest.mark.realtime
def test_real_time_thread_advances_physics_with_the_wall_clock(twin):
    twin.record(50.0)
    twin.start()
    time.sleep(0.3)
    twin.stop()
    assert 0.05 <= twin.t_s <= 0.6
    assert len(twin.history) >= 2 and twin.history[-1][1].shape == (twin.mjf.model.nq,)


@pytest.mark.realtime
def test_mujoco_driver_is_a_plugin_that_simulates_the_rig():
    cls = load_driver("mujoco")
    rig = load_rig("dxl_quadruped")
    spec = dataclasses.replace(rig.buses[0], driver="mujoco", port="dxl_quadruped")
    drv = cls(spec)
    drv.open()
    assert [i.id for i in drv.identify()] == [s.id for s in spec.servos]
    start = drv.read_present()
    assert np.array_equal(start, rig.to_ticks(rig.figure.reference_q)[0])
    drv.configure()
    drv.torque(True)
    q = rig.figure.reference_q.copy()
    j = rig.joint_names.index("rear_left.abduct")
    q[j] += 0.2
    goal = rig.to_ticks(q)[0]
    t_end = time.perf_counter() + 0.6
    while time.perf_counter() < t_end:
        drv.write_goal(goal)
        time.sleep(0.01)
    k = list(rig.bus_joint_index(0)).index(j)
    present = drv.read_present()
    assert abs(present[k] - goal[k]) < abs(start[k] - goal[k]) * 0.5      # it moved most of the way
    h = drv.read_health()
    assert h.load_raw.shape == (12,) and np.any(h.load_raw != 0)
    assert drv.close() == []


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_a_demo_whose_stream_ends_early_says_so_and_exits_non_zero(tmp_path, capsys, stream_clock, monkeypatch):
    """A servo that vanishes mid-walk ends the demo's stream (a fault): the demo still writes what was
    streamed, says how far it got, and exits with the stream's fault status (it exited 0 before)."""
    import poda_hw.cli._twin as twin
    from poda_hw.cli import main
    # the twin's process (forked) makes its buses by this name; bus time starts as the child builds the twin
    monkeypatch.setattr(twin, "emulated_buses", lambda rig: emulated_buses(rig, faults="vanish@3.0"))
    code = main(["demo", "--out", str(tmp_path), "--seconds", "5"])
    err = capsys.readouterr().err
    assert code == EXIT_FAULT, err
    assert "demo: the stream ended after" in err and "of 500 frames (fault: " in err
    assert (tmp_path / "demo_summary.json").stat().st_size > 0


def test_mujoco_driver_needs_the_rig_as_its_port():
    rig = load_rig("dxl_quadruped")
    drv = load_driver("mujoco")(rig.buses[0])           # port /dev/ttyUSB0
    with pytest.raises(PodaError, match="names the rig"):
        drv.open()


def test_emulate_twin_refuses_another_figure(capsys):
    from poda_hw.cli import main
    assert main(["emulate", "dxl_quadruped", "--twin", "hexapod"]) == 1
    assert "not the figure of rig" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_demo_streams_through_the_sdk_and_pty_to_the_twin_and_writes_its_files(tmp_path, capsys, stream_clock):
    """`poda demo` (what `make demo` runs), shortened: the recording, gait plot, video and summary."""
    import json

    from poda_hw.cli import main
    assert main(["demo", "--out", str(tmp_path), "--seconds", "1.0"]) == 0
    out = capsys.readouterr().out
    for name in ("demo.npz", "demo_gait.png", "demo.mp4", "demo_summary.json"):
        assert (tmp_path / name).stat().st_size > 0
        assert name in out
    s = json.loads((tmp_path / "demo_summary.json").read_text())
    # on the exact stream clock every frame is sent on time: none skipped
    assert s["stream"]["reason"] == "end" and (s["stream"]["frames"], s["stream"]["skipped"]) == (100, 0)
    assert s["bus"]["sync_write"] >= 50                 # the goals went over the wire as sync writes
    assert s["frames"] >= 20 and not s["fell"]
