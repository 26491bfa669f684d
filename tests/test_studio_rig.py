"""The studio's rig panels in process: the stream's telemetry of each servo (goal, present, health,
faults) from a run on the emulated Dynamixel bus with faults injected, the servo panel's table (a PWM
bus says it has no feedback), and Physics — the physics preview of the present settings in a process
of its own, a second click refused while it runs, then its report in the panel."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("viser")

import viser  # noqa: E402

from poda_hw.bridge.rig import load_rig  # noqa: E402
from poda_hw.bridge.stream import Stream, StreamOptions  # noqa: E402
from poda_hw.bridge.telemetry import ServoRow, Telemetry  # noqa: E402
from poda_hw.cli import build_parser  # noqa: E402
from poda_hw.cli._physics import PhysicsJob, present_args  # noqa: E402
from poda_hw.figure.loader import load_figure  # noqa: E402
from poda_hw.locomotion.engine import Engine  # noqa: E402
from poda_hw.studio.physics import PhysicsPanel  # noqa: E402
from poda_hw.studio.servos import table  # noqa: E402
from tests.conftest import rig_on_emulated_buses  # noqa: E402
from tests.test_drive import slack_rig  # noqa: E402

pytestmark = pytest.mark.studio
RATE = 25.0   # a health read of 12 servos takes more than a 20 ms slot: a relaxed rate keeps every frame


@pytest.mark.slow
@pytest.mark.dynamixel
def test_the_telemetry_holds_each_servo_s_goal_present_health_and_faults(tmp_path):
    rig = load_rig(slack_rig(tmp_path))             # a 1 s bus watchdog: health reads on a loaded machine
    frames = list(Engine(rig.figure, gait="walk", period=2.5, rate_hz=RATE).run(1.2))
    buses, drivers = rig_on_emulated_buses(rig, faults="drop=0.02,seed=5", capture=100_000)
    telemetry = Telemetry(rig)
    assert all(math.isnan(r.goal_deg) and math.isnan(r.temperature_c) for r in telemetry.rows())  # none yet
    opts = StreamOptions(rate_hz=RATE, soft_start_s=0.2, health_every_s=0.4)
    with Stream(rig, drivers, opts, telemetry=telemetry) as s:
        s.open()
        result = s.run(frames)
        rows = telemetry.rows()
        servos = buses[0].servos
        goal_ticks = [sv.goal_ticks for sv in servos]
    # every frame went through; on a loaded machine the run may still end as not keeping up (skips)
    assert result.reason == "end" or "could not keep up" in result.message, result.message
    assert [(r.bus, r.id, r.joint) for r in rows] == [("main", sv.id, sv.joint) for sv in rig.buses[0].servos]
    sent = np.degrees(rig.servo_rad(np.array(goal_ticks)))          # what the servos hold, read back
    assert np.allclose([r.goal_deg for r in rows], sent)
    present = np.array([r.present_deg for r in rows])
    assert np.all(np.abs(present - sent) < 15.0)   # read after the last goals: a servo lags its goal
    assert all(20 <= r.temperature_c <= 80 and math.isfinite(r.load) and r.load_unit for r in rows)
    assert all(math.isnan(r.voltage_v) for r in rows)                 # the Dynamixel driver reads none
    assert sum(r.faults for r in rows) == s.faults.total > 0          # the dropped replies, per servo


def test_the_servo_table_shows_units_and_says_when_a_bus_has_no_feedback():
    row = dict(joint="front_left.hip", model="m", goal_deg=12.34, present_deg=12.0, load=-37.0, load_unit="0.1 %",
               temperature_c=41.0, voltage_v=math.nan, faults=2)
    text = table([ServoRow("main", 2, feedback=True, **row), ServoRow("pwm", 0, feedback=False, **row)])
    lines = text.splitlines()
    assert lines[0].startswith("| servo | joint | goal (deg) | present (deg) | load | temp (°C) | voltage (V)")
    assert lines[2] == "| main:2 | front_left.hip | 12.3 | 12.0 | -37 × 0.1 % | 41 | - | 2 |"
    assert lines[3].startswith("| pwm:0 | front_left.hip | 12.3 | no feedback |")
    assert lines[-1].startswith("bus pwm: no feedback (a PWM board's servos report nothing")


def test_present_args_take_the_gait_walked_now():
    args = build_parser().parse_args(["studio", "servo_quadruped", "--period", "2.5", "--rate", "50"])
    engine = Engine(load_figure("servo_quadruped"), gait="walk", period=2.5, rate_hz=50.0)
    g = engine.gait.with_(duty=0.8, keep=("period_s", "speed_mps"))
    engine.command(gait=g, period=g.period_s)
    now = present_args(args, engine.state(), engine.figure)
    assert now.gait.duty == pytest.approx(0.8) and now.period == pytest.approx(2.5)
    assert now.speed == pytest.approx(g.speed_mps) and args.gait is None and now.figure == args.figure


@pytest.mark.slow
@pytest.mark.sim
def test_physics_runs_in_a_process_refuses_a_second_click_and_shows_its_report():
    args = build_parser().parse_args(["studio", "servo_quadruped", "--period", "2.5", "--rate", "25"])
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    said: list[str] = []
    try:
        panel = PhysicsPanel(server, said.append, lambda: PhysicsJob(args, seconds=1.0))
        panel.button.value = True                                   # a click, as the page's
        panel.button.value = True
        assert said[0].startswith("Physics: the preview of the present settings started")
        assert said[1].startswith("refused: Physics: a preview is running (")
        deadline = time.monotonic() + 120
        while panel.job.poll().running and time.monotonic() < deadline:
            panel.refresh()
            time.sleep(0.2)
        panel.refresh()
        report = panel.report.content
        assert "physics preview: 25 frames (1.00 s)" in report, report
        assert "distance along the path" in report and "heading error" in report and "min uprightness" in report
    finally:
        panel.close()
        server.stop()
