"""Compiled kinematic kernels for all legs of a figure at once: feet (eq. 1), 3 × n Jacobians (eq. 3)
and one step of eq. 6 with centre angles, damping and joint-limit locking exactly as `ik.ik_step`.

Two back ends give the same numbers (to rounding, ~1e-15 relative):
- "numba": one compiled call loops over every leg (`cache=True`: compiled once, kept on disk);
  no allocation inside, workspaces are the solver's. Forward kinematics and the Jacobian are
  `chain_kernels`', the step `eq6_kernel.ik_step` (shared with the connector kernels).
- "numpy": legs of equal joint count batched as stacked arrays (frames by a prefix-product scan, the
  step `ik.step_batch`); used when numba is absent or PODA_HW_NO_NUMBA=1 (`backend.use_numba`).

`LegSolver(figure)` holds the legs' DH tables padded to the longest leg (`n_max`): arrays
dh (L, n_max, 4), prismatic (L, n_max), base (L, 4, 4), lower/upper (L, n_max), joint index
(L, n_max) into the figure's joint vector. Targets are in each leg's section frame (the frame its
base is given in). Joints of chains that are not legs pass through unchanged. `track` is the
engine's per-frame IK; `track_block` runs B frames of it, each from the one before, in one call.
"""

from __future__ import annotations

import numpy as np

from ..limb.ik import step_batch
from .backend import jit, use_numba
from .chain_kernels import forward, jacobian
from .eq6_kernel import ik_step
from .sharing import SharesTables

#: the engine's per-frame IK defaults (engine.IK_STEPS_PER_FRAME, IK_TOL_M, DAMPING_FADE_OF_REACH)
TRACK_STEPS, TRACK_TOL_M, TRACK_FADE_OF_REACH = 4, 1e-7, 0.01


# -- numba kernels (explicit loops; one leg at a time inside one call) ------------------------------
# Packed tables keep the compiled calls' argument lists short (the dispatcher costs ~0.1 µs an argument):
# joints jt (L, N, 8): a, d, θ, cos α, sin α, lower, upper, prismatic (1/0); legs lt (L, 3): scale,
# reach, n. Workspaces: wn (10, max(N, 3)) vectors, wm (6 + 2L, max(N + 1, 4), 3) small matrices (6 + 2l,
# 7 + 2l: leg leg's joint axes and origins at its last forward kinematics), wb (N,).
@jit(inline=True)
def _leg_fk(leg, q_fig, jidx, jt, base, ql, z, p):
    """Gather leg leg's joints into ql (n,); joint axes z (n, 3) and origins p (n + 1, 3) in the section
    frame, p[n] the foot (eq. 1). Returns n."""
    n = 0
    while n < jidx.shape[1] and jidx[leg, n] >= 0:
        ql[n] = q_fig[jidx[leg, n]]
        n += 1
    forward(n, ql, jt[leg], base[leg], z, p)
    return n


@jit
def nb_feet(q_fig, jidx, jt, base, out, wn, wm):
    """Feet out (L, 3) in their section frames."""
    for leg in range(jt.shape[0]):
        n = _leg_fk(leg, q_fig, jidx, jt, base, wn[0], wm[0], wm[1])
        out[leg, 0], out[leg, 1], out[leg, 2] = wm[1, n, 0], wm[1, n, 1], wm[1, n, 2]


@jit
def nb_jacobians(q_fig, jidx, jt, base, out, wn, wm):
    """Jacobians out (L, 3, N), zero past each leg's joint count."""
    out[:] = 0.0
    J = wm[2]
    for leg in range(jt.shape[0]):
        n = _leg_fk(leg, q_fig, jidx, jt, base, wn[0], wm[0], wm[1])
        jacobian(n, jt[leg], wm[0], wm[1], J)
        for i in range(n):
            for r in range(3):
                out[leg, r, i] = J[i, r]


