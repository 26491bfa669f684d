"""Steps: Catmull-Rom through key leg positions, adapted between lift-off and foothold (poda_hw.locomotion.step)."""

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.locomotion import step as step_module
from poda_hw.locomotion.step import KeyPosition, Step, default_keys, pose_key


def test_pose_key_moves_the_foot_with_ik_and_records_it_relative_to_the_reference():
    leg = load_figure("servo_quadruped").chain("front_left")
    target = leg.reference_in_parent + [0.02, 0.0, 0.03]
    key, q = pose_key(leg, target, leg.center, centers=leg.center, gains=leg.gain)
    assert np.linalg.norm(leg.position(q) - target) < 1e-6
    np.testing.assert_allclose(key.foot_m, [0.02, 0.0, 0.03], atol=1e-6)


def test_generic_step_height_and_key_centres_are_interpolated_in_progress():
    n = 3
    keys = [KeyPosition(np.array([-0.03, 0, 0]), np.zeros(n), np.zeros(n)),
            KeyPosition(np.array([0.0, 0, 0.02]), np.ones(n), np.full(n, 0.5)),
            KeyPosition(np.array([0.03, 0, 0]), np.full(n, 2.0), np.ones(n))]
    step = Step(keys, np.zeros(n), np.zeros(n))
    assert abs(step.height_m - 0.02) < 2e-3
    assert step.shape(0.0) == (0.0, 0.0) and abs(step.shape(1.0)[0]) < 1e-12
    assert abs(step.shape(0.5)[0] - 0.02) < 1e-9                      # the apex key is passed through
    c, g = step.centers_gains(0.5)
    np.testing.assert_allclose(c, 1.0, atol=1e-9)
    np.testing.assert_allclose(g, 0.5, atol=1e-9)
    c, g = step.centers_gains(0.25)
    np.testing.assert_allclose(c, 0.5, atol=1e-6)


def test_adapted_transfer_runs_from_lift_off_to_foothold_and_leaves_at_rest_in_the_world():
    step = Step(default_keys(0.06, 0.02), np.zeros(3), np.zeros(3))
    A, B = np.array([-0.03, 0.05]), np.array([0.035, 0.055])
    v_body = np.array([0.1, 0.0])                       # the body moves forward at 0.1 m/s
    V = -v_body                                         # a planted foot seen from the body
    T = 0.25
    tr = step.adapt(A, B, V, V, T)
    np.testing.assert_allclose(tr.at(0.0)[0], A, atol=1e-12)
    np.testing.assert_allclose(tr.at(1.0)[0], B, atol=1e-12)
    assert tr.at(0.0)[1] == 0.0 and abs(tr.at(1.0)[1]) < 1e-12     # on the ground at both ends
    assert tr.at(0.5)[1] > 0.015                                    # lifted in between
    h = 1e-6
    v0 = (tr.at(h)[0] - tr.at(0.0)[0]) / (h * T)                    # body-frame foot velocity at lift-off
    np.testing.assert_allclose(v0 + v_body, 0.0, atol=1e-4)         # at rest in the world


def test_transfers_at_many_legs_equal_each_transfer_alone_and_end_equals_phase_one():
    from poda_hw.locomotion.step import KeyPosition, transfers_at
    rng = np.random.default_rng(3)
    steps = [Step(default_keys(0.06, 0.02), np.zeros(3), np.zeros(3)),
             Step([KeyPosition(np.array(p)) for p in ([-0.04, 0, 0], [-0.04, 0.01, 0.03], [0.05, 0.0, 0.01])],
                  np.zeros(3), np.zeros(3))]
    trs = [s.adapt(rng.normal(0, 0.03, 2), rng.normal(0, 0.03, 2), rng.normal(0, 0.1, 2), rng.normal(0, 0.1, 2), 0.3)
           for s in steps * 3]
    phis = [np.sort(rng.uniform(-0.2, 1.2, 7)) for _ in trs]
    H, h, lam = transfers_at(trs, phis)
    start = 0
    for tr, phi in zip(trs, phis):
        for p in phi:
            Hs, hs, ls = tr.at(p)
            np.testing.assert_allclose(H[start], Hs, atol=1e-15)
            assert abs(h[start] - hs) <= 1e-15 and abs(lam[start] - ls) <= 1e-15
            start += 1
        He, he = tr.end()
        np.testing.assert_allclose(He, tr.at(1.0)[0], atol=1e-12)
        assert abs(he - tr.at(1.0)[1]) <= 1e-12


def test_steps_with_the_same_keys_share_one_shape_and_keep_their_own_centres(monkeypatch):
    """A step's curve and tables are computed once per set of key foot positions (the engine's set-up:
    insect14's 14 legs on one default step, and every engine made again); each step is the one it would
    be alone, with its own centres, and the shared arrays are read-only."""
    n = 3
    keys = default_keys(0.06, 0.02)
    raised = [KeyPosition(np.array([0.0, 0.0, 0.03])) if i == 2 else k for i, k in enumerate(keys)]
    own = [KeyPosition(k.foot_m, np.full(n, 0.4), np.ones(n)) for k in keys]
    sets, centers = [keys, keys, raised, own], [np.zeros(n), np.full(n, 0.1), np.full(n, 0.2), np.full(n, 0.3)]
    steps = [Step(k, c, np.ones(n)) for k, c in zip(sets, centers)]
    assert steps[1]._height is steps[0]._height and steps[3].curve is steps[0].curve
    assert steps[2]._height is not steps[0]._height
    with pytest.raises(ValueError):
        steps[0]._height[0] = 1.0
    monkeypatch.setattr(step_module, "_TABLES", {})
    lam = np.linspace(0, 1, 7)
    for step, k, c in zip(steps, sets, centers):
        alone = Step(k, c, np.ones(n))                              # computed afresh
        assert alone._height is not step._height and alone.arclength_m == step.arclength_m
        assert np.array_equal(step._height, alone._height) and np.array_equal(step._lateral, alone._lateral)
        assert all(np.array_equal(a, b) for a, b in zip(step.centers_gains(lam), alone.centers_gains(lam)))
    np.testing.assert_allclose(steps[1].centers_gains(0.5)[0], 0.1)
    np.testing.assert_allclose(steps[3].centers_gains(0.5)[0], 0.4)
