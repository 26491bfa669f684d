"""The sole task compiled: `poda_hw.limb.sole.hold_sole` for every sole leg of a figure and every frame
of a block in one call — the foot's orientation in the null space of its position task (paper eq. 6's
(I − J⁺J) term, task-priority form; Nakamura, Hanafusa & Yoshikawa 1987):

    Δθ = J⁺Δx + N (J_o N)⁺ (e_o − J_o J⁺Δx),   N = I − J⁺J

iterated from the foot solver's angles, each step clipped to the joint limits, stopping when every
frame of the leg's block is within the tolerances (as `hold_sole` stops its batch) — or, for a path of
frames (a posture's move, `locomotion.posture`), each frame from the one before's result, stopping on its own.

Two back ends, the `LegSolver`'s: "numba" runs `nb_hold_soles`; "numpy" runs `hold_sole` leg by leg
(NumPy's SVD pseudoinverses). The kernel takes each 3 × n pseudoinverse A⁺ = Aᵀ (A Aᵀ)⁺ from the 3 × 3
Gram matrix's eigen decomposition (`small_linalg.jacobi`), keeping the eigenvalues λ > rcond² λ_max —
NumPy's pinv keeps the singular values σ = √λ > rcond σ_max: the same pseudoinverse, of any rank.

Tables are a `LegSolver`'s (`leg_kernels`): jidx (L, N) joint indices, jt (L, N, 8) the packed joints,
base (L, 4, 4), lt (L, 3) (its column 2 the joint count); `legs` (S,) the sole legs' indices into them.
Workspaces: wq (B, N) the leg's angles, wj (B, N, 6) Jacobians (eq. 3, a row per joint), we (B, 6)
the position and orientation errors, wz (N, 3), wp (N + 1, 3), wv (8, N) vectors, wk (6, N, N) and
wg (4, 3, 3) matrices.
"""

from __future__ import annotations

import numpy as np

from ..limb.sole import RCOND, SOLE_ITERATIONS, SOLE_TOL_M, SOLE_TOL_RAD, hold_sole
from .backend import jit
from .chain_kernels import forward, jacobian
from .sharing import SharesTables
from .small_linalg import jacobi


@jit(inline=True)
def _gram_pinv(A, k_rows, n, rcond, G, V, out):
    """out (k_rows, k_rows) = (A Aᵀ)⁺ for A given as its transpose A (n, ≥ k_rows) (a row per joint),
    the eigenvalues under rcond² of the largest dropped; G and V (k_rows, k_rows) scratch."""
    for r in range(k_rows):
        for c in range(r + 1):
            s = 0.0
            for i in range(n):
                s += A[i, r] * A[i, c]
            G[r, c] = s
            G[c, r] = s
    jacobi(G, k_rows, V, True)
    lam_max = 0.0
    for r in range(k_rows):
        lam_max = max(lam_max, G[r, r])
    for r in range(k_rows):
        for c in range(k_rows):
            out[r, c] = 0.0
    for m in range(k_rows):
        lam = G[m, m]
        if lam > rcond * rcond * lam_max and lam > 0.0:
            for r in range(k_rows):
                for c in range(k_rows):
                    out[r, c] += V[r, m] * V[c, m] / lam


@jit(inline=True)
def _rotation_error(w, r00, r01, r02, r10, r11, r12, r20, r21, r22, e):
    """e[3:6] the rotation vector (rad, under π) of m = w (3, 3) · Rᵀ, R given by its rows
    (`sole.rotation_error`: m's skew part over 2 sin(angle), times the angle; below 1e-7 rad its half)."""
    m00 = w[0, 0] * r00 + w[0, 1] * r01 + w[0, 2] * r02
    m11 = w[1, 0] * r10 + w[1, 1] * r11 + w[1, 2] * r12
    m22 = w[2, 0] * r20 + w[2, 1] * r21 + w[2, 2] * r22
    m21 = w[2, 0] * r10 + w[2, 1] * r11 + w[2, 2] * r12
    m12 = w[1, 0] * r20 + w[1, 1] * r21 + w[1, 2] * r22
    m02 = w[0, 0] * r20 + w[0, 1] * r21 + w[0, 2] * r22
    m20 = w[2, 0] * r00 + w[2, 1] * r01 + w[2, 2] * r02
    m10 = w[1, 0] * r00 + w[1, 1] * r01 + w[1, 2] * r02
    m01 = w[0, 0] * r10 + w[0, 1] * r11 + w[0, 2] * r12
    angle = np.arccos(min(max((m00 + m11 + m22 - 1.0) / 2.0, -1.0), 1.0))
    scale = 0.5 if angle < 1e-7 else angle / (2.0 * np.sin(angle))
    e[3], e[4], e[5] = (m21 - m12) * scale, (m02 - m20) * scale, (m10 - m01) * scale