@jit
def _track(q_fig, targets, cen_fig, gain_fig, factors, steps, tol, fade_of_reach, jidx, jt, lt, base,
           q_out, residual, locked, feet, wn, wm, wb, fresh):
    """nb_track; fresh False (only with fade_of_reach > 0) takes each leg's first forward kinematics
    from wm, where the previous call left the last one — at q_fig when q_fig was that call's q_out."""
    for i in range(q_out.shape[0]):     # (not q_out[:] = q_fig: numba's array copy brings its shape
        q_out[i] = q_fig[i]             # error, whose module a cached load imports, 60 ms: issue 18)
    locked[:] = False
    ql, cen, gain, dq, dql, zf, y, x, err, v = wn[0], wn[1], wn[2], wn[3], wn[4], wn[5], wn[6], wn[7], wn[8], wn[9]
    J, G, W, Lw = wm[2], wm[3], wm[4], wm[5]
    reuse = not fresh and fade_of_reach > 0.0
    for leg in range(jt.shape[0]):
        n = int(lt[leg, 2])
        z, p = wm[6 + 2 * leg], wm[7 + 2 * leg]         # this leg's joint axes and origins
        for i in range(n):
            cen[i] = cen_fig[jidx[leg, i]]
            gain[i] = gain_fig[jidx[leg, i]]
        for it in range(steps + 1):
            if it == steps and fade_of_reach == 0.0:
                break                       # a plain step: the residual is the error it acted on
            if it == 0 and reuse:
                for i in range(n):
                    ql[i] = q_out[jidx[leg, i]]
            else:
                _leg_fk(leg, q_out, jidx, jt, base, ql, z, p)
            e2 = 0.0
            for m in range(3):
                feet[leg, m] = p[n, m]
                err[m] = targets[leg, m] - p[n, m]
                e2 += err[m] * err[m]
            e = np.sqrt(e2)
            residual[leg] = e
            if it == steps or e <= tol:
                break
            f = min(1.0, e / (fade_of_reach * lt[leg, 1])) if fade_of_reach > 0.0 else factors[leg]
            jacobian(n, jt[leg], z, p, J)
            ik_step(n, 3, jt[leg], J, ql, err, cen, gain, it == 0 or fade_of_reach == 0.0, lt[leg, 0], f, dq, wb,
                    dql, zf, v, x, y, G, W, Lw)
            for i in range(n):
                q_out[jidx[leg, i]] = ql[i] + dq[i]
                if it == 0:
                    locked[leg, i] = not wb[i]


@jit
def nb_track(q_fig, targets, cen_fig, gain_fig, factors, steps, tol, fade_of_reach,
             jidx, jt, lt, base, q_out, residual, locked, feet, wn, wm, wb):
    """Per leg, up to `steps` steps of eq. 6 toward its target from q_fig, stopping once the foot is
    within tol (m), each step's damping factor min(1, |err| / (fade_of_reach·reach)) and the
    centre-angle gains on the first step only (engine.step). fade_of_reach = 0 means plain steps with
    damping factor factors[leg] and gains on every step, and no forward kinematics after the last.
    Writes q_out (n_joints,) — other joints copied —, residual (L,) |target − foot| and feet (L, 3) at the
    last forward kinematics, locked (L, N) the joints locked on the first step."""
    _track(q_fig, targets, cen_fig, gain_fig, factors, steps, tol, fade_of_reach, jidx, jt, lt, base,
           q_out, residual, locked, feet, wn, wm, wb, True)


@jit
def nb_track_block(q0, targets, cen, gain, factors, steps, tol, fade_of_reach, jidx, jt, lt, base,
                   q_out, residual, locked, feet, wn, wm, wb):
    """B chained `nb_track` calls: frame j (targets (B, L, 3), cen and gain (B, N)) starts from
    q_out[j − 1] (q0 for j = 0); q_out (B, n_joints), residual (B, L), locked (B, L, n_max), feet (B, L, 3).
    A frame's first forward kinematics is the previous frame's last (same joints): it is not redone.
    (One call site, `fresh` a run-time bool: numba compiles `_track` once, not per literal.)"""
    for j in range(targets.shape[0]):
        prev = q0 if j == 0 else q_out[j - 1]
        _track(prev, targets[j], cen[j], gain[j], factors, steps, tol, fade_of_reach, jidx, jt, lt, base,
               q_out[j], residual[j], locked[j], feet[j], wn, wm, wb, j == 0)


# -- NumPy back end (legs of equal joint count stacked) -----------------------------------------
def np_frames(dh, prism, base, q):
    """Frames (G, n + 1, 4, 4) of G legs of n joints: base · A₁ ⋯ Aᵢ, by a prefix-product scan."""
    a, alpha, d, theta = np.moveaxis(dh, -1, 0)
    d = d + np.where(prism, q, 0.0)
    theta = theta + np.where(prism, 0.0, q)
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    A = np.zeros(dh.shape[:2] + (4, 4))
    A[..., 0, 0], A[..., 0, 1], A[..., 0, 2], A[..., 0, 3] = ct, -ca * st, sa * st, a * ct
    A[..., 1, 0], A[..., 1, 1], A[..., 1, 2], A[..., 1, 3] = st, ca * ct, -sa * ct, a * st
    A[..., 2, 1], A[..., 2, 2], A[..., 2, 3] = sa, ca, d
    A[..., 3, 3] = 1.0
    n = dh.shape[1]
    shift = 1
    while shift < n:                       # A[i] ← A[i − shift] · A[i]: log₂ n batched products
        A[:, shift:] = A[:, :-shift] @ A[:, shift:]
        shift *= 2
    return np.concatenate([base[:, None], base[:, None] @ A], axis=1)


