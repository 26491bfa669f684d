"""The batched descent (compiled.descent_kernels) gives solve_ik's answers, and the reach searches and the
plan's checks built on it give the answers of solve_ik one target at a time, on both back ends."""

import numpy as np
import pytest

from poda_hw import LegSolver, load_figure
from poda_hw.compiled.backend import HAVE_NUMBA
from poda_hw.compiled.descent_kernels import LegDescent
from poda_hw.errors import UnreachableError
from poda_hw.limb.ik import solve_ik
from poda_hw.locomotion import reach as reach_module
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.reach import LegReach

SHIPPED = ["servo_quadruped", "hexapod", "insect14", "biped", "poda_quadruped"]
BACKENDS = ["numpy"] + (["numba"] if HAVE_NUMBA else [])
_FIGURES: dict = {}


def figure(name):
    if name not in _FIGURES:
        _FIGURES[name] = load_figure(name)
    return _FIGURES[name]


def along_one_at_a_time(fig, c, direction, start=(0.0, 0.0, 0.0), step_m=0.002):
    """The continuation as it ran before the batched search: solve_ik per stride."""
    d = np.asarray(direction, dtype=float)
    origin = c.reference_in_parent + np.asarray(start, dtype=float)
    q, residual = solve_ik(c, origin, fig.q_of(fig.reference_q, c.name), tol=1e-7, max_iter=60, restarts=0)
    if residual > 1e-5:
        return 0.0
    t, stride = 0.0, 8 * step_m
    while t < c.reach() and stride >= step_m:
        q_next, residual = solve_ik(c, origin + (t + stride) * d, q, tol=1e-7, max_iter=30, restarts=0)
        if residual > 1e-5:
            stride /= 2
            continue
        t, q = t + stride, q_next
    return t


def problems(fig, rng, n=12):
    """Random (legs, targets, starts): targets around the reference feet, some far out of reach."""
    solver = LegSolver(fig, "numpy")
    legs = rng.integers(0, len(fig.legs), n)
    targets = np.array([fig.legs[i].reference_in_parent for i in legs]) + rng.normal(0, 0.04, (n, 3))
    targets[::5] *= 5.0
    q0 = np.zeros((n, solver.n_max))
    for k, i in enumerate(legs):
        c = fig.legs[i]
        q0[k, :c.n] = fig.q_of(fig.reference_q, c.name) + rng.normal(0, 0.2, c.n)
    return legs, targets, q0


def close(r):
    """How near two residuals r (m) of the same problem are: to 1e-9 m where the descent converges; where
    it stalls (far out of reach, a flat residual) rounding moves the step it stops at, so to 1e-5 of r."""
    return 1e-9 + (1e-5 if r > 1e-3 else 1e-9) * r


@pytest.mark.parametrize("name,backend", [("servo_quadruped", "numpy")]
                         + [(name, "numba") for name in SHIPPED if HAVE_NUMBA])
def test_descend_and_solve_give_solve_ik_answers(name, backend):
    fig = figure(name)
    legs, targets, q0 = problems(fig, np.random.default_rng(3))
    search = LegDescent(LegSolver(fig, backend))
    q, residual = search.descend(legs, targets, q0, 1e-7, 60)
    _, solved = search.solve(legs, targets, q0)
    for k, i in enumerate(legs):
        c = fig.legs[i]
        q_ref, r_ref = solve_ik(c, targets[k], q0[k, :c.n], tol=1e-7, max_iter=60, restarts=0)
        assert abs(residual[k] - r_ref) <= close(r_ref)
        if r_ref < 1e-3:                       # converged: the same joints (a failed descent may wander)
            np.testing.assert_allclose(q[k, :c.n], q_ref, atol=1e-7)
        assert np.all(q[k, c.n:] == q0[k, c.n:])
        _, r_solve = solve_ik(c, targets[k], q0[k, :c.n])
        assert abs(solved[k] - r_solve) <= close(r_solve)


