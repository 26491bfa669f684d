"""ConnectorSolver: frame after frame equal to ik.solve_ik(restarts=0), on the PODA animal's spine along
an engine run's bend sequence and on random chains (prismatic joints, 6-joint arms, short chains)."""

import numpy as np
import pytest

from poda_hw import ConnectorSolver, load_figure
from poda_hw.compiled import pose_kernels
from poda_hw.compiled.backend import HAVE_NUMBA
from poda_hw.limb.ik import solve_ik, task_error
from poda_hw.limb.kinematics import Chain, pose

BACKENDS = ["numpy"] + (["numba"] if HAVE_NUMBA else [])
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not importable")
Q_ATOL = 1e-9


def reference(chain, q0, targets, centers=None, tol=1e-7, max_iter=8):
    """solve_ik frame by frame, each from the previous frame's answer: q (B, n), residual (B,), infos."""
    q, residual, infos, prev = [], [], [], q0
    for T in targets:
        prev, r, info = solve_ik(chain, T, prev, centers, None, tol, max_iter, restarts=0, return_info=True)
        q.append(prev)
        residual.append(r)
        infos.append(info)
    return np.array(q), np.array(residual), infos


def run_block(solver, q0, targets, **kw):
    q, r = np.full((len(targets), solver.n), np.nan), np.full(len(targets), np.nan)
    solver.track_block(q0, targets, q_out=q, residual_out=r, **kw)
    return q, r


@pytest.fixture(scope="module")
def poda():
    return load_figure("poda_quadruped")


@pytest.fixture(scope="module")
def spine_run(poda):
    """The spine's pose targets as the engine hands them over (bound gait along the slalom, 300 frames)."""
    import os

    from poda_hw.configs import __file__ as configs_init
    from poda_hw.locomotion.engine import Engine
    slalom = os.path.join(os.path.dirname(configs_init), "paths", "slalom.toml")
    seen = []
    original = ConnectorSolver.track_block

    def spy(self, q0, targets, *args, **kw):
        seen.append((np.array(q0), np.array(targets)))
        return original(self, q0, targets, *args, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(ConnectorSolver, "track_block", spy)
    try:
        engine = Engine(poda, gait="bound", path=slalom, kinematic=True)
        for _ in range(300):
            engine.step()
    finally:
        mp.undo()
    assert seen, "the engine did not solve its spine through ConnectorSolver.track_block"
    return seen[0][0], np.concatenate([t for _, t in seen])


@pytest.mark.parametrize("backend", BACKENDS)
def test_spine_along_an_engine_run_equals_solve_ik(poda, spine_run, backend):
    spine = next(c for c in poda.chains if c.name == "spine")
    q0, targets = spine_run
    ref_q, ref_r, infos = reference(spine, q0, targets)
    q, r = run_block(ConnectorSolver(spine, backend), q0, targets)
    np.testing.assert_allclose(q, ref_q, rtol=0, atol=Q_ATOL)
    np.testing.assert_allclose(r, ref_r, rtol=1e-6, atol=1e-13)
    assert np.ptp(q[:, 0]) > 0.01                       # the spine really bends along the slalom
    assert sum(i.iterations for i in infos) >= len(targets) // 2


def random_chain(rng, kinds, limited=True):
    n = len(kinds)
    rows = np.c_[rng.uniform(0.02, 0.15, n), rng.choice([0.0, np.pi / 2, -np.pi / 2], n) + rng.normal(0, 0.1, n),
                 rng.uniform(-0.04, 0.04, n), rng.uniform(-1, 1, n)]
    prism = np.array([k == "P" for k in kinds])
    lower = np.where(prism, -0.05, -1.5 if limited else -np.inf)
    upper = np.where(prism, 0.05, 1.5 if limited else np.inf)
    return Chain.from_dh(rows, kinds, pose(rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3)),
                         lower=lower, upper=upper, center=rng.uniform(-0.4, 0.4, n) * np.where(prism, 0.05, 1.0),
                         gain=rng.uniform(0, 0.6, n))


