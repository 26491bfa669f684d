"""How far a figure's legs reach, within their joint limits: the continuation that finds it, and the
longest stroke every leg makes on a path's tightest turn with its section raised."""

from __future__ import annotations

import numpy as np

from ..figure.model import Figure
from ..limb.ik import solve_ik
from ..limb.kinematics import Chain

#: the transfer's horizontal overshoot beyond the stroke's ends (step.Step.adapt): checked before a run
STROKE_MARGIN = 1.1


class LegReach:
    """Reach of each leg of `figure` from its reference foot position, in its section's frame."""

    def __init__(self, figure: Figure):
        self.figure = figure
        self.legs = figure.legs
        self.section_in_root = figure.section_poses(figure.reference_q)
        self.section_names = [s.name for s in figure.sections]
        self._strokes: dict[tuple[tuple[float, ...], float], float] = {}

    def section_index(self, c: Chain) -> int:
        """The index of leg c's section in the figure's sections."""
        return self.section_names.index(c.parent)

    def along(self, c: Chain, direction, start=(0.0, 0.0, 0.0), step_m: float = 0.002) -> float:
        """How far (m) the foot can go along `direction` (3,) in its section from its reference +
        `start` (3,), within the joint limits, to within step_m (continuation from the standing pose in
        strides that halve where they fail; 0 if the start is out of reach)."""
        d = np.asarray(direction, dtype=float)
        origin = c.reference_in_parent + np.asarray(start, dtype=float)
        q, residual = solve_ik(c, origin, self.figure.q_of(self.figure.reference_q, c.name), tol=1e-7,
                               max_iter=60, restarts=0)
        if residual > 1e-5:
            return 0.0
        t, reach = 0.0, c.reach()
        stride = 8 * step_m
        while t < reach and stride >= step_m:
            q_next, residual = solve_ik(c, origin + (t + stride) * d, q, tol=1e-7,
                                        max_iter=30, restarts=0)
            if residual > 1e-5:
                stride /= 2
                continue
            t, q = t + stride, q_next
        return t

    def turn_factor(self, c: Chain, max_curvature_per_m: float) -> float:
        """How much farther than the stroke leg c's foot travels on a turn of the given curvature."""
        return 1.0 + abs((self.section_in_root[c.parent] @ c.base)[1, 3]) * max_curvature_per_m

    def stroke(self, rise_m: np.ndarray, max_curvature_per_m: float) -> float:
        """The longest stroke every leg reaches with its section raised by rise_m (S,), with margins
        for the transfer's overshoot and the outer legs of the tightest turn (kept per question)."""
        key = (tuple(float(x) for x in rise_m), float(max_curvature_per_m))
        if key not in self._strokes:
            self._strokes[key] = self._stroke(rise_m, max_curvature_per_m)
        return self._strokes[key]

    def _stroke(self, rise_m: np.ndarray, max_curvature_per_m: float) -> float:
        out = np.inf
        for c in self.legs:
            low = [0.0, 0.0, -float(rise_m[self.section_index(c)])]
            fore_aft = min(self.along(c, [1, 0, 0], low), self.along(c, [-1, 0, 0], low))
            out = min(out, 2 * fore_aft / (STROKE_MARGIN * self.turn_factor(c, max_curvature_per_m) * 1.05))
        return float(out)
