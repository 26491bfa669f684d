"""The body's motion, computed ahead of the legs (paper fig. 13: body dynamics come first, then the
footholds that need the body's future poses).

`BodyModel` (an ABC) is what the engine asks of a body, whichever model it is, and what both share:
poses, progress along the path, the sections' height offsets (and their range over a cycle), the gait's
timing under the model, and the live changes (`shift_vertical`, `retime`, `restart`, `rewind`, `forget_before`).

`KinematicBody` follows the path at the commanded speed, facing its tangent, at the standing height
(the kinematic model of the paper's locomotion section). It answers `pose(k)` for any frame k, and
`poses(k0, n)` for a block: frames are computed on demand in blocks (`body_kernels`, compiled) and
kept, and frames before 0 extend the path backwards along its first tangent as if the figure had
always been walking (so legs start mid-stride without a jolt).
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

from ..compiled import body_kernels as bk
from .path import BodyPath

if TYPE_CHECKING:
    from ..figure.model import Dynamics, Figure
    from .gait import Gait
    from .schedule import Schedule

#: frames computed at a time when a body model runs ahead
CHUNK = 64


def planar_pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """(4, 4) pose with translation (x, y, z) and rotation yaw about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


class FrameStore:
    """Per-frame rows for frames base .. top - 1: `fields` name -> row shape. Rows are appended at the
    top; growing, truncating and compacting make new arrays, so views handed out keep their values."""

    def __init__(self, base: int = 0, **fields: tuple):
        self.base, self.n = int(base), 0
        self._shapes = fields
        self.arr = {k: np.empty((CHUNK,) + shape) for k, shape in fields.items()}

    @property
    def top(self) -> int:
        return self.base + self.n

    def append(self, m: int) -> dict[str, np.ndarray]:
        """Room for m more rows: {name: (m, ...) view of the new rows}, counted as filled."""
        cap = len(next(iter(self.arr.values())))
        if self.n + m > cap:
            new = max(2 * cap, self.n + m)
            self._copy(0, self.n, new)
        out = {k: a[self.n:self.n + m] for k, a in self.arr.items()}
        self.n += m
        return out

    def rows(self, name: str, k0: int, k1: int) -> np.ndarray:
        """View of rows of frames k0 .. k1 - 1 (all stored)."""
        if k0 < self.base or k1 > self.top:
            raise IndexError(f"frames {k0}..{k1 - 1} are not stored (frames {self.base}..{self.top - 1} are)")
        return self.arr[name][k0 - self.base:k1 - self.base]

    def pick(self, name: str, ks: np.ndarray) -> np.ndarray:
        """(m, ...) the rows of frames ks (m,) int, any order (all stored; a copy)."""
        if len(ks) and (ks.min() < self.base or ks.max() >= self.top):
            raise IndexError(f"frames {ks.min()}..{ks.max()} are not all stored "
                             f"(frames {self.base}..{self.top - 1} are)")
        return self.arr[name][ks - self.base]

    def row(self, name: str, k: int) -> np.ndarray:
        return self.rows(name, k, k + 1)[0]

    def truncate(self, k: int) -> None:
        """Forget frames k and later (new arrays: earlier views keep the old values)."""
        keep = min(max(int(k) - self.base, 0), self.n)
        self._copy(0, keep, max(CHUNK, keep))

    def drop_before(self, k: int) -> None:
        """Forget frames before k (compacted once they are at least half the rows)."""
        drop = min(max(int(k) - self.base, 0), self.n)
        if drop >= max(CHUNK, self.n // 2):
            self._copy(drop, self.n, max(CHUNK, 2 * (self.n - drop)))
            self.base += drop

    def _copy(self, a: int, b: int, cap: int) -> None:
        for k, arr in self.arr.items():
            new = np.empty((cap,) + self._shapes[k])
            new[:b - a] = arr[a:b]
            self.arr[k] = new
        self.n = b - a


class BodyModel(ABC):
    """What the engine asks of a body model (`KinematicBody`, `dynamics.DynamicBody`), and what both
    share: `pose(k)` and `poses(k0, n)` from the stored poses of frames ≥ 0 (`_poses`, filled at least
    CHUNK at a time from `_new_poses`) and, for frames before 0, `_pose_at_negative(k)` kept in
    `_before` (`prefetch` computes many at once, `_poses_at_negative`); `progress(k0, n)` from
    `_progress_rows`; `vertical_range` from `section_heights`; `retime`."""

    path: BodyPath
    _poses: FrameStore
    _before: dict[int, np.ndarray]

    @classmethod
    @abstractmethod
    def for_walk(cls, figure: Figure, dynamics: Dynamics, path: BodyPath, schedule: Schedule, dt_s: float,
                 height_m: float) -> BodyModel:
        """The model for `figure` walking `path` on `schedule`, `dt_s` per frame, standing at height_m."""

    @staticmethod
    @abstractmethod
    def timing(gait: Gait, figure: Figure, dynamics: Dynamics) -> Gait:
        """`gait` with the timing this model imposes on it (the dynamics' eq. 13), else unchanged."""

    @abstractmethod
    def _new_poses(self, k0: int, n: int) -> np.ndarray:
        """(n, 4, 4) the poses of frames k0 .. k0 + n - 1 (k0 the first not stored)."""

    @abstractmethod
    def _pose_at_negative(self, k: int) -> np.ndarray:
        """(4, 4) the pose at frame k < 0 (as if the figure had always walked)."""

    def _poses_at_negative(self, ks: np.ndarray) -> np.ndarray:
        """(n, 4, 4) `_pose_at_negative` at frames ks (n,) < 0 (a model computing them at once overrides it)."""
        return np.array([self._pose_at_negative(int(k)) for k in ks]).reshape(len(ks), 4, 4)

    def prefetch(self, ks) -> None:
        """Compute and store the poses of frames ks (any order, repeats) at once: those before 0 not stored
        yet in one `_poses_at_negative`, the others up to the last (`pose` then finds them all)."""
        ks = [int(k) for k in ks]
        new = sorted({k for k in ks if k < 0} - self._before.keys())
        if new:
            self._before.update(zip(new, self._poses_at_negative(np.array(new))))
        if any(k >= 0 for k in ks):
            self._ensure_poses(max(ks) + 1)

    @abstractmethod
    def _progress_rows(self, k0: int, k1: int) -> np.ndarray:
        """(k1 - k0,) the progress along the path (m, ≥ 0) of frames k0 .. k1 - 1, all ≥ 0."""

    @abstractmethod
    def section_heights(self, t_s: np.ndarray | float) -> np.ndarray:
        """(S,) each section's height offset from standing (m) at time t_s, or (n, S) at times (n,)."""

    @abstractmethod
    def shift_vertical(self, gait: Gait | None, anchor: float, t0: float, t1: float) -> None:
        """Cross-fade the sections' vertical motion to `gait`'s (its rhythm at `anchor`), or to the
        standing height for None, over [t0, t1] s."""

    @abstractmethod
    def restart(self, k: int, path: BodyPath, s_m: float = 0.0) -> None:
        """From frame k on walk `path`, on which the body is at arclength `s_m` at frame k (a live change of
        path: 0, it starts where the body is; a steered path's regrown window: where the body is on it)."""

    @abstractmethod
    def rewind(self, k: int) -> None:
        """Forget every prediction from frame k on (computed again on demand)."""

    @abstractmethod
    def forget_before(self, k: int) -> None:
        """Drop the stored frames before k (never asked for again)."""

    def _ensure_poses(self, k_end: int) -> None:
        """Store the poses of frames up to k_end - 1."""
        top = self._poses.top
        if k_end > top:
            n = max(k_end - top, CHUNK)
            new = self._new_poses(top, n)
            self._poses.append(n)["T"][:] = new

    def _pose_before(self, k: int) -> np.ndarray:
        T = self._before.get(k)
        if T is None:
            T = self._before[k] = self._pose_at_negative(k)
        return T

    def pose(self, k: int) -> np.ndarray:
        """(4, 4) the body's (root section's) pose at frame k (a stored array: do not modify it)."""
        k = int(k)
        if k < 0:
            return self._pose_before(k)
        self._ensure_poses(k + 1)
        return self._poses.row("T", k)

    def poses(self, k0: int, n: int) -> np.ndarray:
        """(n, 4, 4) poses of frames k0 .. k0 + n - 1 (a fresh array)."""
        k0, n = int(k0), int(n)
        out = np.empty((n, 4, 4))
        m = min(max(-k0, 0), n)                  # frames before 0
        for j in range(m):
            out[j] = self._pose_before(k0 + j)
        if m < n:
            self._ensure_poses(k0 + n)
            out[m:] = self._poses.rows("T", k0 + m, k0 + n)
        return out

    def poses_at(self, ks: np.ndarray) -> np.ndarray:
        """(m, 4, 4) `pose` at frames ks (m,), any order, repeats (a fresh array)."""
        ks = np.asarray(ks, dtype=int)
        out = np.empty((len(ks), 4, 4))
        if not len(ks):
            return out
        self._ensure_poses(int(ks.max()) + 1)
        if ks.min() >= 0:
            return self._poses.pick("T", ks)
        ahead = ks >= 0
        out[ahead] = self._poses.pick("T", ks[ahead])
        for j in np.flatnonzero(~ahead):
            out[j] = self._pose_before(int(ks[j]))
        return out

    def progress(self, k0: int, n: int) -> np.ndarray:
        """(n,) `progress_m` of frames k0 .. k0 + n - 1 (0 before frame 0)."""
        k0, n = int(k0), int(n)
        out = np.zeros(n)
        m = min(max(-k0, 0), n)
        if m < n:
            out[m:] = self._progress_rows(k0 + m, k0 + n)
        return out

    def vertical_range(self, t0_s: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(S,), (S,): the lowest and highest height offsets of each section over the period_s from t0_s."""
        z = self.section_heights(t0_s + np.linspace(0.0, period_s, 200, endpoint=False))     # (200, S)
        return z.min(axis=0), z.max(axis=0)

    def retime(self, k: int, path: BodyPath) -> None:
        """From frame k on walk `path`, the same path at a new speed (a live change of speed)."""
        self.path = path
        self.rewind(k)


class KinematicBody(BodyModel):
    """Body poses along `path` at `height_m`, `dt_s` per frame: `pose(k)` (4, 4), `poses(k0, n)`
    (n, 4, 4), `s_m(k)`, `progress(k0, n)`; its n_sections sections stay at their standing heights.
    `backend` ("numba", "numpy", None: numba when available) chooses its kernels (`body_kernels.kernels`)."""

    def __init__(self, path: BodyPath, dt_s: float, height_m: float, n_sections: int = 1,
                 backend: str | None = None):
        self.path = path
        self.kernels = bk.kernels(backend)               # "numba", "numpy" or None (body_kernels.kernels)
        self.dt = dt_s
        self.height = height_m
        self.n_sections = int(n_sections)
        self._s = FrameStore(0, s=())        # arclength of frames 0 .. ; kept from `forget_before` on
        self._s.append(1)["s"][0] = 0.0
        self._poses = FrameStore(0, T=(4, 4))
        self._before: dict[int, np.ndarray] = {}     # poses of frames before 0
        self._p0 = np.asarray(path.position(0.0), dtype=float)
        self._t0 = np.asarray(path.tangent(0.0), dtype=float)
        self._yaw0 = float(path.heading(0.0))
        self._v0 = float(path.speed(0.0))

    @classmethod
    def for_walk(cls, figure: Figure, dynamics: Dynamics, path: BodyPath, schedule: Schedule, dt_s: float,
                 height_m: float) -> KinematicBody:
        return cls(path, dt_s, height_m, len(figure.sections))

    @staticmethod
    def timing(gait: Gait, figure: Figure, dynamics: Dynamics) -> Gait:
        """The kinematic model takes the gait's timing as it is."""
        return gait

    def section_heights(self, t_s: np.ndarray | float) -> np.ndarray:
        """(S,) or (n, S) zeros: the sections do not bob."""
        return np.zeros(np.shape(t_s) + (self.n_sections,))

    def shift_vertical(self, gait: Gait | None, anchor: float, t0: float, t1: float) -> None:
        """Nothing to cross-fade: the sections do not bob."""

    def _ensure_s(self, k_end: int) -> None:
        top = self._s.top
        if k_end <= top:
            return
        tb = self.path.tables()
        if tb[0][4] == 0:
            self.path.speed(0.0)                 # raises: the path has no speed
        s0 = float(self._s.row("s", top - 1))
        out = self._s.append(max(k_end - top, CHUNK))["s"]
        self.kernels.kin_advance(tb[0], tb[5], tb[6], s0, float(self.dt), out)

    def s_m(self, k: int) -> float:
        """Arclength travelled at frame k (negative before frame 0)."""
        if k < 0:
            return k * self.dt * self._v0
        self._ensure_s(k + 1)
        return float(self._s.row("s", k))

    def _new_poses(self, top: int, n: int) -> np.ndarray:
        self._ensure_s(top + n)
        f = self.path.frames(self._s.rows("s", top, top + n))
        out = np.empty((n, 4, 4))
        self.kernels.planar_poses(f[:, 0].copy(), f[:, 1].copy(), np.full(n, float(self.height)),
                                  f[:, 4].copy(), np.zeros(n), out)
        return out

    def _pose_at_negative(self, k: int) -> np.ndarray:
        x, y = self._p0 + self.s_m(k) * self._t0          # the path extended back along its first tangent
        return planar_pose(x, y, self.height, self._yaw0)

    def rewind(self, k: int) -> None:
        """Forget the frames from k on (a live change of path or speed): computed again on demand.
        Frames already forgotten (`forget_before`) cannot be recomputed: k is at least the first kept."""
        k = max(int(k), self._s.base, self._poses.base)
        self._s.truncate(k + 1)
        self._poses.truncate(k)
        for j in [j for j in self._before if j >= k]:
            del self._before[j]

    def restart(self, k: int, path: BodyPath, s_m: float = 0.0) -> None:
        """From frame k on walk `path`, on which the body is at arclength `s_m` at frame k (a live change
        of path: 0, it starts where the body is)."""
        self.rewind(k)
        self.path = path
        self._s.rows("s", k, k + 1)[:] = s_m

    def forget_before(self, k: int) -> None:
        """Drop what frames before k stored (memory stays flat over long runs)."""
        self._s.drop_before(min(int(k), self._s.top - 1))
        self._poses.drop_before(min(int(k), self._poses.top))
        for j in [j for j in self._before if j < k]:
            del self._before[j]

    def progress_m(self, k: int) -> float:
        """Arclength along the path at frame k (0 before the start)."""
        return max(self.s_m(k), 0.0)

    def _progress_rows(self, k0: int, k1: int) -> np.ndarray:
        self._ensure_s(k1)
        return np.maximum(self._s.rows("s", k0, k1), 0.0)

    def compose(self, p: np.ndarray, yaw: np.ndarray, heights: np.ndarray) -> np.ndarray:
        """(n, 4, 4) poses at positions p (n, 2) and yaws (n,) at the standing height (`heights` (n, S)
        ignored: the sections do not bob)."""
        return np.array([planar_pose(x, y, self.height, a) for (x, y), a in zip(p, yaw)]).reshape(-1, 4, 4)

    def resumed_at(self, k: int, path: BodyPath, s_m: float) -> KinematicBody:
        """A copy walking `path` again from frame k at s_m along it (after a stop,
        poda_hw.locomotion.stance), with stores of its own from frame k; this model is left as it was
        (it still answers the frames before the stop)."""
        new = copy.copy(self)
        new.path, new._before = path, {}
        new._s = FrameStore(k, s=())
        new._s.append(1)["s"][0] = float(s_m)
        new._poses = FrameStore(k, T=(4, 4))
        return new
