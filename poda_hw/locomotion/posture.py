"""Postures: named poses of a standing figure (`[postures.NAME]`, docs/config.md) and the moves
between them.

A posture is the body's pose relative to where it stands — a height offset, pitch and roll about
the root section's origin — and joint angles by name. A leg with none of its joints given keeps its
foot planted where it stands: its joints come from the IK of eq. 6 (pseudoinverse with its centre
angles) for that foot under the moved body, frame by frame — a leg with a sole by the sole task
instead, its foot there and its sole as it stood (level, in the position task's null space:
`limb.sole`). Every other joint goes from where it is
to the posture's angle (or stays, when the posture does not name it).

A move runs along one geometric path — the body offset and the free joints interpolated in a
parameter u ∈ [0, 1], the planted legs following by IK — timed by u = smoothstep(t / T). Its joint
velocities are dq/du · du/dt, so T is the least time that keeps every joint under its speed limit:
T = 1.5 · max_j max_u |dq_j/du| / ω_j (1.5 the smoothstep's peak slope), sampled on MOVE_SAMPLES
points with a MOVE_MARGIN to spare. A move asked to be faster is lengthened to that T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..compiled import backend as _backend
from ..compiled.descent_kernels import LegDescent
from ..compiled.leg_kernels import LegSolver
from ..compiled.sole_kernels import SoleSolver
from ..errors import PodaError
from ..figure.model import Figure, Posture

#: points along a move's path where its joint speeds (and the feet's heights) are checked
MOVE_SAMPLES = 64
#: a move's speed is this fraction under the joints' limits (the sampling's spare)
MOVE_MARGIN = 0.85
#: a move's frames solved at once at least (`Move.at`: the move to its end, or this many, the held pose after it)
MOVE_CHUNK = 64
#: no move is shorter than this (s)
MIN_MOVE_S = 0.1
#: a joint changing more than JUMP_RAD over one sample interval is looked at closer: the interval is
#: split in JUMP_SPLIT, at most JUMP_CHECKS intervals a move (`Poser._jump`)
JUMP_RAD = 0.05
JUMP_SPLIT = 8
JUMP_CHECKS = 4
#: points where the loader checks a posture's move from standing: its ends (the engine checks the
#: whole move, jumps too, at MOVE_SAMPLES when it is asked for)
LOAD_SAMPLES = 2
#: the sole task's iterations at most (it stops once met): a move's samples, and the loader's check
#: from standing straight to the posture, are further apart than a walk's frames
POSE_SOLE_ITERATIONS = 30
#: a planted leg's IK (`ik._descend`, eq. 6): its tolerance (m) and iterations at most, from the sample before
POSE_IK_TOL_M = 1e-8
POSE_IK_ITERATIONS = 50
#: a planted foot farther than this from its place is out of reach (m)
REACH_TOL_M = 1e-4
#: a foot may go this far below the ground (m)
GROUND_TOL_M = 1e-4


def loaded_backend() -> str | None:
    """The back end for a small check: the switch's (None) when this process has the kernels already, else
    "numpy" — the figure loader's posture checks need no numba import for themselves."""
    return None if _backend.compiled() else "numpy"


def body_offset(height_m: float, pitch_rad: float, roll_rad: float) -> np.ndarray:
    """(4, 4) the body moved up by height_m, pitched about its y axis (nose down for pitch > 0, x
    forward, y left) and rolled about its x axis (the right side down for roll > 0)."""
    cp, sp, cr, sr = math.cos(pitch_rad), math.sin(pitch_rad), math.cos(roll_rad), math.sin(roll_rad)
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    T = np.eye(4)
    T[:3, :3] = Ry @ Rx
    T[2, 3] = height_m
    return T


