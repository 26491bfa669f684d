"""The walk plan: what the animator asks of the walk (gait, path, stroke, step height) and what follows
from it, validated as a whole before a frame uses it. A live command builds a new plan from the
current one and the engine swaps it in only when it passes (`WalkPlan.check`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import PodaError, UnreachableError
from ..figure.model import Figure
from .gait import Gait, named_gait
from .path import BodyPath
from .reach import STROKE_MARGIN, LegReach
from .step import Step

#: a foothold farther than this from what IK reaches counts as unreachable (m)
UNREACHABLE_M = 1e-4
#: the most the dynamic body's yaw follows in a gait period (rad): at each mid-stance a leg commits its
#: share of the change to the desired yaw one period ahead, and that desired yaw holds when the heading
#: then is more than 90° from the heading now (a body about to reverse: body_kernels._desired); a turn of
#: more than 90° a period would hold at every commit, losing the turn's feed-forward, and the yaw never
#: settles. 60° a period leaves 30° (docs/performance.md, "A turning walk's steady state")
MAX_TURN_PER_PERIOD_RAD = math.radians(60.0)
#: the turn a period is averaged over this many periods' travel: the yaw's lag behind a turn settles over
#: cycles (out of reach from a turn's third period on, docs/performance.md), and bends that alternate within
#: it do not settle it — the PODA animal walks and trots configs/paths/slalom.toml (93-95° within one period,
#: 56-57° a period over two) 30 s with no event, residual <= 1e-4 mm
TURN_WINDOW_PERIODS = 2
#: a steered path's tightest curvature over its commanded one (steer.py: the Catmull-Rom ripple is under 1 %)
RIPPLE = 1.01


def _digits(x: float, rounding: Callable[[float], float]) -> float:
    """x to 3 significant digits, rounded down (`math.floor`) or up (`math.ceil`): a limit named in a
    message that holds as printed."""
    scale = 10.0 ** (2 - math.floor(math.log10(abs(x)))) if x else 1.0
    return rounding(x * scale) / scale


def max_curvature(path: BodyPath) -> float:
    """The path's largest |curvature| (1/m), sampled at 400 points."""
    return float(np.max(np.abs(path.curvature(np.linspace(0, path.length_m, 400)))))


def plan_gait(figure: Figure, gait: str | Gait, speed: float | None, period: float | None, stroke_m: float,
              timing: Callable[[Gait], Gait]) -> Gait:
    """The gait `gait` (a name, a figure's custom gait, or a Gait) at `speed` m/s and/or `period` s
    (unset: the figure's [locomotion] values) with the stroke stroke_m unless both are given (then the
    stroke follows, eq. 7), under the body model's `timing`."""
    loc, n_legs = figure.locomotion, len(figure.legs)
    if isinstance(gait, Gait):
        base = gait
    elif gait in figure.gaits:
        base = figure.gaits[gait]
    else:
        base = named_gait(str(gait), figure.hips_in_body(), figure.leg_names)
    if base.n_legs != n_legs:
        raise PodaError(f"gait '{base.name}' has {base.n_legs} legs, the figure {n_legs}")
    speed = speed if speed is not None else (loc.speed_mps if period is None else None)
    period = period if period is not None else (loc.period_s if speed is None else None)
    if speed is not None and speed == 0.0:
        g = base.with_(stroke_m=0.0, speed_mps=0.0, period_s=period or base.period_s)
    elif speed is not None and period is not None:     # both given: the stroke follows (eq. 7)
        g = base.with_(speed_mps=float(speed), period_s=float(period))
    elif speed is not None:
        g = base.with_(stroke_m=stroke_m, speed_mps=float(speed))
    else:
        g = base.with_(stroke_m=stroke_m, period_s=float(period or base.period_s))
    return timing(g)


#: a stroke or step height under this (m) cannot be shortened to any effect: no advice names it
NEGLIGIBLE_M = 1e-3


def _remedy(top: bool, stroke_m: float, step_height_m: float, z_lo: float, z_hi: float) -> str:
    """What can bring a stroke's end (`top` False: the stroke and the body's rise move it) or the top
    of the step (the step height and the body's sinking) into reach — only the changes that can: a
    stroke or step already negligible is not named."""
    fixes = []
    if top and step_height_m > NEGLIGIBLE_M:
        fixes.append(f"lower the step height (now {step_height_m:.3f} m)")
    if not top and stroke_m > NEGLIGIBLE_M:
        fixes.append(f"shorten the stroke (now {stroke_m:.3f} m)")
    moved = z_hi if not top else -z_lo
    if moved > 1e-4:
        fixes.append(f"shorten the period (the body {'rises' if not top else 'sinks'} {moved * 1000:.0f} mm under "
                     f"this gait's dynamics; the bounce grows with the period squared) or walk --kinematic")
    return "; ".join(fixes) if fixes else "the figure's reference foot position is too near the edge of its reach"


