"""Compiled full-pose IK for one chain (a connector: the PODA animal's spine), frame after frame.

`ConnectorSolver(chain).track_block` solves a block of B pose targets, each frame from the one
before, in one compiled call; every frame equals `ik.solve_ik(chain, target, q_prev, tol, max_iter,
restarts=0)`: the 6-D task error (position, and the rotation vector of `ik.rotation_log`, eq. 1),
steps of eq. 6 on the 6 × n Jacobian (eq. 3) with the chain's centre angles and gains in the null
space, damping λ from the smallest singular value and faded with the error, limit locking, the
solve's per-iteration step bound and stopping rule, residual the norm of the 6-D error (m and rad).

Back ends: "numba" (`cache=True`, no allocation inside the call) or "numpy" (`ik.solve_ik` itself,
frame by frame), chosen by `backend.use_numba` (PODA_HW_NO_NUMBA=1 forces NumPy). The forward
kinematics, Jacobian and step of eq. 6 are the ones the leg kernels call (`chain_kernels`,
`eq6_kernel`); `backend` keys numba's cache on all their sources.
"""

from __future__ import annotations

import numpy as np

from ..limb.ik import MAX_ROTATION_STEP, MAX_STEP, solve_ik
from .backend import jit, use_numba
from .chain_kernels import forward, jacobian
from .eq6_kernel import ik_step
from .sharing import SharesTables


# -- numba kernels -----------------------------------------------------------------------------
# Tables: jt (n, 8) per joint a, d, θ, cos α, sin α, lower, upper, prismatic (1/0); ct (4,) reach
# scale, tolerance, max_iter, unused. Workspaces: wv (8, max(n, 6)) vectors; wm (8, max(n + 1, 6), 6):
# [0] joint axes z (n, 3), [1] origins p (n + 1, 3), [2] Jacobian rows J (n, 6), [3] G, [4] Jacobi
# scratch, [5] Cholesky factor (6, 6), [6] end frame Rt (4, 3) (rotation rows 0–2, origin row 3),
# [7] rotation error (3, 3); wb (n,) free joints.
@jit(inline=True)
def _fk(q, jt, base, z, p, Rt):
    """`chain_kernels.forward` of the chain at q (n,), its end frame into Rt (rotation rows 0–2, origin
    row 3)."""
    n = jt.shape[0]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = forward(n, q, jt, base, z, p)
    Rt[0, 0], Rt[0, 1], Rt[0, 2], Rt[3, 0] = r00, r01, r02, p[n, 0]
    Rt[1, 0], Rt[1, 1], Rt[1, 2], Rt[3, 1] = r10, r11, r12, p[n, 1]
    Rt[2, 0], Rt[2, 1], Rt[2, 2], Rt[3, 2] = r20, r21, r22, p[n, 2]


@jit
def _task_error(target, Rt, pe, M, e):
    """e (6,): target position − end position, and rotation_log(R_target · R_endᵀ) (ik.task_error)."""
    for r in range(3):
        e[r] = target[r, 3] - pe[r]
        for c in range(3):
            M[r, c] = target[r, 0] * Rt[c, 0] + target[r, 1] * Rt[c, 1] + target[r, 2] * Rt[c, 2]
    w0, w1, w2 = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
    cos = min(max((M[0, 0] + M[1, 1] + M[2, 2] - 1.0) / 2.0, -1.0), 1.0)
    angle = np.arccos(cos)
    if angle < 1e-7:
        e[3], e[4], e[5] = 0.5 * w0, 0.5 * w1, 0.5 * w2
    elif angle > np.pi - 1e-5:              # near π: the axis from the diagonal, signs from a row
        k = 0
        for i in range(1, 3):
            if np.sqrt(max((M[i, i] + 1.0) / 2.0, 0.0)) > np.sqrt(max((M[k, k] + 1.0) / 2.0, 0.0)):
                k = i
        s2 = 0.0
        for i in range(3):
            ax = np.sqrt(max((M[i, i] + 1.0) / 2.0, 0.0))
            sg = 1.0 if i == k else np.sign(M[k, i] + M[i, k])
            e[3 + i] = ax * (1.0 if sg == 0.0 else sg)
            s2 += e[3 + i] * e[3 + i]
        norm = np.sqrt(s2)
        for i in range(3):
            e[3 + i] = angle * e[3 + i] / norm
    else:
        f = angle / (2.0 * np.sin(angle))
        e[3], e[4], e[5] = f * w0, f * w1, f * w2


