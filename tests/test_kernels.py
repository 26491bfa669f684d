"""Kernels: both back ends agree, and agree with kinematics.Chain and ik.ik_step leg by leg."""

import os
import subprocess
import sys

import numpy as np
import pytest

from poda_hw import LegSolver
from poda_hw.compiled.backend import HAVE_NUMBA
from poda_hw.figure.loader import load_figure
from poda_hw.figure.model import Figure, Section
from poda_hw.limb.ik import DAMPING_EPS, ik_step
from poda_hw.limb.kinematics import Chain, pose

SHIPPED = ["servo_quadruped", "hexapod", "insect14", "biped", "poda_quadruped"]
BACKENDS = ["numpy"] + (["numba"] if HAVE_NUMBA else [])
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not importable")


def mixed_figure():
    """Legs of 2, 3, 5 and 9 joints, prismatic joints among them, a non-leg chain between legs."""
    rng = np.random.default_rng(7)
    chains = []
    for name, kinds in (("a", "RP"), ("b", "RRR"), ("neck", "RR"), ("c", "RPRRR"), ("d", "R" * 9)):
        n = len(kinds)
        rows = np.c_[rng.uniform(0.03, 0.15, n), rng.choice([0.0, np.pi / 2, -np.pi / 2], n),
                     rng.uniform(-0.03, 0.03, n), rng.uniform(-1, 1, n)]
        lower = np.where(np.array(list(kinds)) == "P", -0.05, -1.2)
        upper = np.where(np.array(list(kinds)) == "P", 0.05, 1.2)
        chains.append(Chain.from_dh(rows, kinds, pose(rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3)),
                                    name=name, lower=lower, upper=upper, center=rng.uniform(-0.3, 0.3, n),
                                    gain=rng.uniform(0, 1, n),
                                    reference_in_parent=None if name == "neck" else np.zeros(3)))
    return Figure("mixed", [Section("body", 1.0, np.ones(3))], chains)


FIGURES = {name: None for name in SHIPPED + ["mixed"]}


def figure(name):
    if FIGURES[name] is None:
        FIGURES[name] = mixed_figure() if name == "mixed" else load_figure(name)
    return FIGURES[name]


def random_case(fig, rng, spread=0.4, reach=0.05):
    """q within limits around the standing pose, targets near the feet, centres and gains."""
    lo, hi = np.maximum(fig.lower, -3.0), np.minimum(fig.upper, 3.0)
    q = np.clip(fig.reference_q + rng.normal(0, spread, fig.n_joints), lo, hi)
    feet = np.array([c.position(fig.q_of(q, c.name)) for c in fig.legs])
    targets = feet + rng.normal(0, reach, feet.shape)
    return q, targets, rng.uniform(lo, hi), rng.uniform(0, 1, fig.n_joints)


def reference_step(fig, q, targets, centers, gains, factor):
    """ik.ik_step leg by leg: the joint vector after one step, each leg's residual and locked joints."""
    out, residual, locked = q.copy(), np.zeros(len(fig.legs)), []
    for i, c in enumerate(fig.legs):
        sl = fig.slices[c.name]
        dx = targets[i] - c.position(q[sl])
        f = factor[i] if np.ndim(factor) else factor
        dq, info = ik_step(c, q[sl], dx, centers[sl], gains[sl], damping_factor=f, return_info=True)
        out[sl] = q[sl] + dq
        residual[i] = np.linalg.norm(dx)
        locked.append(info.locked)
    return out, residual, locked


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", SHIPPED + ["mixed"])
@pytest.mark.slow
def test_feet_and_jacobians_equal_the_chains(name, backend):
    fig = figure(name)
    solver = LegSolver(fig, backend)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = random_case(fig, rng)[0]
        feet, J = solver.feet(q), solver.jacobians(q)
        for i, c in enumerate(fig.legs):
            qc = fig.q_of(q, c.name)
            np.testing.assert_allclose(feet[i], c.position(qc), rtol=0, atol=1e-14)
            np.testing.assert_allclose(J[i, :, :c.n], c.jacobian(qc)[:3], rtol=0, atol=1e-14)
            assert not J[i, :, c.n:].any()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", SHIPPED + ["mixed"])