@dataclass(frozen=True)
class WalkPlan:
    """`gait` with its timing, `path` with its speed, `stroke_m` (the stroke later gaits are built
    with), `step_height_m`, the path's `max_curvature_per_m`, and each leg's generic `steps` (built
    once, from the first stroke and step height)."""

    gait: Gait
    path: BodyPath
    stroke_m: float
    step_height_m: float
    max_curvature_per_m: float
    steps: tuple[Step, ...]
    #: the largest turn of the body in a gait period (rad) its model follows (the dynamic body's yaw law:
    #: MAX_TURN_PER_PERIOD_RAD; the kinematic body faces along the path: any)
    max_turn_per_period_rad: float = math.inf

    def with_(self, **changes) -> WalkPlan:
        """A copy with `changes` (field: value)."""
        return dataclasses.replace(self, **changes)

    def speed_mps(self) -> float:
        """The fastest the body walks (m/s): the gait's speed, or the path's fastest key."""
        keys = self.path.speed_keys
        return float(self.gait.speed_mps if keys is None else max(self.gait.speed_mps, float(np.max(keys[:, 1]))))

    def turn_per_period_rad(self) -> float:
        """The path's turn a gait period, averaged over TURN_WINDOW_PERIODS periods' travel: max over s of
        |∫ κ ds'| from s to s + n v P, over n (κ the path's curvature, v the speed, P the period): v κ P on a
        circle or a steady live turn; less on bends that alternate within n periods (the slalom's)."""
        n_p = TURN_WINDOW_PERIODS
        v, P, path = self.speed_mps(), self.gait.period_s, self.path
        window = n_p * v * P
        if window <= 0 or self.max_curvature_per_m * v * P <= self.max_turn_per_period_rad * (1 + 1e-9):
            return self.max_curvature_per_m * v * P             # within the limit however the bends lie
        n = int(math.ceil(path.length_m / min(path.length_m / 400, window / 64)))
        ds = path.length_m / n
        kappa = np.asarray(path.curvature(np.arange(n + 1) * ds), float)
        if path.closed:                                          # windows run on past the start
            kappa = np.concatenate([kappa[:-1], np.resize(kappa[:-1], int(math.ceil(window / ds)) + 1)])
        turned = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]))]) * ds
        w = max(1, int(round(window / ds)))
        if len(turned) <= w:                                     # a path shorter than the window
            return float(np.max(np.abs(turned - turned[0]))) / n_p
        return float(np.max(np.abs(turned[w:] - turned[:-w]))) / n_p

    def check_turn(self) -> None:
        """Refuse a turn of the body faster than its model's yaw follows: the path turning more than
        `max_turn_per_period_rad` a period over TURN_WINDOW_PERIODS periods' travel (`turn_per_period_rad`),
        naming the turn rate and the radius that work."""
        v, k, P = self.speed_mps(), self.max_curvature_per_m, self.gait.period_s
        turn = self.turn_per_period_rad()
        if turn <= self.max_turn_per_period_rad * (1 + 1e-9):
            return
        most = math.degrees(self.max_turn_per_period_rad)
        rate = _digits(most / P / RIPPLE, math.floor)
        radius = _digits(1000 * v * P / self.max_turn_per_period_rad * RIPPLE, math.ceil)
        raise PodaError(
            f"the walk turns the body {math.degrees(turn):.0f}° a gait period over {TURN_WINDOW_PERIODS} periods "
            f"({math.degrees(v * k):.3g} deg/s at most: "
            f"a radius of {1000 / k:.0f} mm at {v:.3g} m/s, period {P:.3g} s); the body's yaw (each leg commits "
            f"its share of the turn one period ahead) follows at most {most:.0f}° a period: turn at most "
            f"{rate:g} deg/s at this period (a radius of at least {radius:g} mm at this speed), or shorten the period")

    def check(self, reach: LegReach, z_lo: np.ndarray, z_hi: np.ndarray) -> None:
        """Refuse what cannot work: a turn faster than the body's yaw follows (`check_turn`), strokes and
        steps out of reach with the sections bobbing between z_lo and z_hi (S,) m, transfers faster than
        the figure's feet may move."""
        self.check_turn()
        g, fig = self.gait, reach.figure
        loc = fig.locomotion
        names = ("rear end of the stroke", "front end of the stroke", "top of the step")
        targets = []
        for c, step in zip(reach.legs, self.steps):
            half = 0.5 * g.stroke_m * reach.turn_factor(c, self.max_curvature_per_m) * STROKE_MARGIN
            ref = c.reference_in_parent
            lo, hi = z_lo[reach.section_index(c)], z_hi[reach.section_index(c)]
            targets += [ref + np.array(offset) for offset in ([-half, 0, -hi], [half, 0, -hi],
                                                               [0, 0, step.height_m - lo])]
        L = len(reach.legs)
        legs = np.repeat(np.arange(L), len(names))
        _, residuals = reach.descent.solve(legs, np.array(targets), reach.q_ref[legs])   # solve_ik's, batched
        for i, (c, step) in enumerate(zip(reach.legs, self.steps)):
            lo, hi = z_lo[reach.section_index(c)], z_hi[reach.section_index(c)]
            for j, name in enumerate(names):
                target, residual = targets[len(names) * i + j], residuals[len(names) * i + j]
                if residual > UNREACHABLE_M:
                    raise UnreachableError(
                        f"leg {c.name}: the {name} ({np.round(target, 4).tolist()} m in its section) is "
                        f"{residual * 1000:.1f} mm out of reach within the joint limits; "
                        + _remedy(j == len(names) - 1, g.stroke_m, step.height_m, lo, hi))
            if loc.max_foot_speed_mps is not None and g.transfer_s > 0:
                need = (step.arclength_m + g.speed_mps * g.transfer_s) / g.transfer_s
                if need > loc.max_foot_speed_mps:
                    raise UnreachableError(
                        f"leg {c.name}: the transfer needs a mean foot speed of {need:.3f} m/s, above the "
                        f"figure's max_foot_speed_mps = {loc.max_foot_speed_mps:.3f}; lower the speed or "
                        f"raise the duty factor")
