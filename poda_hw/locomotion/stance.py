"""The controlled stop and the walk off again (issue 14): a body model that brakes, stands, and hands
the body back to its walking model.

A stop at frame k0 (`Engine.stop`):
1. the body brakes. Its speed falls each frame by at most the legs' force limit (eq. 14–15 with a
   desired velocity of zero): a_k = min(½ Σ_all F_max, Σ_supporting F_max) / m — half the legs'
   limit is what PODA's dynamics brakes with at an open path's end; none in flight. The kinematic
   model brakes at the same stated rate (its figure's [dynamics] force limit), along its path. Under
   the dynamics the yaw rate falls in proportion to the speed (the body keeps the curvature it had:
   on a circle it stops on the circle);
2. the vertical bounce (the eq. 12–13 superposition) fades (smoothstep) to the standing height over
   max(the braking, FADE_PERIODS gait periods): from t_rest the body is at rest;
3. each leg finishes the first step that lifts off after k0 whose next mid-stance is at or after
   t_rest, so its foothold (eq. 11 with the body at rest) is its reference position under the stopped
   body, and then stays in support (`Schedule.hold`).

A start at frame k1 (`Engine.start`, at the earliest once settled): the schedule resumes in the legs'
rhythm (`Schedule.resume`), a copy of the walking model starts again at rest where the stance left
it (the model it copies keeps answering the frames before the stop: a connector's bend looks back) — under
the dynamics it accelerates itself under eq. 14; the kinematic model ramps up at the braking rate —
and the bounce fades back in over FADE_PERIODS periods.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .body import BodyModel, KinematicBody
from .dynamics import DynamicBody
from .gait import Gait

#: the bounce fades out (a stop) and in (a start) over at least this many gait periods
FADE_PERIODS = 1.0
#: a stop or start ramp longer than this many gait periods gives up braking (no support to brake with)
MAX_RAMP_PERIODS = 50

#: (k, n) → (n,) the legs' braking limit (m/s²) at frames k … k + n − 1
Braking = Callable[[int, int], np.ndarray]


def braking_limit(f_max: np.ndarray, mass_kg: float, support: np.ndarray) -> np.ndarray:
    """(n,) m/s²: min(½ Σ_all F_max, Σ_supporting F_max) / m for support (n, L) and f_max (L,) N."""
    return np.minimum(0.5 * float(np.sum(f_max)), support.astype(float) @ f_max) / mass_kg


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


class StanceBody(BodyModel):
    """The body from a stop at frame `k0` on: `source` (the body model walking until then) before k0,
    then braking and standing, then — after `resume(k1, ...)` — `walking` again (a copy of the walking
    model started at rest, so the source still answers the frames before the stop). `braking` the
    legs' braking limit, `period_s` the gait period (the fades)."""

    def __init__(self, source: BodyModel, walking: KinematicBody | DynamicBody, k0: int, dt_s: float,
                 braking: Braking, period_s: float):
        self.source, self.walking = source, walking
        self.path = source.path
        self.k0, self.dt, self.period_s = int(k0), float(dt_s), float(period_s)
        self._braking = braking
        T0, Tm = source.pose(k0), source.pose(k0 - 1)
        v0 = (T0[:2, 3] - Tm[:2, 3]) / dt_s
        w0 = math.remainder(_yaw(T0) - _yaw(Tm), 2 * math.pi) / dt_s
        s0 = float(source.progress(k0, 1)[0])
        if isinstance(walking, KinematicBody):
            s = self._speed_ramp(float(np.hypot(*v0)), s0, k0, None)[1]
            self._p, self._yaw = self._on_path(s)
        else:
            self._p, self._yaw, s = self._brake(T0[:2, 3].copy(), _yaw(T0), v0, w0, s0)
        self._s = s                                       # frames k0 … k0 + len − 1, then at rest
        self.t0 = k0 * dt_s
        self.fade_s = max((len(s) - 1) * dt_s, FADE_PERIODS * period_s)
        #: from t_rest the body is at rest at its standing height
        self.t_rest = self.t0 + self.fade_s
        #: when every leg is planted at its reference too (set by the engine from the schedule's hold)
        self.t_settled = self.t_rest
        self.s_resume = float(s[-1])                      # where the walk goes on along `path`
        self.k1: int | None = None                        # the frame the walk starts again
        self.k_walk: int | None = None                    # from it the walking model's poses (after a ramp)
        self._ramp_p, self._ramp_yaw, self._ramp_s = np.zeros((0, 2)), np.zeros(0), np.zeros(0)

    @classmethod
    def for_walk(cls, figure, dynamics, path, schedule, dt_s, height_m) -> StanceBody:
        raise TypeError("a stance wraps a walking body model: StanceBody(source, walking, k0, ...)")

    @staticmethod
    def timing(gait: Gait, figure, dynamics) -> Gait:
        """A stance times no gait: the engine's walking model does."""
        return gait

    # -- the braking ----------------------------------------------------------------------------
    def _limit_frames(self) -> int:
        return int(math.ceil(MAX_RAMP_PERIODS * self.period_s / self.dt))

    def _brake(self, p: np.ndarray, yaw: float, v0: np.ndarray, w0: float, s: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Under the dynamics: (m, 2) positions, (m,) yaws and progress from frame k0 until at rest —
        the speed falls by the braking limit a frame (its direction turning with the yaw), the yaw rate
        with it (with no speed, over half a period)."""
        speed0 = speed = float(np.hypot(*v0))
        theta = math.atan2(v0[1], v0[0]) if speed > 1e-12 else yaw
        w = w0
        ps, yaws, ss = [p.copy()], [yaw], [s]
        a = self._braking(self.k0, 64)
        j = 0
        while (speed > 0.0 or w != 0.0) and j < self._limit_frames():
            if j % 64 == 0 and j:
                a = self._braking(self.k0 + j, 64)
            new = max(speed - float(a[j % 64]) * self.dt, 0.0)
            if speed0 > 1e-9:
                w_new = w0 * new / speed0
            else:
                w_new = w0 * max(0.0, 1.0 - (j + 1) * self.dt / (0.5 * self.period_s))
            dyaw = 0.5 * (w + w_new) * self.dt
            ds = 0.5 * (speed + new) * self.dt
            p = p + ds * np.array([math.cos(theta + 0.5 * dyaw), math.sin(theta + 0.5 * dyaw)])
            theta += dyaw
            yaw += dyaw
            s += ds
            speed, w = new, w_new
            ps.append(p)
            yaws.append(yaw)
            ss.append(s)
            j += 1
        return np.array(ps), np.array(yaws), np.array(ss)

    def _speed_ramp(self, speed: float, s: float, k: int, rate_mps2: float | None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Speeds and progress (m,) from frame k (row 0 the state given) until the speed reaches its
        goal: 0 when rate_mps2 is None (braking), else the path's speed at rate_mps2 (a start) —
        changing by at most the braking limit a frame."""
        vs, ss = [speed], [s]
        a = self._braking(k, 64)
        j = 0
        while j < self._limit_frames():
            goal = 0.0 if rate_mps2 is None else float(self.path.speed(s))
            if abs(speed - goal) <= 1e-12:
                break
            if j % 64 == 0 and j:
                a = self._braking(k + j, 64)
            step = float(a[j % 64]) if rate_mps2 is None else min(float(a[j % 64]), rate_mps2)
            new = max(speed - step * self.dt, goal) if speed > goal else min(speed + step * self.dt, goal)
            s += 0.5 * (speed + new) * self.dt
            speed = new
            vs.append(speed)
            ss.append(s)
            j += 1
        return np.array(vs), np.array(ss)

    def _on_path(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f = self.path.frames(s)
        return f[:, :2].copy(), np.unwrap(f[:, 4])

    # -- walking again --------------------------------------------------------------------------
    def resume(self, k1: int, ramp_s: float, committed: Callable[[int], np.ndarray]) -> None:
        """Walk again from frame k1 (≥ the stance at rest) on `path` from `s_resume`: the speed ramps
        up to the path's over ramp_s (s, at most the braking limit), then `walking` takes over (at
        the ramp's speed and turn); committed(k) (L,) each leg's last mid-stance before frame k (the
        dynamics' turn commits)."""
        self.k1 = int(k1)
        w = self.walking
        goal = float(self.path.speed(self.s_resume))
        v, s = self._speed_ramp(0.0, self.s_resume, self.k1, goal / max(ramp_s, self.dt))
        if isinstance(w, KinematicBody):
            p, yaw = self._on_path(s)
        else:
            ds = np.diff(s)
            turn = np.asarray(self.path.curvature(s[:-1] + 0.5 * ds), dtype=float) * ds
            yaw = self._yaw[-1] + np.r_[0.0, np.cumsum(turn)]
            mid = yaw[:-1] + 0.5 * turn
            p = self._p[-1] + np.r_[np.zeros((1, 2)), np.cumsum(ds[:, None] * np.c_[np.cos(mid), np.sin(mid)], axis=0)]
        self._ramp_p, self._ramp_yaw, self._ramp_s = p, yaw, s
        self.k_walk = self.k1 + len(s) - 1
        if isinstance(w, KinematicBody):
            self.walking = w.resumed_at(self.k_walk, self.path, float(s[-1]))
        else:
            heading = float(yaw[-1])
            vel = v[-1] * np.array([math.cos(heading), math.sin(heading)])
            omega = float(self.path.curvature(s[-1])) * float(v[-1])
            self.walking = w.resumed(self.k_walk, self.path, p[-1], vel, heading, omega, float(s[-1]),
                                     committed(self.k_walk))

    @property
    def own_until(self) -> float:
        """Frames from this one on are the walking model's own (inf before a resume)."""
        if self.k_walk is None or self.k1 is None:
            return math.inf
        return max(self.k_walk, self.k1 + math.ceil(FADE_PERIODS * self.period_s / self.dt) + 1)

    # -- what the engine asks -------------------------------------------------------------------
    def section_heights(self, t_s: np.ndarray | float) -> np.ndarray:
        """The source's bounce fading out from the stop, the walking model's fading in from the start."""
        t = np.asarray(t_s, dtype=float)
        out = np.asarray(self.source.section_heights(t), dtype=float)
        fade_out = 1.0 - _smoothstep((t - self.t0) / self.fade_s)
        out = out * fade_out[..., None]
        if self.k1 is not None:
            t1 = self.k1 * self.dt
            fade_in = _smoothstep((t - t1) / (FADE_PERIODS * self.period_s))
            out = np.where((t >= t1)[..., None], self.walking.section_heights(t) * fade_in[..., None], out)
        return out

    def _rows(self, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (n, 2), yaws, progress (n,) of the stance's own frames ks (n,) (braking, standing,
        the kinematic model's ramp)."""
        idx = np.clip(ks - self.k0, 0, len(self._s) - 1)
        p, yaw, s = self._p[idx], self._yaw[idx], self._s[idx]
        if self.k1 is not None:
            on = ks >= self.k1
            if on.any():
                j = np.clip(ks[on] - self.k1, 0, len(self._ramp_s) - 1)
                p, yaw, s = p.copy(), yaw.copy(), s.copy()
                p[on], yaw[on], s[on] = self._ramp_p[j], self._ramp_yaw[j], self._ramp_s[j]
        return p, yaw, s

    def _split(self, k0: int, n: int) -> tuple[np.ndarray, int, int]:
        """Frames k0 … k0 + n − 1 and where the stance's own frames start and end among them."""
        ks = np.arange(k0, k0 + n)
        a = int(np.searchsorted(ks, self.k0))
        b = n if self.k_walk is None else int(np.searchsorted(ks, self.k_walk))
        return ks, a, max(a, b)

    def poses(self, k0: int, n: int) -> np.ndarray:
        """(n, 4, 4) the source's poses before the stop, the stance's, then the walking model's (its
        heights fading in)."""
        ks, a, b = self._split(int(k0), int(n))
        out = np.empty((n, 4, 4))
        if a:
            out[:a] = self.source.poses(k0, a)
        if b > a:
            p, yaw, _ = self._rows(ks[a:b])
            out[a:b] = self.walking.compose(p, yaw, self.section_heights(ks[a:b] * self.dt))
        if n > b:
            T = self.walking.poses(int(ks[b]), n - b)
            fading = ks[b:] < self.own_until
            if fading.any():
                F = T[fading]
                yaw = np.arctan2(F[:, 1, 0], F[:, 0, 0])
                T[fading] = self.walking.compose(F[:, :2, 3], yaw, self.section_heights(ks[b:][fading] * self.dt))
            out[b:] = T
        return out

    def pose(self, k: int) -> np.ndarray:
        return self.poses(k, 1)[0]

    def poses_at(self, ks: np.ndarray) -> np.ndarray:
        """(m, 4, 4) `pose` at frames ks (m,): the frames from the first to the last asked, picked."""
        ks = np.asarray(ks, dtype=int)
        if not len(ks):
            return np.empty((0, 4, 4))
        k0 = int(ks.min())
        return self.poses(k0, int(ks.max()) - k0 + 1)[ks - k0]

    def _new_poses(self, k0: int, n: int) -> np.ndarray:
        return self.poses(k0, n)

    def _pose_at_negative(self, k: int) -> np.ndarray:
        return self.source.pose(k)

    def progress(self, k0: int, n: int) -> np.ndarray:
        ks, a, b = self._split(int(k0), int(n))
        out = np.empty(n)
        if a:
            out[:a] = self.source.progress(k0, a)
        if b > a:
            out[a:b] = self._rows(ks[a:b])[2]
        if n > b:
            out[b:] = self.walking.progress(int(ks[b]), n - b)
        return out

    def _progress_rows(self, k0: int, k1: int) -> np.ndarray:
        return self.progress(k0, k1 - k0)

    # -- live changes ---------------------------------------------------------------------------
    def _walking_from(self, k: int) -> int | None:
        return None if self.k_walk is None else max(int(k), self.k_walk)

    def shift_vertical(self, gait: Gait | None, anchor: float, t0: float, t1: float) -> None:
        self.walking.shift_vertical(gait, anchor, t0, t1)

    def retime(self, k: int, path) -> None:
        """A new speed: walked from the start (or at once when walking again)."""
        self.path = path
        kw = self._walking_from(k)
        if kw is not None:
            self.walking.retime(kw, path)

    def restart(self, k: int, path, s_m: float = 0.0) -> None:
        """A new path from where the body is (progress `s_m` along it: a steered path regrown): walked
        from there when walking again, or at once."""
        self.path = path
        kw = self._walking_from(k)
        if kw is None:
            self.s_resume = s_m
        else:
            self.walking.restart(kw, path, s_m)

    def rewind(self, k: int) -> None:
        kw = self._walking_from(k)
        if kw is not None:
            self.walking.rewind(kw)

    def forget_before(self, k: int) -> None:
        self.source.forget_before(k)
        if self.walking is not self.source:
            self.walking.forget_before(k)
