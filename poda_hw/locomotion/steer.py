"""Steering by velocity: the body path grown on line from a commanded speed and turn rate.

`engine.command(speed=V, turn_rate_dps=W)` asks for a turn of curvature κ = W/V (W in rad/s) from
where the body is. The path stays what PODA walks — a spline with arclength (`path.BodyPath`, its
*Horizontal Control*), so the foothold planning (eq. 11, f1 = t + transfer + support/2) and the yaw's
anticipation (one period ahead) keep their predicted body — but it is endless: a `Steer` holds the
circle arc (or straight line) of curvature κ through the join point, sampled at control points
P_j = arc(j Δ), and the body walks a window of them, a uniform Catmull-Rom spline (C1). The window
reaches far enough ahead of the body for every prediction (`ahead_m`); as the body goes, `regrow`
drops the points behind it and adds points ahead, so memory stays bounded over an endless steer.

Joins. A new command starts a new arc at the body's progress point on the path it walks, heading
along that path's tangent there; its window begins one point behind the join (P_-1 = arc(−Δ)), so the
Catmull-Rom tangent at the join, (P_1 − P_-1)/2, is the old tangent exactly (the arc is symmetric
about it): the path is C1 at every join (the curvature jumps from the old turn to the new). A regrown
window keeps one segment behind the body: the segments the body is on and ahead of it are made of the
same four points, so they are the same curve, and only the progress is counted from a new start.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import PodaError
from .path import BodyPath
from .spline import ArcLength, Spline

#: the tightest turn steered (m): a smaller radius is turning in place, which the body cannot do
#: (its yaw follows its motion)
MIN_RADIUS_M = 0.01
#: control points per full turn of the arc (Catmull-Rom through them: radius error below 1e-6 of R)
POINTS_PER_TURN = 64
#: the largest control point spacing (m), on a straight or gentle turn
MAX_SPACING_M = 0.05
#: control points the window keeps beyond what the predictions reach (the open end's reflected
#: phantom changes its last segment, and the dynamic body starts braking near an open end)
END_POINTS = 6
#: the arclength tables of windows by (curvature, spacing, points): every window of an arc is a rigid
#: motion of the one from the origin heading +x with as many points (P_{j0+m} = P_{j0} + R(κ j0 Δ) arc(m Δ)),
#: so its table is that one's (`ArcLength.moved`), not integrated again; emptied when this full
_ARCS: dict[tuple[float, float, int], ArcLength] = {}
ARC_CACHE_SIZE = 64


class Steer:
    """The arc of curvature κ = `turn_rate_dps` (in rad/s) / `speed_mps` (1/m, positive turning left)
    from `origin_xy` (2,) heading `heading_rad`, walked at `speed_mps` (a straight line at turn rate 0,
    at any speed); `path` is the current window (a BodyPath), from control point `j0`. A turn at
    speed 0 or tighter than MIN_RADIUS_M is refused (PodaError)."""

    def __init__(self, origin_xy, heading_rad: float, speed_mps: float, turn_rate_dps: float,
                 ahead_m: float, backend: str | None = None):
        self.origin = np.asarray(origin_xy, dtype=float).reshape(2)
        self.heading = float(heading_rad)
        self.speed_mps = float(speed_mps)
        self.turn_rate_dps = float(turn_rate_dps)
        if turn_rate_dps != 0.0 and not speed_mps * 180.0 / (math.pi * abs(turn_rate_dps)) >= MIN_RADIUS_M:
            raise PodaError(f"turn_rate_dps = {turn_rate_dps:g} at {speed_mps:.3g} m/s is a turn of radius "
                            f"{speed_mps * 180.0 / (math.pi * abs(turn_rate_dps)) * 1000:.3g} mm, under "
                            f"{MIN_RADIUS_M * 1000:g} mm: the body turns by walking a curve (its yaw follows "
                            f"its motion), it cannot turn in place; give more speed or less turn")
        self.curvature_per_m = 0.0 if turn_rate_dps == 0.0 else math.radians(turn_rate_dps) / speed_mps
        k = abs(self.curvature_per_m)
        self.spacing_m = MAX_SPACING_M if k == 0 else min(MAX_SPACING_M, 2 * math.pi / POINTS_PER_TURN / k)
        self.backend = backend
        self.j0 = -1
        self._set_window(-1, self._count(ahead_m))

    def points(self, j: np.ndarray) -> np.ndarray:
        """(m, 2) the arc's control points P_j = arc(j Δ) for indices j (m,) (closed form: no drift)."""
        along, side = self._arc(j).T
        c, s = math.cos(self.heading), math.sin(self.heading)
        return self.origin + np.c_[c * along - s * side, s * along + c * side]

    def _arc(self, j: np.ndarray) -> np.ndarray:
        """(m, 2) arc(j Δ) from the origin heading +x for indices j (m,)."""
        sigma = np.asarray(j, dtype=float) * self.spacing_m
        k = self.curvature_per_m
        if k == 0.0:
            return np.c_[sigma, np.zeros_like(sigma)]
        return np.c_[np.sin(k * sigma) / k, (1.0 - np.cos(k * sigma)) / k]

    def _count(self, ahead_m: float) -> int:
        return int(math.ceil(ahead_m / self.spacing_m)) + END_POINTS + 3

    def _set_window(self, j0: int, n: int) -> None:
        """The window of control points j0 … j0 + n − 1 as `path`, and the progress along it where its
        last END_POINTS points begin (`remaining_m`, asked before every block: kept, not integrated again)."""
        key = (self.curvature_per_m, self.spacing_m, n)
        if key not in _ARCS:
            if len(_ARCS) >= ARC_CACHE_SIZE:
                _ARCS.clear()
            _ARCS[key] = ArcLength(Spline(self._arc(np.arange(n)), "catmull_rom"))
        spline = Spline(self.points(np.arange(j0, j0 + n)), "catmull_rom")
        self.path = BodyPath(spline, speed_mps=self.speed_mps, name="steer", backend=self.backend,
                             arc=_ARCS[key].moved(spline))
        self._end_m = float(self.path.arc.s(self.path.spline.u_max - END_POINTS))

    @property
    def max_curvature_per_m(self) -> float:
        """The largest |curvature| (1/m) the body meets: every segment it walks is the same arc's
        Catmull-Rom piece (the spline's ripple about |κ| is under 1 %), sampled on one of them."""
        a = self.path.arc
        s = np.linspace(float(a.s(1.0)), float(a.s(2.0)), 65)
        return float(np.max(np.abs(self.path.curvature(s))))

    @property
    def join_progress_m(self) -> float:
        """The progress along the first window at the join point P_0 (one segment in)."""
        return float(self.path.arc.s(1.0))

    def remaining_m(self, progress_m: float) -> float:
        """How far the window reaches beyond `progress_m` before its last END_POINTS points."""
        return self._end_m - progress_m

    def regrow(self, progress_m: float, ahead_m: float) -> float:
        """A new window from one segment behind the body (at `progress_m` on the current one) reaching
        `ahead_m` beyond it; returns the body's progress along the new window (the same point: the
        segment it is on is the same curve in both)."""
        old = self.path.arc
        i = min(int(math.floor(float(old.u_of_s(progress_m)))), self.path.spline.n_segments - 1)
        behind = max(i - 1, 0)
        into = progress_m - float(old.s(float(i)))           # along segment i
        self.j0 += behind
        self._set_window(self.j0, self._count(ahead_m + self.spacing_m * 2))
        return float(self.path.arc.s(float(i - behind))) + into
