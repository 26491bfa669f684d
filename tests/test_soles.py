"""Flat soles: the orientation task in the null space of the foot's position task (limb/sole.py), the
`sole_m` key, the engine holding the biped's soles level (planted ones not twisting on the ground), and
the sole as a box in the MuJoCo model, its bottom on the ground where the engine plants the foot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import ConfigError
from poda_hw.figure.loader import resolve_figure
from poda_hw.limb.kinematics import Chain
from poda_hw.limb.sole import hold_sole, prioritised_step
from poda_hw.locomotion.engine import Engine

BIPED = resolve_figure("biped")


@pytest.fixture(scope="module")
def biped():
    return load_figure(BIPED)


@pytest.fixture(scope="module")
def circle_frames(biped):
    """Four seconds of the biped's walk on circle:1.0 (it turns 14°): its frames and the engine."""
    e = Engine(biped, path="circle:1.0")
    return e, [e.step() for _ in range(400)]


def _rot(R):
    return R[:3, :3]


def test_the_sole_task_meets_position_and_orientation_on_a_six_joint_leg(biped):
    leg = biped.legs[0]
    q0 = biped.q_of(biped.reference_q, leg.name)
    want = leg.forward(q0)
    target = want[:3, 3] + [0.02, -0.015, 0.01]
    start = q0 + np.radians([8, -6, 5, -4, 7, -9])
    q, err = hold_sole(leg, start[None], target[None], _rot(want)[None])
    q = q[0]
    F = leg.forward(q)
    assert err[0] < 1e-9 and np.linalg.norm(F[:3, 3] - target) < 1e-9
    assert np.all(q >= leg.lower) and np.all(q <= leg.upper)


def test_the_position_task_comes_first_when_the_orientation_cannot_be_met():
    """A planar 3-joint arm: its end point reached, the orientation only as far as the null space
    (one joint) allows — the position error of the step is the first task's alone."""
    arm = Chain.from_dh([[0.1, 0, 0, 0], [0.1, 0, 0, 0], [0.05, 0, 0, 0]])
    q = np.radians([20.0, 30.0, -10.0])
    J = arm.jacobian(q)
    dx = np.array([0.003, -0.002, 0.0])
    e_o = np.array([0.2, -0.1, 0.05])              # tilts out of the plane: unreachable, and a yaw
    dq = prioritised_step(J, dx, e_o)
    assert prioritised_step(np.stack([J, J]), np.stack([dx, dx]), np.stack([e_o, e_o]))[1] == pytest.approx(dq)
    assert J[:3] @ dq == pytest.approx(dx, abs=1e-12)
    assert (J[3:] @ dq)[2] != 0.0                 # the yaw it could make, it made


def test_sole_m_is_validated_naming_the_line_and_key_and_copied_by_a_mirror(tmp_path, biped):
    text = BIPED.read_text()
    assert [c.sole_m.tolist() for c in biped.legs] == [[0.12, 0.06], [0.12, 0.06]]
    for bad, why in [(text.replace("sole_m = [0.12, 0.06]", "sole_m = [0.12]"), "must have 2 numbers"),
                     (text.replace("sole_m = [0.12, 0.06]", "sole_m = [0.12, 0]"), "every number must be in"),
                     (text.replace("foot_radius_m = 0.02 ", "foot_radius_m = 0.0 "), "a sole needs foot_radius_m > 0"),
                     (text.replace('mirror = "left"', 'mirror = "left"\nkind = "chain"\nsole_m = [0.1, 0.1]'),
                      "only a leg")]:
        p = tmp_path / "b.toml"
        p.write_text(bad)
        with pytest.raises(ConfigError, match=r"b.toml:\d+: chain\[\d\].sole_m: " + why):
            load_figure(p)