def body_offsets(offsets: np.ndarray) -> np.ndarray:
    """(K, 4, 4) `body_offset` of each row (height, pitch, roll) of offsets (K, 3): rotation Ry · Rx written
    out."""
    offsets = np.asarray(offsets, dtype=float).reshape(-1, 3)
    cp, sp, cr, sr = np.cos(offsets[:, 1]), np.sin(offsets[:, 1]), np.cos(offsets[:, 2]), np.sin(offsets[:, 2])
    T = np.zeros((len(offsets), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2] = cp, sp * sr, sp * cr
    T[:, 1, 1], T[:, 1, 2] = cr, -sr
    T[:, 2, 0], T[:, 2, 1], T[:, 2, 2], T[:, 2, 3] = -sp, cp * sr, cp * cr, offsets[:, 0]
    T[:, 3, 3] = 1.0
    return T


@dataclass(frozen=True)
class Pose:
    """Where a standing figure is: `offset` (3,) height (m), pitch, roll (rad) of the body from its
    rest pose, `q` (n_joints,), `planted` (n_legs,) which legs' feet are on their places."""

    offset: np.ndarray
    q: np.ndarray
    planted: np.ndarray


class Poser:
    """The posture solver of `figure` standing with its planted feet at `feet_root` (n_legs, 3) in the
    frame of the body at rest (its root section standing), at joints q_stand (default the standing
    pose). A planted leg with a sole (`sole_m`) also keeps its sole as it stands at q_stand (level, its
    heading) — `soles_root` {leg: (3, 3)} in the same frame —, solved in the null space of its foot's
    position (`limb.sole`, docs/locomotion.md *Soles*) by `soles` (the engine's compiled task, a
    `SoleSolver` of the figure's sole legs) or, without it, by a `SoleSolver` of its own.

    The other planted legs are solved by `ik._descend` (eq. 6 with the centre angles: `solve_ik` without
    restarts) on the compiled descent (`compiled.descent_kernels.LegDescent.follow`) of the soles' solver
    (without `soles`, a `LegSolver` of the figure's own on `backend`, `LegSolver`'s choice): every sample of
    a path for every planted leg in one call, each sample from the one before."""

    def __init__(self, figure: Figure, feet_root: np.ndarray, q_stand: np.ndarray | None = None,
                 soles: SoleSolver | None = None, backend: str | None = None):
        self.figure, self.legs = figure, figure.legs
        self.feet_root = np.asarray(feet_root, dtype=float)
        self.radius = np.array([c.foot_radius_m for c in self.legs])
        q0 = figure.reference_q if q_stand is None else np.asarray(q_stand, dtype=float)
        sections = figure.section_poses(q0)
        self.soles_root = {i: sections[c.parent][:3, :3] @ c.forward(figure.q_of(q0, c.name))[:3, :3]
                           for i, c in enumerate(self.legs) if c.sole_m is not None}
        solver = soles.solver if soles is not None else LegSolver(figure, backend)
        self._solver, self._descent = solver, LegDescent(solver)
        self._soles = soles if soles is not None else SoleSolver(solver, sorted(self.soles_root))
        self._one_section = all(c.parent == figure.root.name for c in self.legs)
        #: the joints the sections' poses depend on (the chains carrying a section: the PODA animal's spine)
        self._carriers = np.concatenate([np.arange(figure.slices[c.name].start, figure.slices[c.name].stop)
                                         for c in figure.chains if c.child is not None] or [np.zeros(0, int)])

    @classmethod
    def standing(cls, figure: Figure, q_stand: np.ndarray | None = None, soles: SoleSolver | None = None,
                 backend: str | None = None) -> Poser:
        """The poser of `figure` with its feet planted where they are at q_stand (default the standing pose),
        the body at rest."""
        poser = cls(figure, np.zeros((len(figure.legs), 3)), q_stand, soles, backend)
        poser.feet_root = poser.feet(np.zeros(3), figure.reference_q if q_stand is None else q_stand)
        return poser

    def target(self, posture: Posture, start: Pose) -> Pose:
        """The pose `posture` names, reached from `start`: its joints set, the rest as at start."""
        q = start.q.copy()
        for j, v in posture.joints.items():
            q[j] = v
        planted = start.planted & posture.planted
        return Pose(np.array([posture.height_m, posture.pitch_rad, posture.roll_rad]), q, planted)

    def solve(self, offset: np.ndarray, q_free: np.ndarray, planted: np.ndarray, q_from: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """The joints at a body offset (3,) with the joints q_free (n_joints,) for every unplanted leg
        and other chain, each planted leg solved for its place from q_from: (q, residual (n_legs,))."""
        q, residual = self.solve_paths(np.asarray(offset, dtype=float)[None, None], q_free[None, None], planted,
                                        q_from[None])
        return q[0, 0], residual[0, 0]

    def solve_paths(self, offsets: np.ndarray, q_free: np.ndarray, planted: np.ndarray, q_from: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        """`solve` along M paths of S samples at once: body offsets (M, S, 3), free joints q_free (M, S,
        n_joints); path m's planted legs solved from q_from[m] (n_joints,) for its first sample, from the
        sample before for the others. Returns q (M, S, n_joints) and residual (M, S, n_legs)."""
        M, S, nj = q_free.shape
        L = len(self.legs)
        sections = self._leg_sections(offsets.reshape(M * S, 3), q_free.reshape(M * S, nj))   # (M·S, L, 4, 4)
        R, t = sections[..., :3, :3], sections[..., :3, 3]
        targets = np.einsum("klji,klj->kli", R, self.feet_root - t)                          # (M·S, L, 3)
        q = np.array(q_free, dtype=float)
        residual = np.zeros((M, S, L))
        ji = self._solver.joint_index
        ik = [i for i in range(L) if planted[i] and i not in self.soles_root]
        if ik:
            pad = np.concatenate([q_from, np.zeros((M, 1))], axis=1)        # joint index −1: padding
            tg = targets.reshape(M, S, L, 3)[:, :, ik].transpose(0, 2, 1, 3).reshape(M * len(ik), S, 3)
            qo, r = self._descent.follow(np.tile(ik, M), tg, pad[:, ji[ik]].reshape(M * len(ik), -1),
                                         POSE_IK_TOL_M, POSE_IK_ITERATIONS)
            qo, r = qo.reshape(M, len(ik), S, -1), r.reshape(M, len(ik), S)
            for k, i in enumerate(ik):
                n = self.legs[i].n
                q[:, :, ji[i, :n]] = qo[:, k, :, :n]
                residual[:, :, i] = r[:, k]
        held = [i for i in range(L) if planted[i] and i in self.soles_root]
        if held:                               # the foot and its sole at once, from where it was
            Rs = R.reshape(M, S, L, 3, 3)
            for m in range(M):
                for i in held:
                    q[m, 0, self.figure.slices[self.legs[i].name]] = q_from[m, self.figure.slices[self.legs[i].name]]
                want = np.stack([Rs[m, :, i].swapaxes(1, 2) @ self.soles_root[i] for i in held], axis=1)
                self._soles.hold(q[m], targets.reshape(M, S, L, 3)[m], want, POSE_SOLE_ITERATIONS,
                                 legs=np.array(held), chained=True)
                for s in range(S):
                    feet = self._solver.feet(q[m, s])
                    residual[m, s, held] = np.linalg.norm(targets[m * S + s, held] - feet[held], axis=1)
        return q, residual

    def _leg_sections(self, offsets: np.ndarray, qs: np.ndarray) -> np.ndarray:
        """(K, n_legs, 4, 4) each leg's section in the frame of the body at rest, at body offsets (K, 3) and
        joints qs (K, n_joints)."""
        B = body_offsets(offsets)
        if self._one_section:                  # every leg on the root section: the body's pose
            return np.repeat(B[:, None], len(self.legs), axis=1)
        out = np.empty((len(offsets), len(self.legs), 4, 4))
        seen: dict[bytes, np.ndarray] = {}     # along a move the carriers' joints often stay: posed once
        for k in range(len(offsets)):
            key = qs[k][self._carriers].tobytes()
            if key not in seen:
                sections = self.figure.section_poses(qs[k])
                seen[key] = np.stack([sections[c.parent] for c in self.legs])
            out[k] = B[k] @ seen[key]
        return out

    def feet(self, offset: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(n_legs, 3) the feet in the frame of the body at rest at a body offset and joints q."""
        return self._feet_path(np.asarray(offset, dtype=float)[None], np.asarray(q, dtype=float)[None])[0]

    def _feet_path(self, offsets: np.ndarray, qs: np.ndarray) -> np.ndarray:
        """(K, n_legs, 3) the feet in the frame of the body at rest at body offsets (K, 3) and joints qs
        (K, n_joints)."""
        sections = self._leg_sections(offsets, qs)
        local = np.stack([self._solver.feet(q) for q in qs])                                # (K, L, 3)
        return np.einsum("klij,klj->kli", sections[..., :3, :3], local) + sections[..., :3, 3]

    def path(self, a: Pose, b: Pose, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The move from a to b at u = 0, 1/(n − 1), … 1 (n,): offsets (n, 3), joints (n, n_joints),
        planted legs' residuals (n, n_legs). A leg planted at both ends stays planted; any other joint
        is interpolated."""
        planted = a.planted & b.planted
        u = np.linspace(0.0, 1.0, n)
        offsets = a.offset + u[:, None] * (b.offset - a.offset)
        qs, res = np.empty((n, len(a.q))), np.zeros((n, len(self.legs)))
        qs[0] = a.q                                      # u = 0: where the move starts
        if n > 1:
            q, r = self.solve_paths(offsets[None, 1:], (a.q + u[1:, None] * (b.q - a.q))[None], planted, a.q[None])
            qs[1:], res[1:] = q[0], r[0]
        return offsets, qs, res

    def check(self, a: Pose, b: Pose, name: str, speed_rad_s: np.ndarray | None = None,
              samples: int = MOVE_SAMPLES) -> float:
        """Refuse (PodaError) a move from a to b that a planted foot cannot follow, that puts a foot
        under the ground or a joint outside its limits, or along which the IK jumps from one solution
        to another (`_jump`: no duration would keep that joint under its speed limit). Returns
        the move's least duration (s) under speed_rad_s (n_joints,) (module doc), 0 without."""
        offsets, qs, res = self.path(a, b, samples)
        legs = [c.name for c in self.legs]
        worst = np.unravel_index(np.argmax(res), res.shape)
        if res[worst] > REACH_TOL_M:
            raise PodaError(f"posture {name}: leg {legs[worst[1]]} cannot keep its foot planted "
                            f"(closest {res[worst] * 1e3:.1f} mm away): the body pose is out of reach")
        fig = self.figure
        if np.any(qs < fig.lower - 1e-9) or np.any(qs > fig.upper + 1e-9):
            j = int(np.argmax(np.maximum(fig.lower - qs, qs - fig.upper).max(axis=0)))
            raise PodaError(f"posture {name}: joint {fig.joint_names[j]} leaves its limits on the way")
        ground = float(np.min(self.feet_root[:, 2] - self.radius))
        for low in self._feet_path(offsets, qs)[..., 2] - self.radius - ground:
            if np.min(low) < -GROUND_TOL_M:
                i = int(np.argmin(low))
                raise PodaError(f"posture {name}: the foot of leg {legs[i]} would go "
                                f"{-low[i] * 1e3:.1f} mm below the ground")
        jumping = self._jump(a, b, qs, samples) if samples > 2 else None
        if jumping is not None:
            raise PodaError(f"posture {name}: joint {fig.joint_names[jumping]} would jump (the IK changes "
                            f"solution on the way): try a posture nearer the standing one")
        return 0.0 if speed_rad_s is None else _least_s(qs, speed_rad_s)

    def _jump(self, a: Pose, b: Pose, qs: np.ndarray, samples: int) -> int | None:
        """The joint that jumps along the path qs (samples, n_joints) from a to b, or None: over the
        JUMP_CHECKS intervals where a joint changes most (above JUMP_RAD), the path is solved again at
        JUMP_SPLIT points; a smooth path's change shrinks with the interval, a jump's stays in one."""
        step = np.abs(np.diff(qs, axis=0))                                   # (samples − 1, n_joints)
        worst = [int(i) for i in np.argsort(step.max(axis=1))[::-1][:JUMP_CHECKS] if step[i].max() > JUMP_RAD]
        if not worst:
            return None
        # every interval looked at solved at once (M = len(worst) paths of JUMP_SPLIT samples), judged in order
        u = (np.array(worst)[:, None] + np.arange(1, JUMP_SPLIT + 1) / JUMP_SPLIT) / (samples - 1)
        sub, _ = self.solve_paths(a.offset + u[..., None] * (b.offset - a.offset), a.q + u[..., None] * (b.q - a.q),
                                   a.planted & b.planted, qs[worst])
        for m, i in enumerate(worst):
            moved = np.abs(np.diff(np.concatenate([qs[i][None], sub[m]]), axis=0)).max(axis=0)
            ratio = np.where(step[i] > JUMP_RAD, moved / np.maximum(step[i], 1e-12), 0.0)
            if ratio.max() > 0.5:
                return int(np.argmax(ratio))
        return None

    def duration_s(self, a: Pose, b: Pose, speed_rad_s: np.ndarray) -> float:
        """The move's least duration (s) under the joints' speed limits, unchecked (module doc)."""
        return _least_s(self.path(a, b, MOVE_SAMPLES)[1], speed_rad_s)


def _least_s(qs: np.ndarray, speed_rad_s: np.ndarray) -> float:
    """T = 1.5 · max_j max_u |dq_j/du| / ω_j / MOVE_MARGIN for joints qs (samples, n_joints) along u."""
    dq_du = np.abs(np.diff(qs, axis=0)).max(axis=0) * (len(qs) - 1)
    return max(MIN_MOVE_S, 1.5 * float(np.max(dq_du / speed_rad_s)) / MOVE_MARGIN)


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class Move:
    """A move from frame `k0` over `n` frames from pose a to b (then holding b): `at(k)` gives the
    body offset (3,), joints (n_joints,) and the planted legs (n_legs,) at frame k; solved frame by
    frame from the frame before (so planted feet stay exact) — frames asked in order many at once
    (`Poser.solve_paths`): the move to its end, or MOVE_CHUNK frames, whichever is more."""

    def __init__(self, poser: Poser, a: Pose, b: Pose, k0: int, n: int, name: str | None):
        self.poser, self.a, self.b, self.k0, self.n, self.name = poser, a, b, int(k0), max(int(n), 1), name
        self.planted = a.planted & b.planted
        self._k, self._q = self.k0 - 1, a.q.copy()
        #: frames self._ahead_k … solved ahead (m, n_joints), each from the one before
        self._ahead_k, self._ahead = self.k0, np.zeros((0, len(a.q)))

    @property
    def k_end(self) -> int:
        """The first frame at b."""
        return self.k0 + self.n

    def _u(self, k):
        """The path's parameter u at frames k (an int or an array of them): smoothstep((k − k0) / n)."""
        return smoothstep((k - self.k0) / self.n)

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The move at frame k (≥ k0, asked in order; a frame asked again is solved again)."""
        u = float(self._u(k))
        offset = self.a.offset + u * (self.b.offset - self.a.offset)
        if k != self._k + 1 or not self._ahead_k <= k < self._ahead_k + len(self._ahead):
            ks = np.arange(k, max(self.k_end + 1, k + MOVE_CHUNK))      # from the frame before (or asked again)
            us = self._u(ks)[:, None]
            q_free = self.a.q + us * (self.b.q - self.a.q)
            qs, _ = self.poser.solve_paths((self.a.offset + us * (self.b.offset - self.a.offset))[None],
                                           q_free[None], self.planted, self._q[None])
            self._ahead_k, self._ahead = k, qs[0]
        q = self._ahead[k - self._ahead_k].copy()
        self._k, self._q = k, q
        planted = self.planted if k < self.k_end else self.b.planted
        return offset, q, planted