def np_jacobian(prism, F):
    """Jacobians (G, 3, n) from frames (G, n + 1, 4, 4) (eq. 3)."""
    z, p, pe = F[:, :-1, :3, 2], F[:, :-1, :3, 3], F[:, -1:, :3, 3]
    return np.where(prism[..., None], z, np.cross(z, pe - p)).swapaxes(1, 2)


_F64, _BOOL = np.dtype(np.float64), np.dtype(np.bool_)


def _checked(a, shape, name):
    """a as a float64 array of `shape`, writable: numba would compile a kernel again for a read-only
    array (the engine's frames are), tens of seconds more on a cold start."""
    if type(a) is not np.ndarray or a.dtype is not _F64:
        a = np.asarray(a, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a if a.flags.writeable else a.copy()


def _out(a, shape, dtype, name):
    if type(a) is not np.ndarray or a.dtype is not dtype or a.shape != shape:
        raise ValueError(f"{name} must be a {np.dtype(dtype).name} array of shape {shape}")
    return a


class LegSolver(SharesTables):
    """Feet, Jacobians and the IK step of eq. 6 for every leg of `figure` in one call.

    `backend` is "numba", "numpy" or None (numba when available and not PODA_HW_NO_NUMBA=1).
    Joint vectors are the figure's (n_joints,); feet and targets (n_legs, 3) in each leg's section frame.
    A deep copy shares the figure and the tables, not the workspaces (`sharing.SharesTables`).
    """

    _scratch = ("_residual", "_feet", "_locked", "_factors", "_wn", "_wm", "_wb")

    def __init__(self, figure, backend: str | None = None):
        self.backend = "numba" if use_numba(backend) else "numpy"
        self.figure = figure
        legs = figure.legs
        self.leg_names = [c.name for c in legs]
        self.n_legs = L = len(legs)
        self.n_joints = figure.n_joints
        self.nj = np.array([c.n for c in legs], dtype=np.int64)
        self.n_max = N = int(self.nj.max(initial=1))
        self.dh = np.zeros((L, N, 4))
        self.prismatic = np.zeros((L, N), dtype=np.bool_)
        self.base = np.array([c.base for c in legs], dtype=float).reshape(L, 4, 4)
        self.lower = np.full((L, N), -np.inf)
        self.upper = np.full((L, N), np.inf)
        self.joint_index = np.full((L, N), -1, dtype=np.int64)
        for leg, c in enumerate(legs):
            sl = figure.slices[c.name]
            self.dh[leg, :c.n] = c.dh
            self.prismatic[leg, :c.n] = c.prismatic
            self.lower[leg, :c.n], self.upper[leg, :c.n] = c.lower, c.upper
            self.joint_index[leg, :c.n] = np.arange(sl.start, sl.stop)
        self.reach = np.array([c.reach() for c in legs], dtype=float)
        self.scale = np.maximum(self.reach, 1e-9)
        self.center = figure.center.astype(float).copy()
        self.gain = figure.gain.astype(float).copy()
        # legs of equal joint count, for the NumPy back end: (n, leg indices, joint indices (G, n))
        self.groups: list[tuple[int, np.ndarray, np.ndarray]] = []
        for n in sorted(set(map(int, self.nj))):    # (np.unique's first call imports numpy.ma: 35 ms)
            ls = np.flatnonzero(self.nj == n)
            self.groups.append((n, ls, self.joint_index[ls, :n]))
        # packed tables for the compiled kernels (see above), preallocated results and workspaces
        self._jt = np.zeros((L, N, 8))
        self._jt[..., 0], self._jt[..., 1], self._jt[..., 2] = self.dh[..., 0], self.dh[..., 2], self.dh[..., 3]
        self._jt[..., 3], self._jt[..., 4] = np.cos(self.dh[..., 1]), np.sin(self.dh[..., 1])
        self._jt[..., 5], self._jt[..., 6], self._jt[..., 7] = self.lower, self.upper, self.prismatic
        self._lt = np.c_[self.scale, self.reach, self.nj].astype(float).reshape(L, 3)
        self._nq, self._nl = (self.n_joints,), (L, 3)
        self._residual = np.zeros(L)
        self._feet = np.zeros((L, 3))
        self._locked = np.zeros((L, N), dtype=np.bool_)
        self._factors = np.ones(L)
        self._wn = np.zeros((10, max(N, 3)))
        self._wm = np.zeros((6 + 2 * L, max(N + 1, 4), 3))
        self._wb = np.zeros(N, dtype=np.bool_)

    # -- kinematics ------------------------------------------------------------------------------
    def feet(self, q, out=None) -> np.ndarray:
        """(n_legs, 3) feet in their section frames at the figure's joint vector q (n_joints,)."""
        q = np.asarray(q, dtype=float)
        out = np.empty((self.n_legs, 3)) if out is None else out
        if self.backend == "numba":
            nb_feet(q, self.joint_index, self._jt, self.base, out, self._wn, self._wm)
        else:
            for n, ls, ji in self.groups:
                out[ls] = np_frames(self.dh[ls, :n], self.prismatic[ls, :n], self.base[ls], q[ji])[:, -1, :3, 3]
        return out

    def jacobians(self, q, out=None) -> np.ndarray:
        """(n_legs, 3, n_max): each foot's linear-velocity Jacobian (eq. 3), zero past the leg's joints."""
        q = np.asarray(q, dtype=float)
        out = np.empty((self.n_legs, 3, self.n_max)) if out is None else out
        if self.backend == "numba":
            nb_jacobians(q, self.joint_index, self._jt, self.base, out, self._wn, self._wm)
        else:
            out[:] = 0.0
            for n, ls, ji in self.groups:
                F = np_frames(self.dh[ls, :n], self.prismatic[ls, :n], self.base[ls], q[ji])
                out[ls, :, :n] = np_jacobian(self.prismatic[ls, :n], F)
        return out

    # -- eq. 6 -----------------------------------------------------------------------------------
    def step(self, q, targets, centers=None, gains=None, damping_factor=1.0, *, out=None,
             residual_out=None, locked_out=None, feet_out=None) -> np.ndarray:
        """The joint vector (n_joints,) after one step of eq. 6 (ik.ik_step with dx = target − foot)
        for every leg. centers, gains: (n_joints,) (default the figure's); damping_factor scalar or
        (n_legs,). Optional preallocated outputs: out (n_joints,), residual_out (n_legs,) the foot
        error before the step (m), locked_out (n_legs, n_max) bool joints locked at a limit, feet_out
        (n_legs, 3) the feet before the step."""
        f = self._factors
        if type(damping_factor) in (float, int):
            f.fill(damping_factor)
        else:
            f[:] = damping_factor
        return self._run(q, targets, centers, gains, 1, -1.0, 0.0, out, residual_out, locked_out, feet_out)

    def track(self, q, targets, centers=None, gains=None, *, steps: int = TRACK_STEPS,
              tol_m: float = TRACK_TOL_M, fade_of_reach: float = TRACK_FADE_OF_REACH, out=None,
              residual_out=None, locked_out=None, feet_out=None) -> np.ndarray:
        """The engine's per-frame IK (engine.Engine.step) for every leg: up to `steps` steps of eq. 6,
        stopping below tol_m, damping faded by min(1, |err| / (fade_of_reach·reach)), centre gains on the
        first step only. residual_out (n_legs,) and feet_out (n_legs, 3): the foot error and the feet
        (section frames) at the returned joint vector; locked_out (n_legs, n_max): joints locked on the
        first step."""
        if not fade_of_reach > 0:
            raise ValueError("fade_of_reach must be > 0")
        return self._run(q, targets, centers, gains, int(steps), float(tol_m), float(fade_of_reach),
                         out, residual_out, locked_out, feet_out)

    def track_block(self, q0, targets, centers, gains, *, steps: int = TRACK_STEPS, tol_m: float = TRACK_TOL_M,
                    fade_of_reach: float = TRACK_FADE_OF_REACH, q_out, residual_out, locked_out, feet_out) -> None:
        """`track` for a block of B frames in one call, each frame from the one before: frame j solves
        targets[j] (n_legs, 3) with centers[j], gains[j] (n_joints,) from q_out[j − 1] (q0 (n_joints,)
        for j = 0) — exactly B chained `track` calls. Writes q_out (B, n_joints) (joints not in legs
        copied from q0), residual_out (B, n_legs), locked_out (B, n_legs, n_max) bool, feet_out
        (B, n_legs, 3), all preallocated and C-contiguous."""
        if not fade_of_reach > 0:
            raise ValueError("fade_of_reach must be > 0")
        nq, (L, _) = self._nq, self._nl
        c = np.ascontiguousarray
        targets = _checked(c(targets, dtype=_F64), np.shape(targets)[:1] + self._nl, "targets")
        B = targets.shape[0]
        if B == 0:
            raise ValueError("targets must hold at least one frame")
        q0 = _checked(c(q0, dtype=_F64), nq, "q0")
        centers = _checked(c(centers, dtype=_F64), (B,) + nq, "centers")
        gains = _checked(c(gains, dtype=_F64), (B,) + nq, "gains")
        for a, shape, dtype, name in ((q_out, (B,) + nq, _F64, "q_out"), (residual_out, (B, L), _F64, "residual_out"),
                                      (locked_out, (B,) + self._locked.shape, _BOOL, "locked_out"),
                                      (feet_out, (B, L, 3), _F64, "feet_out")):
            if not _out(a, shape, dtype, name).flags.c_contiguous:
                raise ValueError(f"{name} must be C-contiguous")
        steps, tol, fade = int(steps), float(tol_m), float(fade_of_reach)
        if self.backend == "numba":
            nb_track_block(q0, targets, centers, gains, self._factors, steps, tol, fade, self.joint_index,
                           self._jt, self._lt, self.base, q_out, residual_out, locked_out, feet_out,
                           self._wn, self._wm, self._wb)
        else:
            prev = q0
            for j in range(B):
                self._np_track(prev, targets[j], centers[j], gains[j], steps, tol, fade, q_out[j],
                               residual_out[j], locked_out[j], feet_out[j])
                prev = q_out[j]

    def _run(self, q, targets, centers, gains, steps, tol, fade, out, residual_out, locked_out, feet_out):
        nq, nl = self._nq, self._nl
        q = _checked(q, nq, "q")
        targets = _checked(targets, nl, "targets")
        centers = self.center if centers is None else _checked(centers, nq, "centers")
        gains = self.gain if gains is None else _checked(gains, nq, "gains")
        out = np.empty(nq) if out is None else _out(out, nq, _F64, "out")
        residual = self._residual if residual_out is None else _out(residual_out, nl[:1], _F64, "residual_out")
        locked = self._locked if locked_out is None else _out(locked_out, self._locked.shape, _BOOL, "locked_out")
        feet = self._feet if feet_out is None else _out(feet_out, nl, _F64, "feet_out")
        if self.backend == "numba":
            nb_track(q, targets, centers, gains, self._factors, steps, tol, fade, self.joint_index,
                     self._jt, self._lt, self.base, out, residual, locked, feet, self._wn, self._wm, self._wb)
        else:
            self._np_track(q, targets, centers, gains, steps, tol, fade, out, residual, locked, feet)
        return out

    def _np_track(self, q, targets, centers, gains, steps, tol, fade, out, residual, locked, feet):
        out[:] = q
        locked[:] = False
        for n, ls, ji in self.groups:
            dh, pr, base = self.dh[ls, :n], self.prismatic[ls, :n], self.base[ls]
            lo, hi, tg = self.lower[ls, :n], self.upper[ls, :n], targets[ls]
            cen, gain = centers[ji], gains[ji]
            ql = q[ji]
            active = np.ones(len(ls), dtype=bool)
            for it in range(steps + 1):
                if it == steps and fade == 0.0:
                    break
                F = np_frames(dh, pr, base, ql)
                err = tg - F[:, -1, :3, 3]
                e = np.sqrt(np.sum(err * err, axis=1))
                residual[ls] = np.where(active, e, residual[ls])
                feet[ls] = np.where(active[:, None], F[:, -1, :3, 3], feet[ls])
                active &= e > tol
                if it == steps or not active.any():
                    break
                f = np.minimum(1.0, e / (fade * self.reach[ls])) if fade > 0 else self._factors[ls]
                f = np.where(active, f, 1.0)      # settled legs are not applied: keep their solve regular
                dq, lk, _ = step_batch(np_jacobian(pr, F), ql, err, lo, hi, cen, gain if it == 0 else 0.0 * gain,
                                       self.scale[ls], f)
                ql = np.where(active[:, None], ql + dq, ql)
                if it == 0:
                    locked[ls, :n] = lk & active[:, None]
            out[ji] = ql
