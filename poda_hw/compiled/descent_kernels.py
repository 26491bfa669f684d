"""`solve_ik`'s descent (`ik._descend`) for foot-position targets, compiled, many problems in one call:
the searches the engine runs before a walk (`locomotion.reach`: how far each leg reaches; `locomotion.plan`:
are a plan's stroke ends and step tops reachable), which ran `solve_ik` one target at a time.

A problem is (leg index, target (3,) in the leg's section frame, start q (n_max,) in the leg's own joint
order). Its descent, step for step `ik._descend` with the chain's centre angles and gains: the start
clipped to the joint limits (as `solve_ik` does), then up to max_iter steps of eq. 6 (`eq6_kernel.ik_step`,
the task step e shrunk to at most `ik.MAX_STEP` of the reach, the damping factor min(1, |e| / max step)),
stopping below tol or after 15 steps in a row without a 0.1 % gain. The two back ends:
- "numba": `nb_descend`, one compiled call for all problems, on the `LegSolver`'s packed tables,
  `nb_along`, the reach search's continuation (strides of descents along a direction) for all problems, and
  `nb_follow`, a descent for each of a path's targets from the one before (a posture's move:
  `locomotion.posture`) for all problems;
- "numpy": `ik._descend` per problem (the reference the kernel follows), the continuations side by side
  (a batch of descents a stride), when numba is absent or PODA_HW_NO_NUMBA=1.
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
from .sharing import SharesTables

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
def _descend_one(leg, target, q_in, q_out, tol, max_iter, jt, lt, base, cen, gain, wn, wm, wb):
    """One problem: leg `leg` from q_in (≥ n,) toward target (3,); writes the joints reached to q_out (may
    be q_in) and returns |target − foot| there. Tables and workspaces as `nb_descend`'s. Not inlined, and
    one call site of each inlined kernel: the compile stays short (a cold start compiles it)."""
    ql, dq, dql, zf, x, y, err, dx, v = wn[0], wn[1], wn[2], wn[3], wn[4], wn[5], wn[6], wn[7], wn[8]
    z, p, J, G, W, Lw = wm[0], wm[1], wm[2], wm[3], wm[4], wm[5]
    n, scale = int(lt[leg, 2]), lt[leg, 0]
    max_step = MAX_STEP * scale
    for k in range(n):
        ql[k] = min(max(q_in[k], jt[leg, k, 5]), jt[leg, k, 6])
    best = np.inf
    stalled = it = 0
    while True:
        forward(n, ql, jt[leg], base[leg], z, p)
        e = _foot_error(n, target, p, err)
        if it > 0:
            stalled = stalled + 1 if e > STALL_GAIN * best else 0
            best = min(best, e)
            if stalled >= STALL_STEPS:
                break
        if not (it < max_iter and e > tol):
            break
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
    for k in range(n):
        q_out[k] = ql[k]
    return e


@jit
def nb_descend(legs, targets, q, tol, max_iter, jt, lt, base, cen, gain, residual, wn, wm, wb):
    """For each problem i: leg legs[i] from q[i] (n_max,) toward targets[i] (3,); q[i] is overwritten with
    the joints reached, residual[i] with |target − foot| there. cen, gain (L, n_max) per leg; jt, lt, base
    the LegSolver's tables; workspaces wn (12, ≥ max(n_max, 3)), wm (6, ≥ max(n_max + 1, 4), 3), wb (n_max,)."""
    for i in range(legs.shape[0]):
        residual[i] = _descend_one(legs[i], targets[i], q[i], q[i], tol, max_iter, jt, lt, base, cen, gain, wn, wm, wb)


@jit
def nb_follow(legs, targets, q, tol, max_iter, jt, lt, base, cen, gain, q_out, residual, wn, wm, wb):
    """For each problem i, leg legs[i] along targets[i] (S, 3): the descent toward targets[i, j] starts where
    the one toward targets[i, j − 1] ended (q[i] (n_max,) for j = 0); q_out[i, j] (n_max,) the joints it
    reached, residual[i, j] |target − foot| there; q[i] is left at the last."""
    for i in range(legs.shape[0]):
        for j in range(targets.shape[1]):
            residual[i, j] = _descend_one(legs[i], targets[i, j], q[i], q[i], tol, max_iter, jt, lt, base, cen,
                                          gain, wn, wm, wb)
            for k in range(q.shape[1]):
                q_out[i, j, k] = q[i, k]


@jit
def nb_along(legs, origins, directions, q, reach, step, tol, first_iter, stride_iter, reached, t_out,
             jt, lt, base, cen, gain, wn, wm, wb):
    """`LegDescent.along` for each problem i, one after the other: q (P, n_max) the starts, overwritten;
    t_out (P,) the distances. The trial target is wn[10], the trial joints wn[11]."""
    target, q_next = wn[10], wn[11]
    for i in range(legs.shape[0]):
        leg = legs[i]
        t = 0.0
        r = _descend_one(leg, origins[i], q[i], q[i], tol, first_iter, jt, lt, base, cen, gain, wn, wm, wb)
        if not r > reached:
            stride = 8 * step
            while t < reach[i] and stride >= step:
                for m in range(3):
                    target[m] = origins[i, m] + (t + stride) * directions[i, m]
                if _descend_one(leg, target, q[i], q_next, tol, stride_iter, jt, lt, base, cen, gain, wn, wm,
                            wb) > reached:
                    stride /= 2
                    continue
                t += stride
                for k in range(int(lt[leg, 2])):
                    q[i, k] = q_next[k]
        t_out[i] = t