@pytest.mark.slow
def test_step_equals_ik_step_leg_by_leg(name, backend):
    """Random poses and targets (some far out of reach), centres and gains; damping factors from 0.2 to 1;
    the cases include locked joints and damped (near-singular) steps, which the test checks it saw."""
    fig = figure(name)
    solver = LegSolver(fig, backend)
    rng = np.random.default_rng(2)
    out, residual = np.empty(fig.n_joints), np.empty(len(fig.legs))
    locked = np.empty((len(fig.legs), solver.n_max), dtype=bool)
    seen_locked = seen_damped = 0
    for trial in range(30):
        q, targets, centers, gains = random_case(fig, rng, reach=0.3 if trial % 3 == 0 else 0.03)
        factor = rng.uniform(0.2, 1.0, len(fig.legs)) if trial % 2 else 1.0
        solver.step(q, targets, centers, gains, factor, out=out, residual_out=residual, locked_out=locked)
        ref, ref_residual, ref_locked = reference_step(fig, q, targets, centers, gains, factor)
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(residual, ref_residual, rtol=0, atol=1e-14)
        for i, c in enumerate(fig.legs):
            np.testing.assert_array_equal(locked[i, :c.n], ref_locked[i])
            seen_locked += ref_locked[i].any()
            sigma = np.linalg.svd(c.jacobian(fig.q_of(q, c.name))[:3], compute_uv=False)[-1]
            seen_damped += sigma < DAMPING_EPS * c.reach()
    assert seen_locked > 0
    assert np.all(out >= fig.lower - 1e-12) and np.all(out <= fig.upper + 1e-12)   # q + (clip − q): an ulp
    if name in ("servo_quadruped", "mixed"):
        assert seen_damped > 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_stretched_legs_get_damped_steps_like_ik_step(backend):
    """Every leg of the PODA animal stretched straight down and asked to go further: σ < ε everywhere."""
    fig = figure("poda_quadruped")
    solver = LegSolver(fig, backend)
    q = np.clip(np.zeros(fig.n_joints), fig.lower, fig.upper)
    feet = solver.feet(q)
    for scale in (1.0, 1.5):
        targets = feet * scale
        for factor in (1.0, 0.3):
            ref = reference_step(fig, q, targets, fig.center, fig.gain, factor)[0]
            np.testing.assert_allclose(solver.step(q, targets, damping_factor=factor), ref, rtol=0, atol=1e-10)


@pytest.mark.parametrize("backend", BACKENDS)
def test_other_chains_pass_through_and_defaults_are_the_figures(backend):
    fig = figure("mixed")
    solver = LegSolver(fig, backend)
    q, targets, _, _ = random_case(fig, np.random.default_rng(3))
    out = solver.step(q, targets)
    np.testing.assert_array_equal(fig.q_of(out, "neck"), fig.q_of(q, "neck"))
    np.testing.assert_allclose(out, reference_step(fig, q, targets, fig.center, fig.gain, 1.0)[0], atol=1e-10)


