"""How far a figure's legs reach, within their joint limits: the continuation that finds it, and the
longest stroke every leg makes on a path's tightest turn with its section raised.

The searches run on `compiled.descent_kernels.LegDescent` (`ik._descend` compiled, every leg's
continuation in one call), as `solve_ik` one target at a time gave them; their answers are kept by
problem (`_ALONG`) for every engine of the same legs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..compiled.descent_kernels import LegDescent
from ..compiled.leg_kernels import LegSolver
from ..figure.model import Figure
from ..limb.kinematics import Chain

#: the transfer's horizontal overshoot beyond the stroke's ends (step.Step.adapt): checked before a run
STROKE_MARGIN = 1.1
#: a continuation's start counts as reached, and each stride's end, below this residual (m)
REACHED_M = 1e-5
#: the continuations' answers (m) by problem — the leg's tables, start joints and back end, the origin,
#: direction and step, as bytes: a figure's reach is a property of its legs, so every engine of the same
#: legs (a live re-plan, `poda walk` typed again in one process) reuses them. Emptied when this full.
_ALONG: dict[bytes, float] = {}
ALONG_CACHE_SIZE = 4096


class LegReach:
    """Reach of each leg of `figure` from its reference foot position, in its section's frame."""

    def __init__(self, figure: Figure, solver: LegSolver | None = None):
        self.figure = figure
        self.legs = figure.legs
        self.section_in_root = figure.section_poses(figure.reference_q)
        self.section_names = [s.name for s in figure.sections]
        self.descent = LegDescent(solver if solver is not None else LegSolver(figure))
        #: each leg's reference joints (L, n_max), the searches' start
        self.q_ref = np.zeros((len(self.legs), self.descent.solver.n_max))
        for i, c in enumerate(self.legs):
            self.q_ref[i, :c.n] = figure.q_of(figure.reference_q, c.name)
        self._index = {c.name: i for i, c in enumerate(self.legs)}
        s, d = self.descent.solver, self.descent
        self._leg_keys = [b"".join(a.tobytes() for a in (s._jt[i], s._lt[i], s.base[i], d.center[i], d.gain[i],
                                                          self.q_ref[i])) + s.backend.encode()
                          for i in range(len(self.legs))]
        self._strokes: dict[tuple[tuple[float, ...], float], float] = {}

    def section_index(self, c: Chain) -> int:
        """The index of leg c's section in the figure's sections."""
        return self.section_names.index(c.parent)

    def along(self, c: Chain, direction, start=(0.0, 0.0, 0.0), step_m: float = 0.002) -> float:
        """How far (m) the foot can go along `direction` (3,) in its section from its reference +
        `start` (3,), within the joint limits, to within step_m (continuation from the standing pose in
        strides that halve where they fail; 0 if the start is out of reach)."""
        return float(self.along_many([c], [direction], [start], step_m)[0])

    def along_many(self, chains: Sequence[Chain], directions, starts, step_m: float = 0.002) -> np.ndarray:
        """`along` for legs chains (P,), directions and starts (P, 3), side by side: (P,) m."""
        legs = np.array([self._index[c.name] for c in chains], dtype=np.int64)
        origins = np.array([c.reference_in_parent for c in chains]).reshape(len(legs), 3) \
            + np.asarray(starts, dtype=float).reshape(len(legs), 3)
        d = np.asarray(directions, dtype=float).reshape(len(legs), 3)
        step = np.array([step_m], dtype=float).tobytes()
        keys = [self._leg_keys[leg] + origins[i].tobytes() + d[i].tobytes() + step for i, leg in enumerate(legs)]
        new = [i for i, key in enumerate(keys) if key not in _ALONG]
        if new:
            t = self.descent.along(legs[new], origins[new], d[new], self.q_ref[legs[new]],
                                   [chains[i].reach() for i in new], step_m, 1e-7, 60, 30, REACHED_M)
            if len(_ALONG) + len(new) > ALONG_CACHE_SIZE:
                _ALONG.clear()
            _ALONG.update((keys[i], float(ti)) for i, ti in zip(new, t))
        return np.array([_ALONG[key] for key in keys])

    def lift(self) -> float:
        """How far (m) every leg's foot can rise straight up from its reference position (the least)."""
        return float(self.along_many(self.legs, [[0, 0, 1]] * len(self.legs), [[0, 0, 0]] * len(self.legs)).min())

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
        L = len(self.legs)
        low = [[0.0, 0.0, -float(rise_m[self.section_index(c)])] for c in self.legs]
        t = self.along_many(list(self.legs) * 2, [[1, 0, 0]] * L + [[-1, 0, 0]] * L, low * 2)
        out = np.inf
        for i, c in enumerate(self.legs):
            fore_aft = min(t[i], t[L + i])
            out = min(out, 2 * fore_aft / (STROKE_MARGIN * self.turn_factor(c, max_curvature_per_m) * 1.05))
        return float(out)