def test_the_engine_holds_the_soles_level_and_planted_soles_do_not_turn(circle_frames, biped):
    e, frames = circle_frames
    worst_tilt = worst_twist = 0.0
    before = None
    for f in frames:
        heading = []
        for i, c in enumerate(biped.legs):
            R = _rot(f.body_in_world) @ _rot(c.forward(biped.q_of(f.q, c.name))) @ e.soles.legs[i][3].T
            worst_tilt = max(worst_tilt, math.acos(min(1.0, R[2, 2])))
            heading.append(math.atan2(R[1, 0], R[0, 0]))
        if before is not None:
            still = f.contact & before[1]
            worst_twist = max(worst_twist, float(np.max(np.abs(np.subtract(heading, before[0])[still]), initial=0)))
        before = (heading, f.contact.copy())
        assert f.residual_m.max() < 1e-4
    yaw = math.atan2(frames[-1].body_in_world[1, 0], frames[-1].body_in_world[0, 0])
    assert math.degrees(yaw) > 10                 # it turned …
    assert worst_tilt < 1e-6 and worst_twist < 1e-6   # … on level soles that do not twist on the ground
    assert e.soles.max_error_rad < 1e-6


def test_figures_without_soles_are_untouched():
    assert not Engine(load_figure("servo_quadruped")).soles.active


@pytest.mark.sim
def test_the_sole_is_a_box_whose_bottom_lies_on_the_ground_where_the_engine_plants_the_foot(circle_frames, biped):
    from poda_hw.sim.mjcf import figure_mjcf
    from poda_hw.sim.mjfigure import MjFigure
    assert figure_mjcf(biped).count('type="box" size="0.06 0.03 0.01"') == 2
    _, frames = circle_frames
    mjf = MjFigure(biped)
    m, d = mjf.model, mjf.data
    for f in frames[::25]:
        mjf.set_pose(f.body_in_world, f.q)
        for i in np.flatnonzero(f.contact):
            g = mjf.layout.feet_geom[i]
            R = d.geom_xmat[g].reshape(3, 3)
            corners = [d.geom_xpos[g] + R @ (np.array([sx, sy, -1.0]) * m.geom_size[g])
                       for sx in (-1, 1) for sy in (-1, 1)]
            assert np.array(corners)[:, 2] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.slow
@pytest.mark.sim
def test_the_biped_walks_on_its_soles_in_physics_and_falls_on_points(biped, tmp_path):
    """1 m straight, closed loop (the physics table's row, shortened): the bar met on the soles; the
    same figure with sphere feet falls within a second or two."""
    from poda_hw.sim.preview import physics_preview
    from poda_hw.sim.tune import meets_bar
    e = Engine(biped)
    rep = physics_preview(e, 1.0 / e.gait.speed_mps, stop_when_fallen=True, closed_loop=True)
    assert meets_bar(rep.as_dict()), rep.lines()
    p = tmp_path / "points.toml"
    p.write_text(BIPED.read_text().replace("sole_m = [0.12, 0.06]", ""))
    e = Engine(load_figure(p))
    rep = physics_preview(e, 1.0 / e.gait.speed_mps, stop_when_fallen=True, closed_loop=True)
    assert rep.fell and rep.seconds < 3.0, rep.lines()


def test_the_stop_and_the_postures_hold_the_stance_soles_level(biped):
    """Through a controlled stop on a circle, a move to `sit` (the body pitched up and lowered) and to
    `rest` and back to walking, every planted sole stays level (≤ 1°; it is held to 1e-6 rad)."""
    e = Engine(biped, path="circle:1.0")
    standing = [leg[3] for leg in e.soles.legs]
    worst = {}

    def walk(label, n):
        tilt = 0.0
        for _ in range(n):
            f = e.step()
            for i, c in enumerate(biped.legs):
                if f.contact[i]:
                    R = _rot(f.body_in_world) @ _rot(c.forward(biped.q_of(f.q, c.name))) @ standing[i].T
                    tilt = max(tilt, math.degrees(math.acos(min(1.0, R[2, 2]))))
        worst[label] = tilt
        return f

    walk("walk", 64)
    e.stop()
    walk("stop", 250)
    assert e.settled
    e.posture("sit")
    body = walk("sit", 100).body_in_world
    assert e.posed and abs(math.degrees(math.asin(body[2, 0]))) > 5          # pitched: the soles did turn
    e.posture("rest")
    walk("rest", 100)
    e.start()
    walk("walk off", 150)
    assert max(worst.values()) <= 1.0, worst
    assert max(worst.values()) < 1e-4, worst