def pose_walk(chain, rng, B, spread):
    """q0 and B reachable pose targets: forward kinematics along a random walk inside the limits (by
    5 % of the range: a pose met on a limit locks and unlocks that joint from step to step, where
    rounding decides), with jumps every 10th frame."""
    lo = np.where(np.isfinite(chain.lower), chain.lower, -2.0)
    hi = np.where(np.isfinite(chain.upper), chain.upper, 2.0)
    lo, hi = lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo)
    q = rng.uniform(lo, hi) * 0.5
    q0, targets = q.copy(), []
    for j in range(B):
        q = np.clip(q + rng.normal(0, spread * (8 if j % 10 == 9 else 1), chain.n) * (hi - lo) / 3, lo, hi)
        targets.append(chain.forward(q))
    return q0, np.array(targets)


CHAINS = {"spine": None, "arm6": "RRRRRR", "arm6_prismatic": "RRPRRR", "seven": "RRPRRRR", "short4": "RRPR",
          "free6": "RRRRRR"}


def chain_named(name, poda):
    if name == "spine":
        return next(c for c in poda.chains if c.name == "spine")
    return random_chain(np.random.default_rng(sum(map(ord, name))), CHAINS[name], limited=name != "free6")


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", list(CHAINS))
def test_random_pose_sequences_equal_solve_ik(poda, name, backend):
    """Random reachable poses, small moves and jumps: converged frames, frames cut at max_iter, locked
    joints and damped steps — each frame as solve_ik, the stopping rule and residual included. (Walks
    that iterate close to a 6-joint arm's singularity, σ_min ~ 1e-5, amplify rounding past 1e-9 in
    either implementation; these seeds stay ≥ 1e-11 clear of them.)"""
    chain = chain_named(name, poda)
    rng = np.random.default_rng(11)
    q0, targets = pose_walk(chain, rng, 60, 0.02)
    centers = np.clip(chain.center + rng.normal(0, 0.1, chain.n), chain.lower, chain.upper)
    solver = ConnectorSolver(chain, backend)
    for kw in (dict(), dict(tol_m=1e-9, max_iter=20), dict(centers=centers, max_iter=3)):
        ref_q, ref_r, infos = reference(chain, q0, targets, kw.get("centers"), kw.get("tol_m", 1e-7),
                                        kw.get("max_iter", 8))
        q, r = run_block(solver, q0, targets, **kw)
        np.testing.assert_allclose(q, ref_q, rtol=0, atol=Q_ATOL)
        np.testing.assert_allclose(r, ref_r, rtol=1e-6, atol=1e-12)
        assert np.all(q >= chain.lower - 1e-12) and np.all(q <= chain.upper + 1e-12)
        if "max_iter" not in kw:
            assert np.any(r <= 1e-7)                   # converged frames
    assert any(i.iterations == 3 and i_r > 1e-7 for i, i_r in zip(infos, r))     # frames cut at max_iter


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", ["spine", "arm6_prismatic", "short4"])
def test_limits_lock_as_in_solve_ik_and_are_never_crossed(poda, name, backend):
    """Targets with joints at their limits, reached from the other side (large steps that cross the
    limits and lock joints), and poses beyond the limits that leave residuals."""
    chain = chain_named(name, poda)
    rng = np.random.default_rng(13)
    lo, hi = chain.lower, chain.upper
    q0 = lo + 0.1 * (hi - lo)
    qs = [np.where(rng.uniform(size=chain.n) < 0.5, hi, lo + rng.uniform(0, 1, chain.n) * (hi - lo)) for _ in range(6)]
    qs += [hi + 0.2 * (hi - lo), lo - 0.1 * (hi - lo)]          # out of reach within the limits
    targets = np.array([chain.forward(q) for q in qs])
    ref_q, ref_r, infos = reference(chain, q0, targets, max_iter=12)
    q, r = run_block(ConnectorSolver(chain, backend), q0, targets, max_iter=12)
    np.testing.assert_allclose(q, ref_q, rtol=0, atol=Q_ATOL)
    np.testing.assert_allclose(r, ref_r, rtol=1e-6, atol=1e-13)
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
    assert any(i.locked.any() for i in infos)
    assert r[-2] > 1e-3


