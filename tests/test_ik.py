"""Eq. 6: the task is met, the null space pulls to the centre angles, limits hold, steps stay bounded."""

import numpy as np
import pytest

from poda_hw.figure.loader import load_figure
from poda_hw.limb.ik import axis_angle, ik_step, rotation_log, solve_ik, task_error
from poda_hw.limb.kinematics import Chain


def arm(rng, n, limits=np.pi):
    rows = np.c_[rng.uniform(0.05, 0.2, n), rng.choice([0, np.pi / 2, -np.pi / 2], n),
                 rng.uniform(-0.05, 0.05, n), rng.uniform(-1, 1, n)]
    return Chain.from_dh(rows, "R" * n, lower=-limits * np.ones(n), upper=limits * np.ones(n))


@pytest.mark.parametrize("n", [6, 9])
def test_ik_step_achieves_J_dq_equals_dx_when_reachable(n):
    rng = np.random.default_rng(n)
    for _ in range(10):
        chain = arm(rng, n)
        q = rng.uniform(-1, 1, n)
        dx = rng.normal(size=3) * 1e-3
        J = chain.jacobian(q)[:3]
        if np.linalg.svd(J, compute_uv=False)[-1] < 0.06 * chain.reach():
            continue   # within the damping band the step is deliberately damped
        dq = ik_step(chain, q, dx, centers=rng.uniform(-1, 1, n), gains=np.full(n, 0.5))
        np.testing.assert_allclose(J @ dq, dx, atol=1e-12)


def test_null_space_moves_toward_centres_without_moving_the_foot():
    rng = np.random.default_rng(1)
    chain = arm(rng, 9)
    q = rng.uniform(-1, 1, 9)
    centers = np.zeros(9)
    gains = np.full(9, 0.1)
    dq = ik_step(chain, q, np.zeros(3), centers=centers, gains=gains)
    assert np.linalg.norm(chain.jacobian(q)[:3] @ dq) < 1e-12                  # first order: no foot motion

    def H(q_):
        return np.sum(gains * (q_ - centers) ** 2)

    assert H(q + dq) < H(q)                                                     # toward the centres
    eps = 1e-4                                                                  # second order only
    moved = np.linalg.norm(chain.position(q + eps * dq / np.linalg.norm(dq)) - chain.position(q))
    assert moved < 1e-6


@pytest.mark.parametrize("n", [3, 6, 9])
def test_solve_ik_reaches_random_reachable_targets(n):
    rng = np.random.default_rng(10 + n)
    for _ in range(25):
        chain = arm(rng, n)
        target = chain.position(rng.uniform(-2, 2, n))
        q, residual = solve_ik(chain, target, np.zeros(n))
        assert residual <= 1e-6
        assert np.linalg.norm(chain.position(q) - target) <= 1e-6
        assert np.all(q >= chain.lower) and np.all(q <= chain.upper)


def test_solve_ik_reaches_random_poses_of_a_6_joint_arm():
    rng = np.random.default_rng(5)
    for _ in range(25):
        chain = arm(rng, 6)
        qt = rng.uniform(-1, 1, 6)
        T = chain.forward(qt)
        q, residual = solve_ik(chain, T, qt + rng.normal(0, 0.3, 6))
        assert residual <= 1e-6
        np.testing.assert_allclose(chain.forward(q), T, atol=1e-6)


def test_stretched_leg_asked_further_gives_bounded_steps():
    chain = Chain.from_dh([[0.1, 0, 0, 0], [0.1, 0, 0, 0], [0.1, 0, 0, 0]], "RRR")
    q = np.array([0.0, 1e-4, 0.0])              # fully stretched along x
    worst = 0.0
    for _ in range(200):
        dq = ik_step(chain, q, np.array([1e-3, 0.0, 0.0]))   # further out: impossible
        worst = max(worst, np.abs(dq).max())
        q = q + dq
    assert worst < 0.05                          # never a jump
    assert np.linalg.norm(chain.position(q)) <= 0.3 + 1e-12


def test_limits_are_never_crossed_and_the_caller_learns_which_joint():
    chain = Chain.from_dh([[0.1, 0, 0, 0], [0.1, 0, 0, 0]], "RR", lower=[-0.2, -2], upper=[0.2, 2])
    q = np.array([0.19, 0.5])
    dq, info = ik_step(chain, q, np.array([0.0, 0.02, 0.0]), return_info=True)
    assert q[0] + dq[0] <= 0.2 + 1e-15
    assert info.locked[0] and not info.locked[1]
    # the free joint still serves the task as well as it can
    assert np.linalg.norm(task_error(chain, q + dq, chain.position(q) + [0, 0.02, 0])) < 0.02
    target = Chain.from_dh([[0.1, 0, 0, 0], [0.1, 0, 0, 0]], "RR").position([1.2, 0.0])   # needs q0 = 1.2
    q, residual, info = solve_ik(chain, target, np.zeros(2), return_info=True)
    assert residual > 1e-3 and np.all(np.abs(q[0]) <= 0.2 + 1e-15)


def test_rotation_log_inverts_rotations_including_near_pi():
    rng = np.random.default_rng(2)
    for angle in [0.0, 1e-9, 0.5, 2.0, np.pi - 1e-7, np.pi]:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        w = rotation_log(R)
        assert abs(np.linalg.norm(w) - angle) < 1e-6
        if 1e-6 < angle < np.pi - 1e-3:
            np.testing.assert_allclose(w / angle, axis, atol=1e-6)


def _rodrigues(axis, angle):
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_axis_angle_rebuilds_the_rotation_in_every_branch():
    rng = np.random.default_rng(3)
    for angle in [1e-3, 0.5, 2.0, np.pi - 1e-4, np.pi - 1e-7, np.pi]:     # skew part; near π the diagonal
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = _rodrigues(axis, angle)
        x, y, z, got = axis_angle(R)
        assert got == pytest.approx(angle, abs=1e-7)
        assert np.linalg.norm([x, y, z]) == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(_rodrigues([x, y, z], got), R, atol=1e-6)    # near π: ± 2 sin(π − angle)
        assert axis_angle(R.tolist()) == (x, y, z, got)
    assert axis_angle(np.eye(3)) == (0.0, 0.0, 0.0, 0.0)


def test_every_shipped_leg_reaches_its_reference():
    fig = load_figure("servo_quadruped")
    for leg in fig.legs:
        q = fig.q_of(fig.reference_q, leg.name)
        assert np.linalg.norm(leg.position(q) - leg.reference_in_parent) < 1e-9
