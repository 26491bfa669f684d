"""Closed-loop steering of a physics preview: the engine steered from the measured pose.

Open loop, the engine walks its body along the path in its own world and the legs carry the real body
wherever their contacts take it: a figure that walks 7 % farther than commanded, or yaws a little
less, drifts from the path, and on a figure eight reaches the crossing in the wrong place. A puppet
with a pose estimate does what a driver does: it looks at where it is and corrects its course.

`PoseSteering` does that by re-anchoring. Each frame it compares the measured root pose with the
pose the engine showed for that frame (`Frame.body_in_world`, sway included); over the last gait
period the mean offset d (m, 2) and the circular mean yaw error θ (rad) say how the real figure is
placed against the engine's: E, a turn by θ about the engine's body and a shift by d, maps the
engine's world onto the real one. The path as the engine must see it is E⁻¹ of the path in the world
(a rigid move of its control points: the same curve, the same arclength), and the body's progress on
it is the engine's body projected onto it (it moves with the real figure: ahead when the figure is
ahead). Every `every_s` (a gait period) that path and progress go to the engine as a live command
(`Engine.command(path=..., path_progress_m=...)`, checked and walked through like any path change);
the engine's own cross-track term (eq. 14–15, `Dynamics.path_gain_per_s`) and yaw dynamics steer its
body, and so the legs, back onto the path. Nothing else changes: the feet planted stay where they are,
and a command the engine refuses is counted and the walk goes on as it was.

On schedule. Given `schedule(k)`, the progress (m) the figure should have at frame k (the physics
preview's: its open-loop copy of the engine), the progress handed over is moved from the measured one
toward it by at most CATCH_UP_OF_SPEED × speed / path gain: the body's cross-track term then pulls it
along by at most that fraction of its speed faster or slower, so a figure that falls behind (or runs
ahead) of the commanded walk gets back to it gradually, within what its legs were planned for.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np

from ..errors import PodaError
from ..locomotion.engine import Engine, Frame
from ..locomotion.path import BodyPath
from ..locomotion.spline import Spline

#: the most a re-anchor changes the body's speed to get back on schedule, as a fraction of its speed
CATCH_UP_OF_SPEED = 0.1
#: the progress on the moved path is searched this far (m) either side of the engine's own
SEARCH_M = 0.3
SEARCH_STEP_M = 0.0005
#: re-anchor every this many gait periods: each command then reaches the engine at the same phase of
#: the gait (the same legs in mid-stance). At half a period the biped's re-anchors alternated between
#: its left and right stance and its circle ended 22.6° off heading (open loop 1.4°); every period,
#: 5.1° (docs/mujoco.md "Closed loop: the re-anchors' cadence")
EVERY_OF_PERIOD = 1.0


def moved_path(path: BodyPath, theta_rad: float, pivot_xy: np.ndarray, shift_xy: np.ndarray) -> BodyPath:
    """`path` moved rigidly: turned by theta_rad about pivot_xy (2,), then shifted by shift_xy (2,) m —
    its control points moved, so the curve, its arclength and its speeds are the same."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    R = np.array([[c, -s], [s, c]])
    sp = path.spline
    pts = (sp.points - pivot_xy) @ R.T + pivot_xy + shift_xy
    return BodyPath(Spline(pts, sp.kind, closed=sp.closed), speed_mps=path.speed_mps, speed_keys=path.speed_keys,
                    name=path.name, backend=path.kernels.name)


def nearest_progress(path: BodyPath, xy: np.ndarray, near_m: float) -> float:
    """The arclength (m) of the point of `path` nearest xy (2,), searched within ±SEARCH_M of near_m."""
    cand = near_m + np.arange(-SEARCH_M, SEARCH_M + SEARCH_STEP_M / 2, SEARCH_STEP_M)
    cand = path.wrap(cand) if path.closed else np.clip(cand, 0.0, path.length_m)
    d = np.sum((path.position(cand) - xy) ** 2, axis=1)
    return float(cand[int(np.argmin(d))])


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


class PoseSteering:
    """Steers `engine` (walking a fixed path: the world's path, kept as `path`) from the measured root
    pose: `observe(frame, measured)` after each frame is simulated, frame the engine's, measured (4, 4)
    the root's pose in the world. Re-anchors every `every_s` (default half the gait period) once a
    window of `window_s` (default a gait period) of frames is seen; `schedule(k)` (m), when given, the
    progress the figure should have at frame k (see "On schedule"). `commands` counts the re-anchors
    taken, `refused` those the engine refused (PodaError: the walk went on unchanged)."""

    def __init__(self, engine: Engine, every_s: float | None = None, window_s: float | None = None,
                 schedule: Callable[[int], float] | None = None):
        self.engine = engine
        self.schedule = schedule
        self.path = engine.path
        period = engine.gait.period_s
        self.every = max(1, int(round((every_s if every_s is not None else EVERY_OF_PERIOD * period) * engine.rate_hz)))
        window = max(1, int(round((window_s if window_s is not None else period) * engine.rate_hz)))
        self._offsets: deque[tuple[float, float, float]] = deque(maxlen=window)
        self._seen = 0
        self.commands = 0
        self.refused = 0

    def observe(self, frame: Frame, measured: np.ndarray) -> None:
        shown = frame.body_in_world
        d = measured[:2, 3] - shown[:2, 3]
        err = (_yaw(measured) - _yaw(shown) + math.pi) % (2 * math.pi) - math.pi
        self._offsets.append((float(d[0]), float(d[1]), err))
        self._seen += 1
        if len(self._offsets) == self._offsets.maxlen and self._seen % self.every == 0:
            self._reanchor(shown)

    def _reanchor(self, shown: np.ndarray) -> None:
        """Give the engine the world's path as its own world sees it (E⁻¹), from its body's progress."""
        o = np.array(self._offsets)
        d = o[:, :2].mean(axis=0)
        theta = math.atan2(float(np.mean(np.sin(o[:, 2]))), float(np.mean(np.cos(o[:, 2]))))
        pivot = shown[:2, 3]
        # E: x -> R(θ)(x − c) + c + d; E⁻¹: y -> R(−θ)(y − c − d) + c, i.e. about c + d by −θ, then −d
        seen = moved_path(self.path, -theta, pivot + d, -d)
        eng = self.engine
        k = eng.index
        s = nearest_progress(seen, eng.body.pose(k)[:2, 3], float(eng.body.progress(k, 1)[0]))
        if self.schedule is not None:
            most = CATCH_UP_OF_SPEED * eng.gait.speed_mps / max(eng.dynamics.path_gain_per_s, 1e-9)
            behind = self.schedule(k) - s
            if seen.closed:                               # the shorter way round a closed path
                behind = (behind + seen.length_m / 2) % seen.length_m - seen.length_m / 2
            s += float(np.clip(behind, -most, most))
        try:
            eng.command(path=seen, path_progress_m=s)
            self.commands += 1
        except PodaError:
            self.refused += 1
