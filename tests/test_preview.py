"""Previews: the kinematic one plays the engine exactly; the physics one reports what MuJoCo did."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.path import circle, parse_path, straight
from poda_hw.sim.mjcf import ModelOptions
from tests.conftest import needs

pytestmark = [pytest.mark.sim, pytest.mark.slow]  # physics and video: seconds per test
needs("sim")

from poda_hw.sim.mjfigure import MjFigure  # noqa: E402  (imports MuJoCo)
from poda_hw.sim.preview import (  # noqa: E402
    SlipMeter,
    kinematic_preview,
    physics_preview,
    project_on_path,
    report_of,
)


def test_kinematic_preview_keeps_supporting_feet_still_and_follows_the_engine():
    eng = Engine(load_figure("servo_quadruped"), gait="trot", path="straight:3")
    frames = []
    rep = kinematic_preview(Engine(load_figure("servo_quadruped"), gait="trot", path="straight:3"), 2.0,
                            on_frame=lambda k, m: frames.append((m.feet(), m.root_pose())))
    ref = list(eng.run(2.0))
    assert rep.frames == len(ref) == 200
    assert rep.max_foot_slip_m <= 1e-4                   # the Done-when bound: 0.1 mm
    assert rep.max_foot_slip_m <= 1e-6                   # in fact exact up to the engine's IK
    feet = np.array([f for f, _ in frames])
    assert np.allclose(feet, [f.feet_in_world for f in ref], atol=1e-9)
    assert np.allclose([T for _, T in frames], [f.body_in_world for f in ref], atol=1e-12)
    assert rep.distance_m == pytest.approx(rep.commanded_distance_m, abs=1e-3)
    assert rep.heading_error_deg < 0.1 and rep.min_upright == pytest.approx(1.0) and not rep.fell


def test_kinematic_feet_in_support_stay_put_on_the_hexapod():
    rep = kinematic_preview(Engine(load_figure("hexapod"), path="straight:3"), 1.5)
    assert rep.max_foot_slip_m <= 1e-4


def test_physics_preview_short_walk_reports_progress_without_falling():
    """A short physics run of the servo quadruped's walk (period 2 s, within the XL430's speed): it
    moves forward along the path, stays upright, and the report is consistent with itself."""
    eng = Engine(load_figure("servo_quadruped"), gait="walk", path="straight:3", period=2.0)
    rep = physics_preview(eng, 3.0)
    assert rep.frames == 300
    assert rep.commanded_distance_m == pytest.approx(eng.gait.speed_mps * 2.99, rel=0.02)
    assert 0.7 * rep.commanded_distance_m < rep.distance_m < 1.5 * rep.commanded_distance_m
    assert rep.min_upright > 0.9 and not rep.fell
    assert rep.heading_error_deg < 10
    assert 0 < rep.max_foot_slip_m < 0.02


@pytest.mark.parametrize("gait, seconds", [(None, 5.0), ("trot", 3.0)])
def test_physics_preview_of_the_servo_quadrupeds_default_gaits_walks_forward(gait, seconds):
    """The figure's defaults (its walk, 2.5 s; its trot, duty 0.6 at 0.95 s), default model: the body
    makes at least 90 % of the commanded distance (the physics table's criterion; measured ~118 % and
    ~99 % over these runs), keeps its heading and stays upright. Regressions in the model, the preview
    or the figure's gait defaults show here."""
    eng = Engine(load_figure("servo_quadruped"), gait=gait, path="straight:3")
    rep = physics_preview(eng, seconds)
    assert rep.commanded_distance_m > 0.08
    assert 0.9 < rep.distance_ratio < 1.4
    assert rep.heading_error_deg < 5 and rep.min_upright > 0.9 and not rep.fell


@pytest.mark.slow
@pytest.mark.parametrize("gait", [None, "trot"])
def test_physics_preview_the_poda_animal_walks_and_trots_on_its_derived_actuators(gait):
    """The paper's animal (25 kg of sections, 63 joints) on actuators sized to it (no servos named,
    margin 5): its walk (library duty 0.75, 1 s) and its trot (duty 0.75, 0.9 s) carry it 2 m straight
    ahead within the physics table's bar: ≥ 90 % of the commanded distance, heading within 10°,
    upright. (On actuators of the XL430's 1.5 N·m it fell at once; on the library's duty-0.5 trot it
    tips over its diagonal.) Its bound (duty 0.6, 0.4 s) passed here open loop until its footholds
    took the sections' level axes (106 %); it hops, and passes at one period of five on either engine
    (docs/mujoco.md, What is left: *The bound in reach*): open loop now 45 %."""
    eng = Engine(load_figure("poda_quadruped"), gait=gait, path="straight:3")
    rep = physics_preview(eng, 2.0 / eng.gait.speed_mps)
    assert rep.commanded_distance_m > 1.8
    assert 0.9 < rep.distance_ratio < 1.3
    assert max(rep.heading_error_deg, rep.path_heading_error_deg) < 10
    assert rep.min_upright > 0.8 and not rep.fell