@pytest.mark.parametrize("backend", BACKENDS)
def test_follow_is_solve_ik_along_each_path_from_the_sample_before(backend):
    """`follow`: each problem's targets in turn, each descent from the joints the one before reached — a
    posture's move (locomotion.posture) — as solve_ik without restarts sample by sample."""
    fig = figure("insect14")
    rng = np.random.default_rng(5)
    legs, targets, q0 = problems(fig, rng, n=6)
    paths = targets[:, None] + np.cumsum(rng.normal(0, 0.01, (6, 5, 3)), axis=1)    # (P, S, 3) random walks
    q, residual = LegDescent(LegSolver(fig, backend)).follow(legs, paths, q0, 1e-8, 50)
    assert q.shape == (6, 5, q0.shape[1]) and residual.shape == (6, 5)
    for k, i in enumerate(legs):
        c = fig.legs[i]
        q_ref = q0[k, :c.n]
        for j in range(5):
            q_ref, r_ref = solve_ik(c, paths[k, j], q_ref, tol=1e-8, max_iter=50, restarts=0)
            assert abs(residual[k, j] - r_ref) <= close(r_ref)
            if r_ref < 1e-3:
                np.testing.assert_allclose(q[k, j, :c.n], q_ref, atol=1e-7)
            q_ref = q[k, j, :c.n]          # the next sample from where this one ended, on both sides
            assert np.all(q[k, j, c.n:] == 0.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_along_many_equals_the_one_at_a_time_continuation(backend):
    fig = figure("servo_quadruped")
    reach = LegReach(fig, LegSolver(fig, backend))
    cases = [(c, d, s) for c in fig.legs for d, s in (([1, 0, 0], [0, 0, -0.01]), ([-1, 0, 0], [0, 0, 0]),
                                                      ([0, 0, 1], [0, 0, 0]), ([0, 1, 0], [0, 0, 5.0]))]
    got = reach.along_many([c for c, _, _ in cases], [d for _, d, _ in cases], [s for _, _, s in cases])
    want = [along_one_at_a_time(fig, c, d, s) for c, d, s in cases]
    assert got.tolist() == want
    assert got[3] == 0.0                       # a start 5 m up: out of reach
    assert reach.along(*cases[0][:2], cases[0][2]) == want[0]


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not importable")
@pytest.mark.parametrize("name", SHIPPED)
def test_the_reach_searches_agree_on_both_back_ends(name):
    """Every figure's default stroke and step-height searches (what Engine set-up runs): equal answers."""
    fig = figure(name)
    out = []
    for backend in ("numpy", "numba"):
        reach = LegReach(fig, LegSolver(fig, backend))
        out.append((reach.stroke(np.zeros(len(fig.sections)), 0.5), reach.stroke(np.full(len(fig.sections), 0.01), 0.0),
                    reach.along_many(fig.legs, [[0, 0, 1]] * len(fig.legs), [[0, 0, 0]] * len(fig.legs)).tolist()))
    assert out[0] == out[1]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_plan_out_of_reach_is_refused_naming_the_leg_and_end(backend):
    fig = figure("servo_quadruped")
    eng = Engine(fig)
    reach = LegReach(fig, LegSolver(fig, backend))
    lo, hi = eng.body.vertical_range(0.0, eng.gait.period_s)
    eng.plan.check(reach, lo, hi)                                  # the engine's own plan passes
    long = eng.plan.with_(gait=eng.plan.gait.with_(stroke_m=1.0))
    with pytest.raises(UnreachableError, match=rf"leg {fig.legs[0].name}: the rear end of the stroke .* out of reach"):
        long.check(reach, lo, hi)


def test_the_searches_are_kept_by_problem_and_a_changed_leg_searches_again():
    fig = figure("servo_quadruped")
    rise = np.zeros(len(fig.sections))
    reach_module._ALONG.clear()
    first = LegReach(fig).stroke(rise, 0.5)
    kept = len(reach_module._ALONG)
    assert kept == 2 * len(fig.legs)
    assert LegReach(fig).stroke(rise, 0.5) == first and len(reach_module._ALONG) == kept   # from the cache
    changed = load_figure("servo_quadruped")
    changed.legs[0].upper[1] -= 0.3
    LegReach(changed).stroke(rise, 0.5)
    assert len(reach_module._ALONG) == kept + 2                  # the changed leg's two searches, only
    reach_module._ALONG.clear()
    assert LegReach(fig).stroke(rise, 0.5) == first