@jit(inline=True)
def _errors(leg, n, ql, target, want, jt, base, z, p, J, e):
    """Forward kinematics of leg `leg` at ql (n,): e (6,) its position error (m) and orientation error
    (rad) against target (3,) and want (3, 3); J (n, 6) its Jacobian. Returns max |e|'s (position, orientation)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = forward(n, ql, jt[leg], base[leg], z, p)
    for m in range(3):
        e[m] = target[m] - p[n, m]
    _rotation_error(want, r00, r01, r02, r10, r11, r12, r20, r21, r22, e)
    jacobian(n, jt[leg], z, p, J)
    return max(abs(e[0]), abs(e[1]), abs(e[2])), max(abs(e[3]), abs(e[4]), abs(e[5]))


@jit(inline=True)
def _step(n, J, e, rcond, v, K, g, dq):
    """dq (n,) = J_p⁺Δx + N (J_o N)⁺ (e_o − J_o J_p⁺Δx), N = I − J_p⁺J_p, for J (n, 6) (columns 0–2
    position, 3–5 orientation) and e (6,) = (Δx, e_o); v (8, n), K (6, n, n), g (4, 3, 3) scratch."""
    Gp, M = g[2], K[2]
    _gram_pinv(J, 3, n, rcond, g[0], g[1], Gp)
    y = v[0]
    for r in range(3):                      # first = J_pᵀ (J_p J_pᵀ)⁺ Δx
        y[r] = Gp[r, 0] * e[0] + Gp[r, 1] * e[1] + Gp[r, 2] * e[2]
    first, Nm = v[1], K[0]
    for i in range(n):
        first[i] = J[i, 0] * y[0] + J[i, 1] * y[1] + J[i, 2] * y[2]
    for i in range(n):                      # N = I − J_p⁺ J_p, J_p⁺ (n, 3) = J_pᵀ Gp
        pi0 = J[i, 0] * Gp[0, 0] + J[i, 1] * Gp[1, 0] + J[i, 2] * Gp[2, 0]
        pi1 = J[i, 0] * Gp[0, 1] + J[i, 1] * Gp[1, 1] + J[i, 2] * Gp[2, 1]
        pi2 = J[i, 0] * Gp[0, 2] + J[i, 1] * Gp[1, 2] + J[i, 2] * Gp[2, 2]
        for c in range(n):
            Nm[i, c] = (1.0 if i == c else 0.0) - (pi0 * J[c, 0] + pi1 * J[c, 1] + pi2 * J[c, 2])
    for c in range(n):                      # M = (J_o N)ᵀ (n, 3), a row per joint
        for r in range(3):
            s = 0.0
            for i in range(n):
                s += J[i, 3 + r] * Nm[i, c]
            M[c, r] = s
    Go = g[3]
    _gram_pinv(M, 3, n, rcond, g[0], g[1], Go)
    rr = v[2]
    for r in range(3):                      # e_o − J_o first
        s = e[3 + r]
        for i in range(n):
            s -= J[i, 3 + r] * first[i]
        rr[r] = s
    w = v[3]
    for r in range(3):
        w[r] = Go[r, 0] * rr[0] + Go[r, 1] * rr[1] + Go[r, 2] * rr[2]
    u = v[4]
    for c in range(n):                      # u = (J_o N)⁺ rr = M Go rr
        u[c] = M[c, 0] * w[0] + M[c, 1] * w[1] + M[c, 2] * w[2]
    for i in range(n):
        s = first[i]
        for c in range(n):
            s += Nm[i, c] * u[c]
        dq[i] = s


@jit
def nb_hold_soles(q, targets, want, legs, iterations, tol_rad, tol_m, rcond, chained, jidx, jt, lt, base, err,
                  wq, wj, we, wz, wp, wv, wk, wg):
    """Hold the soles of B frames in q (B, n_joints), in place: for each sole leg s (leg legs[s]), its
    end point at targets (B, L, 3) and its end frame's orientation at want (B, S, 3, 3), both in its
    section frame, up to `iterations` prioritised steps (module doc); err (B, S) the orientation
    errors (rad) left. chained (a run-time bool): frame j starts from frame j − 1's result (frame 0 from
    q[0]) and stops on its own errors, as B calls of one frame each; else every frame starts from q[j]
    and the block stops when all of them are within the tolerances."""
    B = q.shape[0]
    for s in range(legs.shape[0]):
        leg = legs[s]
        n = int(lt[leg, 2])
        for j in range(1 if chained else B):
            for i in range(n):
                wq[j, i] = q[j, jidx[leg, i]]
        j0 = 0
        while j0 < B:
            j1 = j0 + 1 if chained else B
            if j0 > 0:
                for i in range(n):
                    wq[j0, i] = wq[j0 - 1, i]
            for _ in range(iterations):
                worst_m, worst_rad = 0.0, 0.0
                for j in range(j0, j1):
                    em, er = _errors(leg, n, wq[j], targets[j, leg], want[j, s], jt, base, wz, wp, wj[j], we[j])
                    worst_m, worst_rad = max(worst_m, em), max(worst_rad, er)
                if worst_rad < tol_rad and worst_m < tol_m:
                    break
                dq = wv[5]
                for j in range(j0, j1):
                    _step(n, wj[j], we[j], rcond, wv, wk, wg, dq)
                    for i in range(n):
                        wq[j, i] = min(max(wq[j, i] + dq[i], jt[leg, i, 5]), jt[leg, i, 6])
            j0 = j1
        for j in range(B):
            _errors(leg, n, wq[j], targets[j, leg], want[j, s], jt, base, wz, wp, wj[j], we[j])
            err[j, s] = np.sqrt(we[j, 3] ** 2 + we[j, 4] ** 2 + we[j, 5] ** 2)
            for i in range(n):
                q[j, jidx[leg, i]] = wq[j, i]


class SoleSolver(SharesTables):
    """The sole task for the legs `legs` (indices into `solver`'s, a `LegSolver` of the figure) over a
    block of frames, on `solver`'s back end. A deep copy shares the solver's tables, not the workspaces."""

    _scratch = ("_wz", "_wp", "_wv", "_wk", "_wg")

    def __init__(self, solver, legs: list[int]):
        self.solver = solver
        self.backend = solver.backend
        self.legs = np.array(legs, dtype=np.int64)
        N = max(solver.n_max, 3)
        self._wz, self._wp, self._wv = np.zeros((N, 3)), np.zeros((N + 1, 3)), np.zeros((8, N))
        self._wk, self._wg = np.zeros((6, N, N)), np.zeros((4, 3, 3))

    def hold(self, q: np.ndarray, targets: np.ndarray, want: np.ndarray, iterations: int = SOLE_ITERATIONS,
             *, legs: np.ndarray | None = None, chained: bool = False) -> np.ndarray:
        """(B, S) the orientation errors (rad) left after holding the soles of q (B, n_joints) in place:
        targets (B, L, 3) every leg's foot in its section frame, want (B, S, 3, 3) each sole leg's end
        frame's orientation in its section frame. `legs` (S,): only these of the solver's sole legs (in
        that order; default all). `chained`: the frames are a path, each held from the one before's result
        (frame 0 from q[0]; the other frames' sole-leg joints are not read), each stopping on its own —
        the B one-frame calls it replaces; else each frame from its own joints, as a block."""
        legs = self.legs if legs is None else np.asarray(legs, dtype=np.int64)
        B, S = len(q), len(legs)
        err = np.empty((B, S))
        if self.backend == "numpy":
            fig = self.solver.figure
            for s, leg in enumerate(legs):
                chain = fig.legs[leg]
                sl = fig.slices[chain.name]
                if not chained:
                    q[:, sl], err[:, s] = hold_sole(chain, q[:, sl], targets[:, leg], want[:, s], iterations)
                    continue
                qj = q[0, sl]
                for j in range(B):
                    qs, e = hold_sole(chain, qj[None], targets[j, leg][None], want[j, s][None], iterations)
                    q[j, sl] = qj = qs[0]
                    err[j, s] = e[0]
            return err
        sv, N = self.solver, self._wv.shape[1]
        c = np.ascontiguousarray
        nb_hold_soles(q, c(targets, dtype=np.float64), c(want, dtype=np.float64), c(legs, dtype=np.int64),
                      int(iterations), SOLE_TOL_RAD, SOLE_TOL_M, RCOND, bool(chained), sv.joint_index, sv._jt, sv._lt,
                      sv.base, err, np.empty((B, N)), np.empty((B, N, 6)), np.empty((B, 6)), self._wz, self._wp,
                      self._wv, self._wk, self._wg)
        return err