@pytest.mark.slow
@pytest.mark.parametrize("gait", [None, "trot"])
def test_physics_preview_the_poda_animal_walks_and_trots_the_circle_closed_loop(gait):
    """The physics table's PODA rows on circle:1.0 (closed loop, bench/physics_table.py): the walk
    within 10° of the path's tangent (10.3° while the yaw lagged its velocity by 8.9°), the trot
    (duty 0.75, 0.9 s) without a fall (at duty 0.6, 0.8 s it rolled outward and fell at 61 %)."""
    eng = Engine(load_figure("poda_quadruped"), gait=gait, path="circle:1.0")
    rep = physics_preview(eng, 2.0 / eng.gait.speed_mps, closed_loop=True, stop_when_fallen=True)
    assert rep.commanded_distance_m > 1.9 and rep.distance_ratio >= 0.9
    assert max(rep.heading_error_deg, rep.path_heading_error_deg) <= 10
    assert rep.min_upright > 0.8 and not rep.fell


def test_physics_preview_servos_too_weak_let_the_body_sink():
    """With 1 % of the servos' torque the legs fold onto their joint limits: the body sinks far below
    its standing height (what the fall test looks at, with uprightness)."""
    eng = Engine(load_figure("servo_quadruped"), gait="trot", path="straight:3")
    mjf = MjFigure(eng.figure, ModelOptions(), frame_dt_s=eng.dt)
    mjf.model.actuator_forcerange[:] *= 0.01
    z = []
    physics_preview(eng, 1.0, mjf=mjf, on_frame=lambda k, m: z.append(m.root_pose()[2, 3]))
    assert min(z) < 0.6 * eng.height_m


def test_project_on_path_counts_laps_and_lateral_offset():
    path = circle(1.0)
    s = np.linspace(0.0, 1.5 * path.length_m, 4000)      # one and a half laps
    xy = path.position(path.wrap(s))
    normal = np.stack([-path.tangent(path.wrap(s))[:, 1], path.tangent(path.wrap(s))[:, 0]], axis=1)
    got_s, lat = project_on_path(path, xy + 0.02 * normal)
    assert np.allclose(got_s, s, atol=2e-3)
    assert np.allclose(lat, 0.02, atol=1e-4)              # left of the path: positive
    line = straight(2.0)
    x = np.linspace(0.0, 0.6, 61)
    got_s, lat = project_on_path(line, np.stack([x, -0.1 * np.ones_like(x)], axis=1))
    assert np.allclose(got_s, x, atol=1e-3) and np.allclose(lat, -0.1, atol=1e-4)   # right: negative


