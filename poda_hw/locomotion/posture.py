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

from ..compiled.sole_kernels import SoleSolver
from ..errors import PodaError
from ..figure.model import Figure, Posture
from ..limb.ik import solve_ik
from ..limb.sole import hold_sole

#: points along a move's path where its joint speeds (and the feet's heights) are checked
MOVE_SAMPLES = 64
#: a move's speed is this fraction under the joints' limits (the sampling's spare)
MOVE_MARGIN = 0.85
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
#: a planted foot farther than this from its place is out of reach (m)
REACH_TOL_M = 1e-4
#: a foot may go this far below the ground (m)
GROUND_TOL_M = 1e-4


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
    `SoleSolver` of the figure's sole legs) or, without it, by NumPy's `hold_sole`."""

    def __init__(self, figure: Figure, feet_root: np.ndarray, q_stand: np.ndarray | None = None,
                 soles: SoleSolver | None = None):
        self.figure, self.legs = figure, figure.legs
        self.feet_root = np.asarray(feet_root, dtype=float)
        self.radius = np.array([c.foot_radius_m for c in self.legs])
        q0 = figure.reference_q if q_stand is None else np.asarray(q_stand, dtype=float)
        sections = figure.section_poses(q0)
        self.soles_root = {i: sections[c.parent][:3, :3] @ c.forward(figure.q_of(q0, c.name))[:3, :3]
                           for i, c in enumerate(self.legs) if c.sole_m is not None}
        self._soles = soles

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
        fig = self.figure
        q = q_free.copy()
        B = body_offset(*offset)
        sections = fig.section_poses(q)
        residual = np.zeros(len(self.legs))
        targets = np.zeros((len(self.legs), 3))
        want = {}
        for i, c in enumerate(self.legs):
            if not planted[i]:
                continue
            sl = fig.slices[c.name]
            S = B @ sections[c.parent]
            targets[i] = S[:3, :3].T @ (self.feet_root[i] - S[:3, 3])
            if i in self.soles_root:           # the foot and its sole at once, from where it was
                q[sl] = q_from[sl]
                want[i] = S[:3, :3].T @ self.soles_root[i]
            else:
                q[sl], residual[i] = solve_ik(c, targets[i], q_from[sl], tol=1e-8, max_iter=50, restarts=0)
        if want:
            self._hold_soles(q, targets, want)
            for i in want:
                c = self.legs[i]
                residual[i] = float(np.linalg.norm(targets[i] - c.position(q[fig.slices[c.name]])))
        return q, residual

    def _hold_soles(self, q: np.ndarray, targets: np.ndarray, want: dict[int, np.ndarray]) -> None:
        """Hold the soles of the legs in `want` {leg: (3, 3) its end frame's orientation in its section}
        at their feet's targets (n_legs, 3), in q (n_joints,) in place."""
        fig = self.figure
        if self._soles is None:
            for i, R in want.items():
                sl = fig.slices[self.legs[i].name]
                q[sl] = hold_sole(self.legs[i], q[sl][None], targets[i][None], R[None], POSE_SOLE_ITERATIONS)[0][0]
            return
        legs = [int(i) for i in self._soles.legs]
        R_all = np.empty((1, len(legs), 3, 3))
        t_all = targets[None].copy()
        for s, i in enumerate(legs):
            if i in want:
                R_all[0, s] = want[i]
            else:                              # a sole leg not planted: held where it is (nothing to do)
                F = self.legs[i].forward(q[fig.slices[self.legs[i].name]])
                R_all[0, s], t_all[0, i] = F[:3, :3], F[:3, 3]
        q2 = q[None].copy()
        self._soles.hold(q2, t_all, R_all, POSE_SOLE_ITERATIONS)
        q[:] = q2[0]

    def feet(self, offset: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(n_legs, 3) the feet in the frame of the body at rest at a body offset and joints q."""
        fig = self.figure
        B = body_offset(*offset)
        sections = fig.section_poses(q)
        out = np.empty((len(self.legs), 3))
        for i, c in enumerate(self.legs):
            S = B @ sections[c.parent]
            out[i] = S[:3, :3] @ c.position(q[fig.slices[c.name]]) + S[:3, 3]
        return out

    def path(self, a: Pose, b: Pose, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The move from a to b at u = 0, 1/(n − 1), … 1 (n,): offsets (n, 3), joints (n, n_joints),
        planted legs' residuals (n, n_legs). A leg planted at both ends stays planted; any other joint
        is interpolated."""
        planted = a.planted & b.planted
        u = np.linspace(0.0, 1.0, n)
        offsets = a.offset + u[:, None] * (b.offset - a.offset)
        qs, res = np.empty((n, len(a.q))), np.empty((n, len(self.legs)))
        q = qs[0] = a.q                                  # u = 0: where the move starts
        res[0] = 0.0
        for j in range(1, n):
            q, res[j] = self.solve(offsets[j], a.q + u[j] * (b.q - a.q), planted, q)
            qs[j] = q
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
        for o, q in zip(offsets, qs):
            low = self.feet(o, q)[:, 2] - self.radius - ground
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
        planted = a.planted & b.planted
        for i in np.argsort(step.max(axis=1))[::-1][:JUMP_CHECKS]:
            if step[i].max() <= JUMP_RAD:
                break
            q, sub = qs[i], []
            for u in (i + np.arange(1, JUMP_SPLIT + 1) / JUMP_SPLIT) / (samples - 1):
                q_new, _ = self.solve(a.offset + u * (b.offset - a.offset), a.q + u * (b.q - a.q), planted, q)
                sub.append(np.abs(q_new - q))
                q = q_new
            ratio = np.where(step[i] > JUMP_RAD, np.max(sub, axis=0) / np.maximum(step[i], 1e-12), 0.0)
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
    frame from the frame before (so planted feet stay exact)."""

    def __init__(self, poser: Poser, a: Pose, b: Pose, k0: int, n: int, name: str | None):
        self.poser, self.a, self.b, self.k0, self.n, self.name = poser, a, b, int(k0), max(int(n), 1), name
        self.planted = a.planted & b.planted
        self._k, self._q = self.k0 - 1, a.q.copy()

    @property
    def k_end(self) -> int:
        """The first frame at b."""
        return self.k0 + self.n

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The move at frame k (≥ k0, asked in order; a frame asked again is solved again)."""
        u = float(smoothstep((k - self.k0) / self.n))
        offset = self.a.offset + u * (self.b.offset - self.a.offset)
        q, _ = self.poser.solve(offset, self.a.q + u * (self.b.q - self.a.q), self.planted, self._q)
        self._k, self._q = k, q
        planted = self.planted if k < self.k_end else self.b.planted
        return offset, q, planted