@jit
def nb_solve(q0, target, cen, gain, tol, max_iter, jt, base, scale, q, wv, wm, wb):
    """ik.solve_ik(chain, target (4, 4), q0 (n,), tol, max_iter, restarts=0) with centres and gains
    cen, gain (n,): writes q (n,), returns the residual |task error| (m and rad)."""
    n = jt.shape[0]
    dq, dql, zf, y, v, x, e, es = wv[0], wv[1], wv[2], wv[3], wv[4], wv[5], wv[6], wv[7]
    z, p, J, G, W, Lw, Rt, M = wm[0], wm[1], wm[2], wm[3], wm[4], wm[5], wm[6], wm[7]
    for i in range(n):
        q[i] = min(max(q0[i], jt[i, 5]), jt[i, 6])
    max_step = MAX_STEP * scale
    _fk(q, jt, base, z, p, Rt)
    _task_error(target, Rt, p[n], M, e)
    r = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
    best = np.inf
    stalled = 0
    it = 0
    while it < max_iter and r > tol:
        it += 1
        e_pos = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        e_rot = np.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
        shrink = min(1.0, max_step / max(e_pos, 1e-300), MAX_ROTATION_STEP / max(e_rot, 1e-300))
        factor = min(1.0, r / max_step)    # damping fades with the error (ik._descend)
        for m in range(6):
            es[m] = e[m] * shrink
        jacobian(n, jt, z, p, J)
        ik_step(n, 6, jt, J, q, es, cen, gain, True, scale, factor, dq, wb, dql, zf, v, x, y, G, W, Lw)
        for i in range(n):
            q[i] += dq[i]
        _fk(q, jt, base, z, p, Rt)
        _task_error(target, Rt, p[n], M, e)
        r = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2 + e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
        stalled = stalled + 1 if r > 0.999 * best else 0
        best = min(best, r)
        if stalled >= 15:
            break
    return r


@jit
def nb_track_block(q0, targets, cen, gain, tol, max_iter, jt, base, scale, q_out, residual, wv, wm, wb):
    """B chained `nb_solve` calls: frame j (targets (B, 4, 4)) from q_out[j − 1] (q0 for j = 0);
    q_out (B, n), residual (B,)."""
    residual[0] = nb_solve(q0, targets[0], cen, gain, tol, max_iter, jt, base, scale, q_out[0], wv, wm, wb)
    for j in range(1, targets.shape[0]):
        residual[j] = nb_solve(q_out[j - 1], targets[j], cen, gain, tol, max_iter, jt, base, scale,
                               q_out[j], wv, wm, wb)


# -- the solver ---------------------------------------------------------------------------------
_F64 = np.dtype(np.float64)


