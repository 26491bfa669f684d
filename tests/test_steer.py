"""Steering by velocity: engine.command(speed=V, turn_rate_dps=W) grows the body path on line as a
turn of curvature W/V (poda_hw.locomotion.steer), C1 at its joins, far enough ahead for the footholds
and the yaw, with bounded memory."""

import math

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.bridge.recording import support_slip_m
from poda_hw.errors import PodaError, UnreachableError
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.steer import Steer


@pytest.mark.parametrize("turn_dps,speed", [(10.0, 0.03), (-90.0, 0.05), (0.0, 0.05), (1.0, 0.2)])
def test_the_arc_starts_at_the_join_on_its_tangent_with_the_commanded_curvature(turn_dps, speed):
    st = Steer([1.0, 2.0], 0.3, speed, turn_dps, ahead_m=1.0)
    s0 = st.join_progress_m
    assert np.allclose(st.path.position(s0), [1.0, 2.0], atol=1e-12)
    assert float(st.path.heading(s0)) == pytest.approx(0.3, abs=1e-12)        # C1: the old tangent
    kappa = math.radians(turn_dps) / speed
    s = np.linspace(s0, st.path.arc.s(st.path.spline.u_max - 6), 500)
    assert np.allclose(st.path.curvature(s), kappa, rtol=0.01, atol=1e-9)
    assert st.remaining_m(s0) >= 1.0
    assert st.max_curvature_per_m == pytest.approx(abs(kappa), rel=0.01, abs=1e-9)


def test_a_regrown_window_is_the_same_curve_with_the_points_behind_dropped():
    st = Steer([0.0, 0.0], 0.0, 0.05, 30.0, ahead_m=0.5)
    s = 0.4 * st.path.length_m
    p, h = st.path.position(s), st.path.heading(s)
    s_new = st.regrow(s, 0.5)
    assert np.allclose(st.path.position(s_new), p, atol=1e-12)
    assert float(st.path.heading(s_new)) == pytest.approx(float(h), abs=1e-12)
    assert st.j0 > 0 and st.remaining_m(s_new) >= 0.5


@pytest.mark.parametrize("turn_dps", [25.0, -40.0, 0.0])
def test_a_window_s_arclength_table_is_the_one_integrated_for_it(turn_dps):
    """A window's table is moved from the window of as many points at the origin (`steer._ARCS`): it equals
    the table integrated for the window itself, at the command and after regrowing."""
    from poda_hw.locomotion.spline import ArcLength
    st = Steer([1.3, -0.4], 0.7, 0.08, turn_dps, ahead_m=1.5)
    for _ in range(3):
        fresh = ArcLength(st.path.spline)
        assert st.path.arc.spline is st.path.spline
        assert np.abs(st.path.arc.s_table - fresh.s_table).max() <= 1e-12
        st.regrow(0.6 * st.path.length_m, 1.5)


def _record(eng, seconds):
    body, feet, contact, residual = [], [], [], []
    for f in eng.run(seconds):
        body.append(np.array(f.body_in_world))
        feet.append(np.array(f.feet_in_world))
        contact.append(np.array(f.contact))
        residual.append(f.residual_m.max())
    return np.array(body), np.array(feet), np.array(contact), np.array(residual)


@pytest.mark.slow
@pytest.mark.parametrize("kinematic", [False, True], ids=["dynamics", "kinematic"])
def test_steering_turns_at_the_commanded_rate_with_feet_planted(kinematic):
    eng = Engine(load_figure("servo_quadruped"), kinematic=kinematic)
    _record(eng, 1.0)
    v = eng.gait.speed_mps
    eng.command(turn_rate_dps=12.0)
    assert eng.turn_rate_dps == 12.0
    b1, f1, c1, r1 = _record(eng, 15.0)
    eng.command(speed=1.3 * v)                               # a new speed keeps the turn rate
    assert eng.turn_rate_dps == 12.0 and eng.gait.speed_mps == pytest.approx(1.3 * v)
    b2, f2, c2, r2 = _record(eng, 15.0)
    body, feet, contact = np.concatenate([b1, b2]), np.concatenate([f1, f2]), np.concatenate([c1, c2])
    yaw = np.unwrap(np.arctan2(body[:, 1, 0], body[:, 0, 0]))
    rate = np.degrees(np.diff(yaw)) * eng.rate_hz
    n1 = len(b1)
    assert rate[500:n1 - 1].mean() == pytest.approx(12.0, rel=0.05)
    assert rate[n1 + 500:].mean() == pytest.approx(12.0, rel=0.05)
    assert support_slip_m(feet, contact).max() <= 1e-4
    assert max(r1.max(), r2.max()) <= 1e-4
    assert np.all(feet[:, :, 2] >= eng.foot_radius - 1e-4)
    eng.command(path="straight")
    assert eng.turn_rate_dps == 0.0


@pytest.mark.slow
def test_an_endless_steer_keeps_its_memory_bounded_and_the_body_smooth():
    eng = Engine(load_figure("hexapod"), kinematic=True)              # a fast tripod: many windows
    eng.command(turn_rate_dps=-20.0)
    sizes, js = [], []
    body = []
    for k in range(6000):
        f = eng.step()
        body.append(np.array(f.body_in_world[:2, 3]))
        if k % 100 == 0:
            sizes.append(len(eng.path.spline.points))
            js.append(eng._steer.j0)
    assert js[-1] > 10 * (js[1] + 1)                       # regrown many times
    assert max(sizes) <= 2 * min(sizes[1:]) + 10                     # bounded
    step = np.linalg.norm(np.diff(np.array(body), axis=0), axis=1)
    assert np.abs(np.diff(step)).max() <= 1e-6                       # no jump where a window is regrown


def test_a_turn_the_legs_cannot_follow_is_refused():
    eng = Engine(load_figure("servo_quadruped"), kinematic=True)
    list(eng.run(0.5))
    with pytest.raises(UnreachableError, match="out of reach"):
        eng.command(turn_rate_dps=100.0)                  # a 17 mm radius at 0.03 m/s
    with pytest.raises(PodaError, match="cannot turn in place"):
        eng.command(turn_rate_dps=300.0)                  # 5.7 mm: turning in place
    assert eng.turn_rate_dps == 0.0


@pytest.mark.slow
def test_steered_frames_do_not_depend_on_the_block_size():
    """The window is regrown before a block, so at other frames for other block sizes: the same curve."""
    fig = load_figure("hexapod")
    out = []
    for block in (1, 64):
        eng = Engine(fig, block_frames=block)
        frames = []
        for k in range(400):
            if k == 37:
                eng.command(turn_rate_dps=25.0)
            if k == 250:
                eng.command(speed=0.8 * eng.gait.speed_mps)
            f = eng.step()
            frames.append(np.concatenate([f.q, f.feet_in_world.ravel(), f.body_in_world.ravel()]))
        out.append(np.array(frames))
    assert np.abs(out[0] - out[1]).max() <= 1e-9