def test_report_of_heading_error_and_fall_criteria():
    path = parse_path("straight:5")
    n = 100
    body = np.tile(np.eye(4), (n, 1, 1))
    body[:, 0, 3] = np.linspace(0, 0.5, n)
    body[:, 2, 3] = 0.1
    yaw = np.radians(5.0)
    body[:, :2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    cmd = body.copy()
    cmd[:, 0, 3] *= 2.0
    cmd[:, :3, :3] = np.eye(3)                            # the engine's body faces the path
    rep = report_of("physics", path, body, cmd, period_s=0.5, rate_hz=100, height_m=0.1, max_slip_m=0.0)
    assert rep.distance_m == pytest.approx(0.5, abs=1e-3) and rep.commanded_distance_m == pytest.approx(1.0, abs=1e-3)
    assert rep.distance_ratio == pytest.approx(0.5, abs=2e-3)
    assert rep.heading_error_deg == pytest.approx(5.0, abs=1e-6)
    assert rep.path_heading_error_deg == pytest.approx(5.0, abs=1e-6)
    assert not rep.fell
    rep = report_of("physics", path, body, body, 0.5, 100, 0.1, 0.0)      # the engine turned too
    assert rep.heading_error_deg == pytest.approx(0.0, abs=1e-9)
    assert rep.path_heading_error_deg == pytest.approx(5.0, abs=1e-6)
    tipped = body.copy()
    tipped[50:, :3, :3] = [[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]]   # rolled 53°: uprightness 0.6
    rep = report_of("physics", path, tipped, cmd, 0.5, 100, 0.1, 0.0)
    assert rep.min_upright == pytest.approx(0.6) and rep.fell


def test_slip_meter_integrates_contact_point_travel_per_touchdown():
    m = SlipMeter(2)
    contact = np.array([True, False])
    for _ in range(10):
        m.step(contact, np.array([[0.01, 0.0], [5.0, 5.0]]), 0.1)     # 1 cm/s for 1 s on leg 0
    assert m.max_m == pytest.approx(0.01)
    m.step(np.array([False, True]), np.array([[0.0, 0.0], [0.0, 0.003]]), 1.0)
    assert m.travel[0].tolist() == [0.0, 0.0] and m.max_m == pytest.approx(0.01)


def test_contact_point_velocity_is_the_rigid_body_velocity_of_the_lowest_point():
    """Translation moves every contact point with the body; a rotation ω about the root moves the
    lowest point of each foot sphere by ω × (point − root): so a sphere rolling without slipping
    (centre velocity ω × r about its contact) reads zero."""
    fig = load_figure("servo_quadruped")
    mjf = MjFigure(fig)
    mjf.set_pose(np.eye(4), fig.reference_q)
    from poda_hw.sim.mj import mujoco
    d = mjf.data
    d.qvel[:] = 0.0
    d.qvel[0] = 0.1                                       # body slides along x at 0.1 m/s
    mujoco.mj_forward(mjf.model, d)
    v = mjf.contact_point_velocity()
    assert np.allclose(v, [[0.1, 0.0]] * 4, atol=1e-12)
    d.qvel[:] = 0.0
    d.qvel[4] = 0.5                                       # body pitches about y at 0.5 rad/s
    mujoco.mj_forward(mjf.model, d)
    v = mjf.contact_point_velocity()
    w = np.array([0.0, 0.5, 0.0])
    R = mjf.root_pose()
    for i, g in enumerate(mjf.layout.feet_geom):
        point = d.geom_xpos[g] - [0, 0, mjf.model.geom_size[g, 0]]
        expect = np.cross(w, point - R[:3, 3])
        assert np.allclose(v[i], expect[:2], atol=1e-12)


def test_preview_cli_writes_video_and_summary(tmp_path, capsys):
    from poda_hw.cli import main
    out, summ = tmp_path / "walk.mp4", tmp_path / "walk.json"
    assert main(["preview", "servo_quadruped", "--seconds", "0.5", "--out", str(out), "--summary", str(summ),
                 "--size", "160x120"]) == 0
    assert out.stat().st_size > 1000
    data = json.loads(summ.read_text())
    for key in ("distance_m", "commanded_distance_m", "heading_error_deg", "min_upright", "fell",
                "max_foot_slip_m", "frames"):
        assert key in data
    assert data["frames"] == 50 and data["mode"] == "kinematic" and data["fell"] is False
    gif = tmp_path / "walk.gif"
    assert main(["preview", "hexapod", "--seconds", "0.3", "--physics", "--out", str(gif), "--size", "96x64"]) == 0
    from PIL import Image
    with Image.open(gif) as im:
        assert im.n_frames == 10 and im.size == (96, 64)


def test_preview_cli_refuses_bad_requests_in_one_line(tmp_path, capsys, monkeypatch):
    from poda_hw.cli import main
    assert main(["preview", "servo_quadruped", "--out", str(tmp_path / "x.avi")]) == 1
    assert "must end in .mp4 or .gif" in capsys.readouterr().err
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["preview", "servo_quadruped", "--viewer"]) == 1
    err = capsys.readouterr().err
    assert "needs a display" in err and "Traceback" not in err
    assert main(["preview", "servo_quadruped", "--servo", "SCS0009"]) == 1
    assert "known profiles" in capsys.readouterr().err
    assert main(["preview", "servo_quadruped", "--closed-loop"]) == 1
    assert "needs --physics" in capsys.readouterr().err


#: code paths that load MuJoCo first in a process: the demo's twin run (stopped at its first call after
#: its imports), the preview modules, the model builder
FIRST_MUJOCO = {
    "demo": "import poda_hw.cli.demo as demo\n"
            "assert 'mujoco' not in sys.modules\n"
            "class Stop(Exception): pass\n"
            "def stop(*a, **k): raise Stop\n"
            "demo.load_rig = stop\n"
            "try:\n    demo.twin_run(None, [], None)\nexcept Stop:\n    pass\n",
    "sim.preview": "import poda_hw.sim.preview\n",
    "sim.video": "import poda_hw.sim.video\n",
    "sim.mjfigure": "import poda_hw.sim.mjfigure\n",
    "sim.mjcf": "from poda_hw import load_figure\nfrom poda_hw.sim.mjcf import build_model\n"
                "build_model(load_figure('servo_quadruped'))\n",
}


def first_mujoco_gl(entry: str, **env: str) -> tuple[str, str]:
    """(MUJOCO_GL, the module of MuJoCo's GLContext — the backend MuJoCo picked at import) after
    `entry` loaded MuJoCo in a fresh process with no display and `env` (MUJOCO_GL removed unless given,
    and PYOPENGL_PLATFORM, which MuJoCo's import in this process set)."""
    unset = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
    base = {k: v for k, v in os.environ.items() if k not in unset}
    code = ("import os, sys\n" + FIRST_MUJOCO[entry] +
            "import mujoco\nprint(os.environ['MUJOCO_GL'], mujoco.GLContext.__module__)\n")
    out = subprocess.run([sys.executable, "-c", code], env=base | env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    gl, module = out.stdout.split()
    return gl, module


@pytest.mark.parametrize("entry", list(FIRST_MUJOCO))
def test_mujoco_loads_headless_by_default_on_every_path(entry):
    assert first_mujoco_gl(entry) == ("egl", "mujoco.egl")


def test_a_given_mujoco_gl_is_kept():
    assert first_mujoco_gl("demo", MUJOCO_GL="osmesa") == ("osmesa", "mujoco.osmesa")