def _vector(a, shape, name):
    """a as a C-contiguous float64 array of `shape`, writable (`leg_kernels._checked` says why)."""
    a = np.ascontiguousarray(a, dtype=_F64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a if a.flags.writeable else a.copy()


def _output(a, shape, name):
    if type(a) is not np.ndarray or a.dtype != _F64 or a.shape != shape or not a.flags.c_contiguous:
        raise ValueError(f"{name} must be a C-contiguous float64 array of shape {shape}")
    return a


class ConnectorSolver(SharesTables):
    """Full-pose IK of one chain (a connector), frame after frame, equal to `ik.solve_ik(chain,
    target, q_prev, tol, max_iter, restarts=0)` with the chain's centre angles and gains.

    Targets are (4, 4) poses of the chain's end in its parent frame; joint vectors (chain.n,).
    `backend` is "numba", "numpy" or None (numba when available and not PODA_HW_NO_NUMBA=1).
    A deep copy shares the chain and the tables, not the workspaces (`sharing.SharesTables`).
    """

    _scratch = ("_wv", "_wm", "_wb")

    def __init__(self, chain, backend: str | None = None):
        self.backend = "numba" if use_numba(backend) else "numpy"
        self.chain = chain
        self.n = n = chain.n
        self.scale = max(chain.reach(), 1e-9)
        self._jt = np.zeros((n, 8))
        self._jt[:, 0], self._jt[:, 1], self._jt[:, 2] = chain.dh[:, 0], chain.dh[:, 2], chain.dh[:, 3]
        self._jt[:, 3], self._jt[:, 4] = np.cos(chain.dh[:, 1]), np.sin(chain.dh[:, 1])
        self._jt[:, 5], self._jt[:, 6], self._jt[:, 7] = chain.lower, chain.upper, chain.prismatic
        self._base = np.ascontiguousarray(chain.base, dtype=_F64)
        self._center = np.ascontiguousarray(chain.center, dtype=_F64)
        self._gain = np.ascontiguousarray(chain.gain, dtype=_F64)
        self._wv = np.zeros((8, max(n, 6)))
        self._wm = np.zeros((8, max(n + 1, 6), 6))
        self._wb = np.zeros(n, dtype=np.bool_)

    def solve(self, q, target, centers=None, *, tol_m: float = 1e-7, max_iter: int = 8, out=None):
        """(q (n,), residual): one frame, `ik.solve_ik(chain, target (4, 4), q, tol_m, max_iter,
        restarts=0)`; residual |task error| (m for the position part, rad for the rotation part)."""
        q = _vector(q, (self.n,), "q")
        target = _vector(target, (4, 4), "target")
        centers = self._center if centers is None else _vector(centers, (self.n,), "centers")
        out = np.empty(self.n) if out is None else _output(out, (self.n,), "out")
        if self.backend == "numba":
            r = nb_solve(q, target, centers, self._gain, float(tol_m), int(max_iter), self._jt, self._base,
                         self.scale, out, self._wv, self._wm, self._wb)
        else:
            out[:], r = solve_ik(self.chain, target, q, centers, None, float(tol_m), int(max_iter), restarts=0)
        return out, float(r)

    def track_block(self, q0, targets, centers=None, *, tol_m: float = 1e-7, max_iter: int = 8,
                    q_out, residual_out) -> None:
        """B frames in one call, each from the one before: frame j solves targets[j] (4, 4) from
        q_out[j − 1] (q0 (n,) for j = 0) as `solve` does; centers (n,) default the chain's. Writes
        q_out (B, n) and residual_out (B,), preallocated and C-contiguous."""
        targets = np.ascontiguousarray(targets, dtype=_F64)
        if targets.ndim != 3 or targets.shape[1:] != (4, 4) or len(targets) == 0:
            raise ValueError(f"targets must have shape (B, 4, 4) with B ≥ 1, got {targets.shape}")
        B = len(targets)
        q0 = _vector(q0, (self.n,), "q0")
        centers = self._center if centers is None else _vector(centers, (self.n,), "centers")
        _output(q_out, (B, self.n), "q_out")
        _output(residual_out, (B,), "residual_out")
        if self.backend == "numba":
            nb_track_block(q0, targets, centers, self._gain, float(tol_m), int(max_iter), self._jt,
                           self._base, self.scale, q_out, residual_out, self._wv, self._wm, self._wb)
        else:
            prev = q0
            for j in range(B):
                q_out[j], residual_out[j] = solve_ik(self.chain, targets[j], prev, centers, None, float(tol_m),
                                                     int(max_iter), restarts=0)
                prev = q_out[j]
