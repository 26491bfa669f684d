"""`solve_ik`'s descent (`ik._descend`) for foot-position targets, compiled, many problems in one call:
the searches the engine runs before a walk (`locomotion.reach`: how far each leg reaches; `locomotion.plan`:
are a plan's stroke ends and step tops reachable), which ran `solve_ik` one target at a time.

A problem is (leg index, target (3,) in the leg's section frame, start q (n_max,) in the leg's own joint
order). Its descent, step for step `ik._descend` with the chain's centre angles and gains: the start
clipped to the joint limits (as `solve_ik` does), then up to max_iter steps of eq. 6 (`eq6_kernel.ik_step`,
the task step e shrunk to at most `ik.MAX_STEP` of the reach, the damping factor min(1, |e| / max step)),
stopping below tol or after 15 steps in a row without a 0.1 % gain. The two back ends:
- "numba": `nb_descend`, one compiled call for all problems, on the `LegSolver`'s packed tables;
- "numpy": `ik._descend` per problem (the reference the kernel follows), when numba is absent or
  PODA_HW_NO_NUMBA=1.
They agree to rounding (~1e-15 relative per step); the searches compare residuals with thresholds far
from it, so their answers are the same (tests/test_descent_kernels.py).
"""

from __future__ import annotations

import numpy as np

from ..limb.ik import MAX_STEP, _descend
from .backend import jit
from .chain_kernels import forward, jacobian
from .eq6_kernel import ik_step
from .leg_kernels import LegSolver

#: the stall rule of `ik._descend`: this many steps in a row without beating the best by STALL_GAIN
STALL_STEPS, STALL_GAIN = 15, 0.999


@jit(inline=True)
def _foot_error(n, target, p, err):
    """err (3,) = target − p[n]; returns |err|."""
    e2 = 0.0
    for m in range(3):
        err[m] = target[m] - p[n, m]
        e2 += err[m] * err[m]
    return np.sqrt(e2)


@jit
def nb_descend(legs, targets, q, tol, max_iter, jt, lt, base, cen, gain, residual, wn, wm, wb):
    """For each problem i: leg legs[i] from q[i] (n_max,) toward targets[i] (3,); q[i] is overwritten with
    the joints reached, residual[i] with |target − foot| there. cen, gain (L, n_max) per leg; jt, lt, base
    the LegSolver's tables; workspaces wn (12, ≥ max(n_max, 3)), wm (6, ≥ max(n_max + 1, 4), 3), wb (n_max,)."""
    ql, dq, dql, zf, x, y, err, dx, v = wn[0], wn[1], wn[2], wn[3], wn[4], wn[5], wn[6], wn[7], wn[8]
    z, p, J, G, W, Lw = wm[0], wm[1], wm[2], wm[3], wm[4], wm[5]
    for i in range(legs.shape[0]):
        leg = legs[i]
        n, scale = int(lt[leg, 2]), lt[leg, 0]
        max_step = MAX_STEP * scale
        for k in range(n):
            ql[k] = min(max(q[i, k], jt[leg, k, 5]), jt[leg, k, 6])
        forward(n, ql, jt[leg], base[leg], z, p)
        e = _foot_error(n, targets[i], p, err)
        best = np.inf
        stalled = it = 0
        while it < max_iter and e > tol:
            it += 1
            shrink = min(1.0, max_step / max(e, 1e-300))
            factor = min(1.0, e / max_step)
            for m in range(3):
                dx[m] = err[m] * shrink
            jacobian(n, jt[leg], z, p, J)
            ik_step(n, 3, jt[leg], J, ql, dx, cen[leg], gain[leg], True, scale, factor, dq, wb, dql, zf, v,
                    x, y, G, W, Lw)
            for k in range(n):
                ql[k] = ql[k] + dq[k]
            forward(n, ql, jt[leg], base[leg], z, p)
            e = _foot_error(n, targets[i], p, err)
            stalled = stalled + 1 if e > STALL_GAIN * best else 0
            best = min(best, e)
            if stalled >= STALL_STEPS:
                break
        for k in range(n):
            q[i, k] = ql[k]
        residual[i] = e


class LegDescent:
    """`ik._descend` for many (leg, target, start) problems of `solver`'s figure in one call
    (`descend`), on the solver's back end and tables."""

    def __init__(self, solver: LegSolver):
        self.solver = s = solver
        legs = s.figure.legs
        self.chains = legs
        L, N = s.n_legs, s.n_max
        self.center = np.zeros((L, N))
        self.gain = np.zeros((L, N))
        for leg, c in enumerate(legs):
            self.center[leg, :c.n], self.gain[leg, :c.n] = c.center, c.gain
        self._wn = np.zeros((12, max(N, 3)))
        self._wm = np.zeros((6, max(N + 1, 4), 3))
        self._wb = np.zeros(N, dtype=np.bool_)

    def descend(self, legs, targets, q0, tol: float, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
        """legs (P,) leg indices, targets (P, 3) in each leg's section frame, q0 (P, n_max) starts (each
        leg's first n joints). Returns q (P, n_max) the joints reached (zero past a leg's joints) and
        residual (P,) the foot's distance from its target there (m), as `ik._descend` each."""
        legs = np.ascontiguousarray(legs, dtype=np.int64)
        targets = np.ascontiguousarray(targets, dtype=np.float64).reshape(len(legs), 3)
        q = np.array(q0, dtype=np.float64, order="C").reshape(len(legs), self.solver.n_max)
        residual = np.empty(len(legs))
        s = self.solver
        if s.backend == "numba":
            nb_descend(legs, targets, q, float(tol), int(max_iter), s._jt, s._lt, s.base, self.center,
                       self.gain, residual, self._wn, self._wm, self._wb)
            return q, residual
        for i, leg in enumerate(legs):
            c = self.chains[leg]
            qi, residual[i], _ = _descend(c, targets[i], c.clip(q[i, :c.n]), None, None, tol, max_iter)
            q[i, :c.n] = qi
        return q, residual

    def solve(self, legs, targets, q0, tol: float = 1e-6, max_iter: int = 100, restarts: int = 8) -> np.ndarray:
        """The residuals (P,) `ik.solve_ik` reaches for each problem (as `descend`): the descent from q0,
        and where it stalls above tol up to `restarts` more from solve_ik's seeds, the best kept."""
        q0 = np.array(q0, dtype=np.float64, order="C").reshape(len(legs), self.solver.n_max)
        _, residual = self.descend(legs, targets, q0, tol, max_iter)
        for i in np.flatnonzero(residual > tol) if restarts > 0 else ():
            c = self.chains[legs[i]]
            start = c.clip(q0[i, :c.n])
            rng = np.random.default_rng(0)
            lo = np.where(np.isfinite(c.lower), c.lower, start - np.pi)
            hi = np.where(np.isfinite(c.upper), c.upper, start + np.pi)
            seeds = np.zeros((restarts, self.solver.n_max))
            for r in range(restarts):
                seeds[r, :c.n] = rng.uniform(lo, hi)
            _, trials = self.descend(np.full(restarts, legs[i]), np.repeat(np.reshape(targets[i], (1, 3)),
                                                                           restarts, axis=0), seeds, tol, max_iter)
            for r in trials:
                residual[i] = min(residual[i], r)
                if residual[i] <= tol:
                    break
        return residual
