"""The compiled sole task (poda_hw/compiled/sole_kernels.py): the numba kernel and the NumPy path
(`limb.sole.hold_sole`, SVD pseudoinverses) give the same angles; its pseudoinverse from the Gram
matrix's eigenvectors is the Penrose inverse at every rank; its step moves the foot only to second
order (the orientation term lies in the position task's null space: finite differences)."""

from __future__ import annotations

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.compiled.backend import HAVE_NUMBA
from poda_hw.compiled.leg_kernels import LegSolver
from poda_hw.compiled.sole_kernels import SoleSolver

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="compares the numba kernel with the NumPy path")


@pytest.fixture(scope="module")
def biped():
    return load_figure("biped")


@pytest.fixture(scope="module")
def solvers(biped):
    legs = [i for i, c in enumerate(biped.legs) if c.sole_m is not None]
    return (SoleSolver(LegSolver(biped, backend="numba"), legs),
            SoleSolver(LegSolver(biped, backend="numpy"), legs))


def _turn(axis, angle):
    """(3, 3) the rotation by `angle` rad about the unit `axis` (Rodrigues)."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _problems(biped, B, rng, move_m, tilt_rad):
    """q (B, n_joints) near the standing pose, targets (B, L, 3) and wanted orientations (B, S, 3, 3)
    the feet and ends there, moved by up to move_m and turned by up to tilt_rad."""
    q = np.tile(biped.reference_q, (B, 1)) + rng.uniform(-0.1, 0.1, (B, biped.n_joints))
    targets = np.empty((B, len(biped.legs), 3))
    want = np.empty((B, len(biped.legs), 3, 3))
    for j in range(B):
        for i, c in enumerate(biped.legs):
            F = c.forward(biped.q_of(q[j], c.name))
            targets[j, i] = F[:3, 3] + rng.uniform(-move_m, move_m, 3)
            axis = rng.normal(size=3)
            want[j, i] = _turn(axis / np.linalg.norm(axis), rng.uniform(0, tilt_rad)) @ F[:3, :3]
    return q, targets, want


def test_the_compiled_kernel_and_the_numpy_path_give_the_same_angles(biped, solvers):
    nb, npy = solvers
    q, targets, want = _problems(biped, 64, np.random.default_rng(1), 0.02, 0.2)
    q_nb, q_np = q.copy(), q.copy()
    err_nb, err_np = nb.hold(q_nb, targets, want), npy.hold(q_np, targets, want)
    assert np.max(np.abs(q_nb - q_np)) < 1e-12
    assert np.max(np.abs(err_nb - err_np)) < 1e-12
    assert np.max(np.abs(q_nb - q)) > 0.01                              # it did move …
    assert np.mean(err_nb < 1e-9) > 0.9        # … and met most soles (a few are held back by joint limits)


@pytest.mark.parametrize("backend", [0, 1], ids=["numba", "numpy"])
def test_a_chained_hold_is_the_one_frame_calls_each_from_the_last(biped, solvers, backend):
    """`hold(..., chained=True)` (a posture's move, frame after frame) gives what B one-frame calls give,
    frame j started from frame j − 1's result; `legs` picks the sole legs held, leaving the others."""
    task = solvers[backend]
    q, targets, want = _problems(biped, 6, np.random.default_rng(4), 0.01, 0.1)
    leg = int(task.legs[-1])
    sl = biped.slices[biped.legs[leg].name]
    chained = q.copy()
    err = task.hold(chained, targets, want[:, [leg]], legs=np.array([leg]), chained=True)
    start = q[0, sl]
    for j in range(len(q)):
        one = q[j:j + 1].copy()
        one[0, sl] = start
        e = task.hold(one, targets[j:j + 1], want[j:j + 1, [leg]], legs=np.array([leg]))
        assert np.array_equal(chained[j], one[0]) and err[j, 0] == e[0, 0]
        start = one[0, sl]
    others = np.ones(biped.n_joints, dtype=bool)
    others[sl] = False
    assert np.array_equal(chained[:, others], q[:, others])           # the other leg's joints untouched
    assert np.max(np.abs(chained[:, sl] - q[:, sl])) > 1e-3


def test_the_gram_pseudoinverse_is_the_penrose_inverse_at_every_rank():
    from poda_hw.compiled import sole_kernels
    rng = np.random.default_rng(2)
    for rank in (3, 2, 1, 0):
        A = rng.normal(size=(3, rank)) @ rng.normal(size=(rank, 6))          # (3, 6) of this rank
        Gp = np.empty((3, 3))
        sole_kernels._gram_pinv(np.ascontiguousarray(A.T), 3, 6, 1e-6, np.empty((3, 3)), np.empty((3, 3)), Gp)
        P = A.T @ Gp                                                         # A⁺ = Aᵀ (A Aᵀ)⁺
        assert P == pytest.approx(np.linalg.pinv(A, rcond=1e-6), abs=1e-12)
        assert A @ P @ A == pytest.approx(A, abs=1e-12) and P @ A @ P == pytest.approx(P, abs=1e-12)
        assert A @ P == pytest.approx((A @ P).T, abs=1e-12) and P @ A == pytest.approx((P @ A).T, abs=1e-12)


def test_the_sole_term_leaves_the_foot_in_place_to_first_order(biped, solvers):
    """One step with the foot at its target: the step is the orientation term alone. Halving the
    orientation error halves the end frame's turn (first order) and quarters the foot's move."""
    nb, _ = solvers
    leg = int(nb.legs[0])
    c = biped.legs[leg]
    q0 = biped.reference_q + np.random.default_rng(3).uniform(-0.1, 0.1, biped.n_joints)
    F0 = c.forward(biped.q_of(q0, c.name))
    moved, turned = [], []
    for eps in (1e-2, 5e-3, 2.5e-3):
        want = np.tile(F0[:3, :3], (1, len(nb.legs), 1, 1))
        want[0, 0] = _turn(np.array([0.6, -0.8, 0.0]), eps) @ F0[:3, :3]
        targets = np.tile(F0[:3, 3], (1, len(biped.legs), 1))
        q = q0[None].copy()
        nb.hold(q, targets, want, iterations=1)
        F = c.forward(biped.q_of(q[0], c.name))
        moved.append(np.linalg.norm(F[:3, 3] - F0[:3, 3]))
        turned.append(np.arccos(np.clip((np.trace(F[:3, :3] @ F0[:3, :3].T) - 1) / 2, -1, 1)))
    for a, b in zip(turned, turned[1:]):
        assert a / b == pytest.approx(2.0, rel=0.02)
    for a, b in zip(moved, moved[1:]):
        assert a / b == pytest.approx(4.0, rel=0.1)
    assert moved[0] < 1e-2 * turned[0] * c.reach()