class LegDescent(SharesTables):
    """`ik._descend` for many (leg, target, start) problems of `solver`'s figure in one call
    (`descend`), on the solver's back end and tables. A deep copy shares the tables, not the workspaces."""

    _scratch = ("solver", "_wn", "_wm", "_wb")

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

    def follow(self, legs, targets, q0, tol: float, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
        """legs (P,) leg indices, targets (P, S, 3) paths in each leg's section frame, q0 (P, n_max) starts.
        Returns q (P, S, n_max) and residual (P, S): along each path, `ik._descend` toward each target from
        the joints the one before reached (from q0 for the first), as `descend` each."""
        legs = np.ascontiguousarray(legs, dtype=np.int64)
        P = len(legs)
        targets = np.ascontiguousarray(targets, dtype=np.float64).reshape(P, -1, 3)
        q = np.array(q0, dtype=np.float64, order="C").reshape(P, self.solver.n_max)
        S = targets.shape[1]
        q_out, residual = np.zeros((P, S, self.solver.n_max)), np.empty((P, S))
        s = self.solver
        if s.backend == "numba":
            nb_follow(legs, targets, q, float(tol), int(max_iter), s._jt, s._lt, s.base, self.center, self.gain,
                      q_out, residual, self._wn, self._wm, self._wb)
            return q_out, residual
        for i, leg in enumerate(legs):
            c = self.chains[leg]
            qi = q[i, :c.n]
            for j in range(S):
                qi, residual[i, j], _ = _descend(c, targets[i, j], c.clip(qi), None, None, tol, max_iter)
                q_out[i, j, :c.n] = qi
        return q_out, residual

    def along(self, legs, origins, directions, q0, reach, step_m: float, tol: float, first_iter: int,
              stride_iter: int, reached_m: float) -> np.ndarray:
        """How far (m, (P,)) each leg legs[i]'s foot goes from origins[i] along directions[i] (P, 3) within
        the joint limits, to within step_m: a descent from q0[i] (P, n_max) to the origin (tol, first_iter;
        0 if its residual is above reached_m), then strides of 8 step_m along the direction, each a
        descent from the last reached joints (tol, stride_iter), halved where it fails, until the
        stride is under step_m or the distance reaches reach[i] (P,) — `locomotion.reach.LegReach.along`."""
        legs = np.ascontiguousarray(legs, dtype=np.int64)
        P = len(legs)
        origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(P, 3)
        d = np.ascontiguousarray(directions, dtype=np.float64).reshape(P, 3)
        reach = np.ascontiguousarray(reach, dtype=np.float64).reshape(P)
        q = np.array(q0, dtype=np.float64, order="C").reshape(P, self.solver.n_max)
        t = np.zeros(P)
        s = self.solver
        if s.backend == "numba":
            nb_along(legs, origins, d, q, reach, float(step_m), float(tol), int(first_iter), int(stride_iter),
                     float(reached_m), t, s._jt, s._lt, s.base, self.center, self.gain, self._wn, self._wm, self._wb)
            return t
        q, residual = self.descend(legs, origins, q, tol, first_iter)   # every search side by side
        stride = np.where(residual > reached_m, 0.0, 8 * step_m)         # an unreached start: 0
        going = (t < reach) & (stride >= step_m)
        while going.any():
            i = np.flatnonzero(going)
            q_next, residual = self.descend(legs[i], origins[i] + (t[i] + stride[i])[:, None] * d[i], q[i],
                                            tol, stride_iter)
            failed = residual > reached_m
            stride[i[failed]] /= 2
            ok = i[~failed]
            t[ok] += stride[ok]
            q[ok] = q_next[~failed]
            going = (t < reach) & (stride >= step_m)
        return t

    def solve(self, legs, targets, q0, tol: float = 1e-6, max_iter: int = 100,
              restarts: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """What `ik.solve_ik` returns for each problem (as `descend`): q (P, n_max) and residual (P,) of
        the descent from q0, and where it stalls above tol up to `restarts` more from solve_ik's seeds,
        the best kept."""
        q0 = np.array(q0, dtype=np.float64, order="C").reshape(len(legs), self.solver.n_max)
        q, residual = self.descend(legs, targets, q0, tol, max_iter)
        for i in np.flatnonzero(residual > tol) if restarts > 0 else ():
            c = self.chains[legs[i]]
            start = c.clip(q0[i, :c.n])
            rng = np.random.default_rng(0)
            lo = np.where(np.isfinite(c.lower), c.lower, start - np.pi)
            hi = np.where(np.isfinite(c.upper), c.upper, start + np.pi)
            seeds = np.zeros((restarts, self.solver.n_max))
            for r in range(restarts):
                seeds[r, :c.n] = rng.uniform(lo, hi)
            same = np.repeat(np.reshape(targets[i], (1, 3)), restarts, axis=0)
            q_trials, trials = self.descend(np.full(restarts, legs[i]), same, seeds, tol, max_iter)
            for r in range(restarts):
                if trials[r] < residual[i]:
                    q[i], residual[i] = q_trials[r], trials[r]
                if residual[i] <= tol:
                    break
        return q, residual

    def solve_legs(self, q_fig, targets, tol: float, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
        """`solve` for every leg from the figure's joints q_fig (n_joints,) toward targets (L, 3): the
        figure's joint vector with each leg's joints replaced by its solution, and the residuals (L,)."""
        s = self.solver
        legs = np.arange(s.n_legs)
        pad = np.append(np.asarray(q_fig, dtype=np.float64), 0.0)         # joint index −1: padding
        q, residual = self.solve(legs, targets, pad[s.joint_index], tol, max_iter)
        out = np.array(q_fig, dtype=np.float64)
        for leg, c in enumerate(self.chains):
            out[s.joint_index[leg, :c.n]] = q[leg, :c.n]
        return out, residual
