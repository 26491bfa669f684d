"""Forward kinematics against an independent formulation; Jacobians against central differences."""

import numpy as np
import pytest

from poda_hw.figure.loader import load_figure, shipped_figures
from poda_hw.limb.kinematics import Chain, link_transform, pose


def _rot(axis, angle):
    c, s = np.cos(angle), np.sin(angle)
    R = np.eye(4)
    i, j = {"x": (1, 2), "z": (0, 1)}[axis]
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _trans(x=0.0, z=0.0):
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, z
    return T


def _independent_fk(chain, q):
    """Screw-by-screw composition Rz(θ)·Tz(d)·Tx(a)·Rx(α) — built from elementary transforms."""
    T = chain.base.copy()
    for (a, alpha, d, theta), kind, qi in zip(chain.dh, chain.kinds, q):
        theta, d = (theta + qi, d) if kind == "R" else (theta, d + qi)
        T = T @ _rot("z", theta) @ _trans(z=d) @ _trans(x=a) @ _rot("x", alpha)
    return T


def random_chain(rng, n, kinds=None):
    rows = np.c_[rng.uniform(-0.2, 0.2, n), rng.uniform(-np.pi, np.pi, n),
                 rng.uniform(-0.1, 0.1, n), rng.uniform(-np.pi, np.pi, n)]
    kinds = kinds or "".join(rng.choice(["R", "P"], n))
    base = pose(rng.uniform(-0.1, 0.1, 3), rng.uniform(-np.pi, np.pi, 3))
    return Chain.from_dh(rows, kinds, base)


def fd_jacobian(chain, q, h=1e-6):
    J = np.zeros((6, chain.n))
    for i in range(chain.n):
        dq = np.zeros(chain.n)
        dq[i] = h
        Tp, Tm = chain.forward(q + dq), chain.forward(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ chain.forward(q)[:3, :3].T   # skew(ω)
        J[3:, i] = [dR[2, 1], dR[0, 2], dR[1, 0]]
    return J


def test_link_transform_matches_the_paper_columns():
    a, alpha, d, theta = 0.3, 0.7, -0.2, 1.1
    T = link_transform(a, alpha, d, theta)
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    np.testing.assert_allclose(T[:3, 0], [ct, st, 0])
    np.testing.assert_allclose(T[:3, 1], [-ca * st, ca * ct, sa])
    np.testing.assert_allclose(T[:3, 2], [sa * st, -sa * ct, ca])
    np.testing.assert_allclose(T[:3, 3], [a * ct, a * st, d])
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("seed", range(10))
def test_forward_kinematics_matches_an_independent_formulation(seed):
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, rng.integers(1, 12))
    q = rng.uniform(-2, 2, chain.n)
    np.testing.assert_allclose(chain.forward(q), _independent_fk(chain, q), atol=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_jacobian_matches_central_differences_random_chains_with_prismatic_joints(seed):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(1, 10))
    kinds = "".join(rng.choice(["R", "P"], n))
    if "P" not in kinds:
        kinds = "P" + kinds[1:]
    chain = random_chain(rng, n, kinds)
    q = rng.uniform(-2, 2, n)
    np.testing.assert_allclose(chain.jacobian(q), fd_jacobian(chain, q), atol=1e-7)


@pytest.mark.parametrize("path", shipped_figures(), ids=lambda p: p.stem)
def test_jacobian_matches_central_differences_every_shipped_chain(path):
    fig = load_figure(path)
    rng = np.random.default_rng(7)
    for chain in fig.chains:
        for _ in range(3):
            lo = np.where(np.isfinite(chain.lower), chain.lower, -2)
            hi = np.where(np.isfinite(chain.upper), chain.upper, 2)
            q = rng.uniform(lo, hi)
            np.testing.assert_allclose(chain.jacobian(q), fd_jacobian(chain, q), atol=1e-7,
                                       err_msg=f"{fig.name}.{chain.name}")


def test_prismatic_joint_moves_along_its_axis_without_rotating():
    chain = Chain.from_dh([[0.0, 0.0, 0.0, 0.0]], "P")
    np.testing.assert_allclose(chain.forward([0.25])[:3, 3], [0, 0, 0.25])
    np.testing.assert_allclose(chain.jacobian([0.1])[:, 0], [0, 0, 1, 0, 0, 0])


def test_pose_is_rz_ry_rx():
    T = pose([1, 2, 3], [0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])


@pytest.mark.parametrize("seed", range(5))
def test_forward_many_and_the_folded_chain_equal_forward(seed):
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, 9, kinds="RRPRRRPRR")
    q = rng.uniform(-1, 1, (6, 9))
    want = np.array([chain.forward(x) for x in q])
    np.testing.assert_allclose(chain.forward_many(q), want, atol=1e-12)
    varying = [1, 4, 6, 8]
    fixed = q[0]
    folded = chain.folded(fixed, varying)
    full = np.tile(fixed, (6, 1))
    full[:, varying] = q[:, varying]
    np.testing.assert_allclose(folded.forward_many(q[:, varying]), [chain.forward(x) for x in full], atol=1e-12)
    for varying in ([], [0], [8], [0, 1, 2, 3, 4, 5, 6, 7, 8]):          # none, the ends, all
        folded = chain.folded(fixed, varying)
        full = np.tile(fixed, (6, 1))
        full[:, varying] = q[:, varying]
        np.testing.assert_allclose(folded.forward_many(q[:, varying].reshape(6, len(varying))),
                                   [chain.forward(x) for x in full], atol=1e-12)
