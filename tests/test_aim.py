"""Chains that are not legs pointing at a world point (Engine.look_at, locomotion.aim)."""

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError
from poda_hw.figure.loader import resolve_figure
from poda_hw.locomotion.aim import Aim, pointing_error, pointing_jacobian
from poda_hw.locomotion.engine import Engine

POINT_DEG = 0.1          # the end's axis on the target, once turned


@pytest.fixture(scope="module")
def animal():
    return load_figure(resolve_figure("poda_quadruped"))


def test_the_pointing_jacobian_matches_finite_differences(animal):
    aim = Aim(animal, np.full(animal.n_joints, 3.0), 0.01)
    c = aim.chains[0]
    axis = aim.axes[c.name]
    assert [ch.name for ch in aim.chains] == ["neck"]
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(c.lower, c.upper)
        x = rng.normal(size=3) + [1.0, 0.0, 0.5]
        J = pointing_jacobian(c, q, x, axis)
        h = 1e-6
        fd = np.array([(pointing_error(c, q + h * e, x, axis)[0] - pointing_error(c, q - h * e, x, axis)[0]) / (2 * h)
                       for e in np.eye(c.n)]).T
        assert np.allclose(J, fd, atol=1e-7)


def _angle_deg(eng, f, x):
    c = eng.aim.chains[0]
    S = f.body_in_world @ eng.figure.section_poses(f.q)[c.parent]
    return np.degrees(pointing_error(c, f.q[eng.figure.slices[c.name]], S[:3, :3].T @ (x - S[:3, 3]),
                                     eng.aim.axes[c.name])[1])


@pytest.mark.slow
def test_the_neck_turns_to_a_target_under_its_speed_limits_and_back(animal):
    eng = Engine(animal)
    list(eng.run(0.5))
    c = eng.aim.chains[0]
    sl = eng.figure.slices[c.name]
    for x in ([4.0, 1.5, 1.2], [3.0, -2.0, 0.3], None):
        target = None if x is None else np.array(x)
        eng.look_at(target)
        prev = None
        for f in eng.run(2.0):
            if prev is not None:
                assert np.all(np.abs(f.q[sl] - prev.q[sl]) * eng.rate_hz <= eng.joint_speed_rad_s[sl] * (1 + 1e-9))
            prev = f
        if target is None:
            assert np.allclose(f.q[sl], c.center, atol=1e-12)
        else:
            assert _angle_deg(eng, f, target) <= POINT_DEG                  # the body walked meanwhile


@pytest.mark.slow
def test_a_refused_look_at_changes_nothing(animal):
    a, b = Engine(animal), Engine(animal)
    for e in (a, b):
        list(e.run(0.3))
    for bad in ([1.0, 2.0], [np.nan, 0, 0], "abc", [1e9, 0, 0]):
        with pytest.raises(PodaError, match="look_at"):
            a.look_at(bad)
    for fa, fb in zip(a.run(1.0), b.run(1.0)):
        assert np.array_equal(fa.q, fb.q)
    with pytest.raises(PodaError, match="no chain to aim"):
        Engine(load_figure(resolve_figure("servo_quadruped"))).look_at([1, 0, 0])


@pytest.mark.slow
def test_the_neck_aims_while_posing(animal):
    eng = Engine(animal)
    eng.posture("sit")
    eng.look_at([2.0, 0.0, 0.2])
    while not eng.posed:
        eng.step()
    f = list(eng.run(1.0))[-1]
    assert _angle_deg(eng, f, np.array([2.0, 0.0, 0.2])) <= POINT_DEG