@pytest.mark.parametrize("backend", BACKENDS)
def test_residual_is_the_norm_of_the_task_error(poda, backend):
    """m for the position part and rad for the rotation part; max_iter = 0 returns the clipped start."""
    chain = chain_named("arm6", poda)
    solver = ConnectorSolver(chain, backend)
    q0 = np.array([2.0, 0.1, -0.2, 0.3, -2.0, 0.5])             # two joints beyond ±1.5: clipped
    target = chain.forward(chain.clip(q0) + 0.3)
    q, r = solver.solve(q0, target, max_iter=0)
    np.testing.assert_array_equal(q, chain.clip(q0))
    assert r == pytest.approx(np.linalg.norm(task_error(chain, chain.clip(q0), target)), rel=1e-12)
    turned = chain.forward(chain.clip(q0)) @ pose(rpy=(0.0, 0.0, 0.25))
    shifted = chain.forward(chain.clip(q0)) @ pose(xyz=(0.0, 0.003, 0.0))
    assert solver.solve(q0, turned, max_iter=0)[1] == pytest.approx(0.25, rel=1e-12)
    assert solver.solve(q0, shifted, max_iter=0)[1] == pytest.approx(0.003, rel=1e-9)
    q, r = solver.solve(q0, target, tol_m=1e-10, max_iter=50)
    assert r == pytest.approx(np.linalg.norm(task_error(chain, q, target)), rel=1e-6, abs=1e-14)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("angle", [1e-9, 0.5, np.pi - 1e-4, np.pi - 1e-6, np.pi])
def test_rotation_error_branches_step_as_solve_ik(poda, backend, angle):
    """Rotation errors in each branch of rotation_log (tiny, generic, near π with either formula)."""
    chain = chain_named("free6", poda)
    solver = ConnectorSolver(chain, backend)
    q0 = np.array([0.2, -0.4, 0.7, 0.1, -0.3, 0.5])
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    target = chain.forward(q0)
    target[:3, :3] = (np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K) @ target[:3, :3]
    for max_iter in (1, 4):
        ref_q, ref_r = solve_ik(chain, target, q0, tol=1e-7, max_iter=max_iter, restarts=0)
        q, r = solver.solve(q0, target, max_iter=max_iter)
        np.testing.assert_allclose(q, ref_q, rtol=0, atol=Q_ATOL)
        assert r == pytest.approx(ref_r, rel=1e-6, abs=1e-13)


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_is_one_frame_of_track_block(poda, backend):
    chain = chain_named("seven", poda)
    solver = ConnectorSolver(chain, backend)
    q0, targets = pose_walk(chain, np.random.default_rng(3), 5, 0.05)
    q, r = run_block(solver, q0, targets)
    prev = q0
    for j in range(len(targets)):
        got, res = solver.solve(prev, targets[j])
        np.testing.assert_array_equal(got, q[j])
        assert res == r[j]
        prev = got


@needs_numba
def test_back_ends_agree(poda):
    chain = chain_named("spine", poda)
    q0, targets = pose_walk(chain, np.random.default_rng(5), 40, 0.03)
    a = run_block(ConnectorSolver(chain, "numba"), q0, targets)
    b = run_block(ConnectorSolver(chain, "numpy"), q0, targets)
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=Q_ATOL)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-6, atol=1e-13)


def test_bad_arguments_are_refused(poda):
    chain = chain_named("arm6", poda)
    solver = ConnectorSolver(chain, "numpy")
    q0, T = np.zeros(6), np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match="targets"):
        solver.track_block(q0, T[:, :3], q_out=np.zeros((3, 6)), residual_out=np.zeros(3))
    with pytest.raises(ValueError, match="q0"):
        solver.track_block(np.zeros(5), T, q_out=np.zeros((3, 6)), residual_out=np.zeros(3))
    with pytest.raises(ValueError, match="q_out"):
        solver.track_block(q0, T, q_out=np.zeros((6, 3)).T, residual_out=np.zeros(3))
    with pytest.raises(ValueError, match="residual_out"):
        solver.track_block(q0, T, q_out=np.zeros((3, 6)), residual_out=np.zeros(2))
    with pytest.raises(ValueError, match="backend"):
        ConnectorSolver(chain, "fortran")
    assert pose_kernels.ConnectorSolver is ConnectorSolver