def engine_loop(fig, q, targets, centers, gains, steps=4, tol=1e-7, fade_of_reach=0.01):
    """The per-frame IK loop of engine.Engine.step, leg by leg with ik_step."""
    out, residual, locked, errors = q.copy(), np.zeros(len(fig.legs)), [], []
    for i, c in enumerate(fig.legs):
        sl = fig.slices[c.name]
        qc, lk = q[sl].copy(), np.zeros(c.n, dtype=bool)
        for it in range(steps + 1):
            err = targets[i] - c.position(qc)
            if it == steps or np.linalg.norm(err) <= tol:
                break
            fade = min(1.0, float(np.linalg.norm(err)) / (fade_of_reach * c.reach()))
            dq, info = ik_step(c, qc, err, centers[sl], gains[sl] if it == 0 else np.zeros(c.n),
                               damping_factor=fade, return_info=True)
            qc = qc + dq
            lk = info.locked if it == 0 else lk
        out[sl], residual[i] = qc, np.linalg.norm(err)
        locked.append(lk)
        errors.append(err)
    return out, residual, locked, errors


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", ["servo_quadruped", "biped", "poda_quadruped", "mixed"])
def test_track_equals_the_engines_per_frame_loop(name, backend):
    fig = figure(name)
    solver = LegSolver(fig, backend)
    rng = np.random.default_rng(4)
    residual = np.empty(len(fig.legs))
    locked = np.empty((len(fig.legs), solver.n_max), dtype=bool)
    for trial in range(10):
        q, targets, centers, gains = random_case(fig, rng, reach=0.002 if trial % 2 else 0.05)
        feet = np.empty((len(fig.legs), 3))
        out = solver.track(q, targets, centers, gains, residual_out=residual, locked_out=locked, feet_out=feet)
        ref, ref_residual, ref_locked, ref_err = engine_loop(fig, q, targets, centers, gains)
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(residual, ref_residual, rtol=1e-8, atol=1e-13)
        np.testing.assert_allclose(feet, targets - np.array(ref_err), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(feet, solver.feet(out))            # the feet at the returned q
        for i, c in enumerate(fig.legs):
            np.testing.assert_array_equal(locked[i, :c.n], ref_locked[i])


@needs_numba
@pytest.mark.parametrize("name", SHIPPED + ["mixed"])
def test_numba_and_numpy_back_ends_agree(name):
    fig = figure(name)
    fast, plain = LegSolver(fig, "numba"), LegSolver(fig, "numpy")
    rng = np.random.default_rng(5)
    for trial in range(20):
        q, targets, centers, gains = random_case(fig, rng, reach=0.3 if trial % 4 == 0 else 0.02)
        np.testing.assert_allclose(fast.feet(q), plain.feet(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(fast.jacobians(q), plain.jacobians(q), rtol=0, atol=1e-15)
        factor = rng.uniform(0.2, 1.0, len(fig.legs))
        np.testing.assert_allclose(fast.step(q, targets, centers, gains, factor),
                                   plain.step(q, targets, centers, gains, factor), rtol=0, atol=1e-12)
        # track chains four steps whose damping fades to ~0 with the error: rounding grows with the
        # conditioning of those nearly undamped solves
        np.testing.assert_allclose(fast.track(q, targets, centers, gains),
                                   plain.track(q, targets, centers, gains), rtol=0, atol=1e-10)


ALLOCATIONS = """
import numba
import numpy as np
from numba.core.runtime import rtsys
from poda_hw import LegSolver, load_figure
from poda_hw.compiled import leg_kernels as K
fig = load_figure("poda_quadruped")
s = LegSolver(fig, "numba")
q = fig.reference_q.copy()
targets, out, jac = s.feet(q) + 0.01, np.empty(fig.n_joints), np.empty((4, 3, s.n_max))

@numba.njit
def frames(k, q, targets, cen, gain, fac, jidx, jt, lt, base, out, res, lk, feet, wn, wm, wb, jac):
    for _ in range(k):
        K.nb_track(q, targets, cen, gain, fac, 1, -1.0, 0.0, jidx, jt, lt, base, out, res, lk, feet, wn, wm, wb)
        K.nb_track(q, targets, cen, gain, fac, 4, 1e-7, 0.01, jidx, jt, lt, base, out, res, lk, feet, wn, wm, wb)
        K.nb_jacobians(q, jidx, jt, base, jac, wn, wm)

args = (q, targets, s.center, s.gain, s._factors, s.joint_index, s._jt, s._lt, s.base, out, s._residual,
        s._locked, s._feet, s._wn, s._wm, s._wb, jac)
frames(1, *args)
before = rtsys.get_allocation_stats().alloc
frames(100, *args)
print(rtsys.get_allocation_stats().alloc - before - len(args))
"""


@needs_numba
@pytest.mark.slow
def test_the_compiled_kernels_allocate_nothing():
    """100 steps, tracks and Jacobians inside one compiled call: no allocation but the unboxing of the
    call's own array arguments (one each, numba's calling convention)."""
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    done = subprocess.run([sys.executable, "-c", ALLOCATIONS], env=env, capture_output=True, text=True, check=True)
    assert done.stdout.split()[-1] == "0"


def test_bad_shapes_are_refused():
    fig = figure("servo_quadruped")
    solver = LegSolver(fig, "numpy")
    q = fig.reference_q
    with pytest.raises(ValueError, match="targets"):
        solver.step(q, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="q must"):
        solver.step(q[:-1], np.zeros((4, 3)))
    with pytest.raises(ValueError, match="out"):
        solver.step(q, np.zeros((4, 3)), out=np.zeros(fig.n_joints, dtype=np.float32))
    with pytest.raises(ValueError, match="backend"):
        LegSolver(fig, "fortran")


def block_case(fig, solver, rng, B, drift_m=0.003):
    """B frames of targets drifting from the feet by drift_m a frame, per-frame centres and gains."""
    q0 = random_case(fig, rng, spread=0.2)[0]
    targets = solver.feet(q0) + np.cumsum(rng.normal(0, drift_m, (B, len(fig.legs), 3)), axis=0)
    lo, hi = np.maximum(fig.lower, -3.0), np.minimum(fig.upper, 3.0)
    centers = fig.center + 0.1 * rng.uniform(-1, 1, (B, fig.n_joints))
    centers = np.clip(centers, lo, hi)
    gains = rng.uniform(0, 1, (B, fig.n_joints))
    return q0, targets, centers, gains


def block_outputs(fig, solver, B):
    L = len(fig.legs)
    return dict(q_out=np.full((B, fig.n_joints), np.nan), residual_out=np.full((B, L), np.nan),
                locked_out=np.ones((B, L, solver.n_max), dtype=bool), feet_out=np.full((B, L, 3), np.nan))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", ["poda_quadruped", "insect14", "mixed"])
def test_track_block_equals_chained_tracks(name, backend):
    """A block of B frames equals B `track` calls, each from the previous frame's joints, to 1e-12;
    joints outside the legs keep q0; options (steps, tolerance, fade) reach every frame."""
    fig = figure(name)
    solver = LegSolver(fig, backend)
    rng = np.random.default_rng(8)
    L = len(fig.legs)
    for B, opts in ((1, {}), (17, {}), (12, dict(steps=2, tol_m=1e-5, fade_of_reach=0.05))):
        q0, targets, centers, gains = block_case(fig, solver, rng, B, drift_m=0.01 if B == 12 else 0.003)
        got = block_outputs(fig, solver, B)
        assert solver.track_block(q0, targets, centers, gains, **opts, **got) is None
        q = q0
        for j in range(B):
            residual, locked, feet = np.empty(L), np.empty((L, solver.n_max), dtype=bool), np.empty((L, 3))
            q = solver.track(q, targets[j], centers[j], gains[j], **opts, residual_out=residual,
                             locked_out=locked, feet_out=feet)
            np.testing.assert_allclose(got["q_out"][j], q, rtol=0, atol=1e-12)
            np.testing.assert_allclose(got["residual_out"][j], residual, rtol=0, atol=1e-12)
            np.testing.assert_allclose(got["feet_out"][j], feet, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(got["locked_out"][j], locked)
        legs = np.zeros(fig.n_joints, dtype=bool)
        legs[solver.joint_index[solver.joint_index >= 0]] = True
        np.testing.assert_array_equal(got["q_out"][:, ~legs], np.broadcast_to(q0[~legs], (B, (~legs).sum())))


@needs_numba
def test_track_block_back_ends_agree():
    fig = figure("poda_quadruped")
    fast, plain = LegSolver(fig, "numba"), LegSolver(fig, "numpy")
    q0, targets, centers, gains = block_case(fig, fast, np.random.default_rng(9), 40)
    a, b = block_outputs(fig, fast, 40), block_outputs(fig, fast, 40)
    fast.track_block(q0, targets, centers, gains, **a)
    plain.track_block(q0, targets, centers, gains, **b)
    for key in ("q_out", "residual_out", "feet_out"):
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a["locked_out"], b["locked_out"])


def test_track_block_refuses_bad_shapes():
    fig = figure("servo_quadruped")
    solver = LegSolver(fig, "numpy")
    B, q0 = 3, fig.reference_q
    targets, cg = np.zeros((B, 4, 3)), np.zeros((B, fig.n_joints))
    with pytest.raises(ValueError, match="centers"):
        solver.track_block(q0, targets, cg[:2], cg, **block_outputs(fig, solver, B))
    with pytest.raises(ValueError, match="feet_out"):
        solver.track_block(q0, targets, cg, cg, **dict(block_outputs(fig, solver, B), feet_out=np.zeros((B, 4, 2))))
    with pytest.raises(ValueError, match="q_out must be C-contiguous"):
        solver.track_block(q0, targets, cg, cg, **dict(block_outputs(fig, solver, B),
                                                       q_out=np.zeros((fig.n_joints, B)).T))
