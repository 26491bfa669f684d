"""The walk's tempo when the animator sets none: the period (failing that, a shorter stroke and step) at
which a walk passes its checks, found by building engines and trying them.

- Reach (`fit_reach`): under the dynamics the body's bounce grows with the period squared (eq. 12–13),
  so a gait with a flight phase (run, bound, pronk …) at the library's 1 s period can leave the legs
  out of reach whatever the stroke. The default period then shortens to the longest at which the
  default stroke is whole (bisected, rounded down to 0.01 s, built again: verified).
- A speed check (`fit_speed`): `ratio(engine)` is given by the caller (the rig's servos: each one's
  fastest move over its slew cap, ≤ 1 passes; the engine knows nothing of servos). A walk beyond it
  takes the fastest period that passes, at or above its own (joint speeds fall about as 1/period;
  bisected, rounded up to 0.01 s, checked again). When no period passes with the default stroke and
  step height (the bounce of a flight gait grows with a longer period), these shrink by one factor,
  the largest that passes, at the period (among a few shorter ones) that allows the largest.
- Every walk a fit takes is walked a few periods first (`walks`): every foot stays on its target.
- `slower` finds what a refusal suggests: the shortest period, or the fastest speed, that passes.

`Build` builds the walk the animator asked for with some of its arguments replaced (`period`,
`stroke`, `step_height`, `speed`; unset: as asked), raising PodaError when it cannot work.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config.bounds import MAX_DURATION_S
from ..errors import PodaError, UnreachableError
from ..figure.model import Figure
from .engine import Engine
from .plan import UNREACHABLE_M, plan_gait

Build = Callable[..., Engine]
Ratio = Callable[[Engine], float]

#: the shortest period a fit tries: this many frames (a period of MIN_FRAMES_PER_PERIOD barely samples
#: a support and a transfer)
FIT_MIN_FRAMES = 8
#: bisection steps of a period or a factor
BISECT_STEPS = 10
#: a stroke counts as whole within this fraction of the default's
WHOLE_STROKE = 0.99
#: each step up from a walk too fast is the ratio times this (joint speeds fall about as 1/period)
STEP_MARGIN = 1.03
#: the most steps up before a fit gives up on the period alone
MAX_STEPS_UP = 8
#: the shorter periods (fractions of the walk's) the stroke and step are shrunk at, when no period passes
SHRINK_AT = (1.0, 0.7, 0.5, 0.35, 0.25)
#: the smallest stroke-and-step factor tried
MIN_SHRINK = 0.02
#: every walk a fit takes is walked this many periods first (`walks`)
CHECK_PERIODS = 3


@dataclass(frozen=True)
class Fit:
    """The walk fitted: its `engine`, the arguments chosen (None: as asked) — `period_s`, `stroke_m`,
    `step_height_m` — and `note`, one line saying what changed and why (None: nothing did)."""

    engine: Engine
    period_s: float | None = None
    stroke_m: float | None = None
    step_height_m: float | None = None
    note: str | None = None


def default_period(figure: Figure, gait: str | None) -> float:
    """The period (s) the engine takes for `gait` (None: the figure's) when none is given: the figure's
    [gaits.G] or [locomotion] period, else the gait's default (before the dynamics' timing)."""
    return plan_gait(figure, gait if gait is not None else figure.locomotion.gait, None, None, 0.0,
                     lambda g: g).period_s


def _nice(period_s: float, up: bool) -> float:
    """period_s rounded to 0.01 s, up or down (never under 0.01 s)."""
    cents = math.ceil(period_s * 100 - 1e-9) if up else math.floor(period_s * 100 + 1e-9)
    return max(cents / 100, 0.01)


def walks(engine: Engine) -> bool:
    """Whether `engine`'s walk, run CHECK_PERIODS periods on a copy, keeps every foot within
    UNREACHABLE_M of its target (the plan's check samples the bounce; this walks the very frames)."""
    probe = copy.deepcopy(engine)
    n = int(math.ceil(CHECK_PERIODS * engine.gait.period_s * engine.rate_hz)) + 1
    return all(float(probe.step().residual_m.max()) <= UNREACHABLE_M for _ in range(n))


def out_of_reach(engine: Engine) -> str | None:
    """What of `engine`'s first CHECK_PERIODS periods (walked on a copy, every frame) leaves a foot
    farther than UNREACHABLE_M from its target — how many frames, the worst leg and residual, whether
    it was swinging or supporting — or None when nothing does (`walks`)."""
    probe = copy.deepcopy(engine)
    n = int(math.ceil(CHECK_PERIODS * engine.gait.period_s * engine.rate_hz)) + 1
    frames = [probe.step() for _ in range(n)]
    residual = np.array([f.residual_m for f in frames])                     # (n, L) m
    bad = residual > UNREACHABLE_M
    if not bad.any():
        return None
    j, i = np.unravel_index(int(np.argmax(residual)), residual.shape)
    legs = sorted({engine.legs[k].name for k in np.flatnonzero(bad.any(axis=0))})
    support = np.array([f.contact for f in frames])
    how = ("all swinging" if not (bad & support).any() else
           f"{int((bad & support).sum())} of them supporting")
    return (f"{int(bad.any(axis=1).sum())} of {n} frames in {CHECK_PERIODS} periods out of reach ({', '.join(legs)}; "
            f"{how}), {residual[j, i] * 1000:.1f} mm at worst ({engine.legs[i].name}, {frames[j].t:.2f} s)")


def _try(build: Build, **kw) -> Engine | None:
    """The walk built with `kw`, when it builds and `walks`; else None."""
    try:
        e = build(**kw)
    except UnreachableError:
        return None
    return e if walks(e) else None


def _largest(ok: Callable[[float], Engine | None], lo: float, hi: float, at_lo: Engine, steps: int
             ) -> tuple[float, Engine]:
    """The largest x in [lo, hi] found by `steps` geometric halvings at which ok(x) gives an engine
    (`at_lo`, lo's), with that engine."""
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        e = ok(mid)
        if e is not None:
            lo, at_lo = mid, e
        else:
            hi = mid
    return lo, at_lo


def shorter_fitting(build: Build, p0: float, rate_hz: float) -> tuple[float, Engine] | None:
    """The longest period under p0 (s) at which the walk builds with the stroke it has at the shortest
    period tried (FIT_MIN_FRAMES frames: the bounce negligible) kept whole: bisected, rounded down to
    0.01 s when that still fits. None when not even the shortest fits."""
    p_lo = FIT_MIN_FRAMES / rate_hz
    short = _try(build, period=p_lo) if p_lo < p0 else None
    if short is None:
        return None
    whole = WHOLE_STROKE * short.stroke_m

    def fits(p: float) -> Engine | None:
        e = _try(build, period=p)
        return e if e is not None and e.stroke_m >= whole else None
    lo, best = _largest(fits, p_lo, p0, short, BISECT_STEPS)
    nice = _nice(lo, up=False)
    e = fits(nice) if nice >= p_lo else None
    return (nice, e) if e is not None else (lo, best)


def fit_reach(build: Build, figure: Figure, gait: str | None, rate_hz: float) -> Fit:
    """The walk as asked (period and speed unset), or, when it is out of reach (a flight gait's bounce),
    at the longest shorter period with the default stroke whole (`shorter_fitting`). Raises the walk's
    own refusal when no shorter period fits."""
    try:
        first = build()
    except UnreachableError as e:
        refusal = e
    else:
        if walks(first):
            return Fit(first)
        refusal = UnreachableError(f"at the default period a foot leaves its target by more than "
                                   f"{UNREACHABLE_M * 1000:g} mm within {CHECK_PERIODS} periods")
    p0 = default_period(figure, gait)
    got = shorter_fitting(build, p0, rate_hz)
    if got is None:
        shortest = FIT_MIN_FRAMES / rate_hz
        raise UnreachableError(f"{refusal}; no period from {shortest:g} s ({FIT_MIN_FRAMES} frames at {rate_hz:g} Hz, "
                               f"the shortest a fit tries) to {p0:g} s (the default) fits: a faster --rate, a "
                               f"gait without a flight phase, or --kinematic") from None
    period, engine = got
    return Fit(engine, period_s=period,
               note=f"period {period:g} s: at {p0:g} s (the default) the feet go out of reach (the bounce under "
                    f"the dynamics grows with the period squared); {period:g} s is the longest that keeps the "
                    f"stroke whole")


def _up(build: Build, ratio: Ratio, engine: Engine, r: float, **kw) -> tuple[float, Engine] | None:
    """The fastest period at or above `engine`'s (whose ratio is r > 1) that passes `ratio`, with the
    other arguments `kw`: stepped up by the ratio (a step out of reach halved back towards the last),
    bisected, rounded up to 0.01 s and checked; None when no step passes (the reach's edge met, or
    MAX_STEPS_UP steps)."""
    lo = engine.gait.period_s
    hi: tuple[float, Engine] | None = None
    for _ in range(MAX_STEPS_UP):
        p = min(lo * max(r, 1.0) * STEP_MARGIN, MAX_DURATION_S)
        e = _try(build, period=p, **kw)
        while e is None and p > lo * STEP_MARGIN:
            p = math.sqrt(lo * p)
            e = _try(build, period=p, **kw)
        if e is None:
            return None
        r = ratio(e)
        if r <= 1.0:
            hi = (p, e)
            break
        lo = p
    if hi is None:
        return None
    for _ in range(BISECT_STEPS // 2):
        mid = math.sqrt(lo * hi[0])
        e = _try(build, period=mid, **kw)
        if e is not None and ratio(e) <= 1.0:
            hi = (mid, e)
        else:
            lo = mid
    nice = _nice(hi[0], up=True)
    e = _try(build, period=nice, **kw)
    return (nice, e) if e is not None and ratio(e) <= 1.0 else hi


def _shrunk(build: Build, ratio: Ratio, period_s: float, free_stroke: bool, free_step: bool
            ) -> tuple[float, Engine] | None:
    """At period_s: the largest factor (≤ 1) of the default stroke and step height (those free) that
    passes `ratio`, with its engine, or None."""
    base = _try(build, period=period_s)
    if base is None:
        return None

    def at(s: float) -> Engine | None:
        kw = {}
        if free_stroke:
            kw["stroke"] = s * base.stroke_m
        if free_step:
            kw["step_height"] = s * base.step_height_m
        e = _try(build, period=period_s, **kw)
        return e if e is not None and ratio(e) <= 1.0 else None
    least = at(MIN_SHRINK)
    return None if least is None else _largest(at, MIN_SHRINK, 1.0, least, BISECT_STEPS // 2 + 1)


def fit_speed(build: Build, ratio: Ratio, start: Fit, free_stroke: bool, free_step: bool,
              what: str = "the servos", quick: Ratio | None = None) -> Fit:
    """`start` (the walk as asked, period and speed unset, `fit_reach`ed) when it passes `ratio`; else
    the fastest period above it that passes; else the walk with its stroke and step height (those
    `free_stroke`, `free_step`: not given) shrunk by the largest factor that passes, at the best of a
    few periods. PodaError when nothing passes. `what`: whose limit `ratio` is, for the note.
    `quick`: a cheaper ratio (fewer frames) the search uses; its answer is checked with `ratio`, and
    searched again with `ratio` when it fails."""
    if quick is not None and ratio(start.engine) > 1.0:
        got = _fit_speed(build, quick, start, free_stroke, free_step, what)
        if ratio(got.engine) <= 1.0:
            return got
    return _fit_speed(build, ratio, start, free_stroke, free_step, what)


def _fit_speed(build: Build, ratio: Ratio, start: Fit, free_stroke: bool, free_step: bool, what: str) -> Fit:
    e0 = start.engine
    r0 = ratio(e0)
    if r0 <= 1.0:
        return start
    p0 = e0.gait.period_s
    fixed = {k: v for k, v in (("stroke", start.stroke_m), ("step_height", start.step_height_m)) if v is not None}
    up = _up(build, ratio, e0, r0, **fixed)
    if up is not None:
        return Fit(up[1], period_s=up[0], note=f"period {up[0]:g} s, the fastest {what} follow (at {p0:.3g} s a "
                                              f"joint needs {r0:.2f}× its servo's speed)")
    best: tuple[float, float, Engine] | None = None
    if free_stroke or free_step:
        p_lo = FIT_MIN_FRAMES / e0.rate_hz
        for p in sorted({max(p0 * f, p_lo) for f in SHRINK_AT}, reverse=True):
            got = _shrunk(build, ratio, p, free_stroke, free_step)
            if got is not None and (best is None or got[0] > best[0] * 1.01):
                best = (got[0], p, got[1])
    if best is None:
        raise PodaError(f"no period {what} follow: at {p0:.3g} s a joint needs {r0:.2f}× its servo's speed, a "
                        f"longer period puts the feet out of reach under the bounce"
                        + (", and no shorter stroke and step pass either" if free_stroke or free_step else "")
                        + "; try --kinematic (no bounce)")
    s, p, e = best
    return Fit(e, period_s=p, stroke_m=e.stroke_m if free_stroke else None,
               step_height_m=e.step_height_m if free_step else None,
               note=f"period {p:.3g} s, stroke {e.stroke_m * 1000:.1f} mm, step height {e.step_height_m * 1000:.1f} mm "
                    f"({s:.0%} of the default's): no period {what} follow with the default stroke and step "
                    f"(at {p0:.3g} s a joint needs {r0:.2f}× its servo's speed; a longer period's bounce goes out "
                    f"of reach)")


def slower(build: Build, ratio: Ratio, engine: Engine, given: str, free_stroke: bool, free_step: bool
           ) -> str | None:
    """What a refusal of `engine` (ratio > 1) suggests, computed and checked: for `given` "period", the
    walk `fit_speed` finds from it (the fastest longer period that passes, "--period 1.8", else with the
    free stroke and step shrunk, "--period 0.67 --stroke 0.030 --step-height 0.015"); for "speed", the
    fastest speed that passes ("--speed 0.05"); None when none was found."""
    if given == "period":
        try:
            got = fit_speed(build, ratio, Fit(engine), free_stroke, free_step)
        except PodaError:
            return None
        flags = (("period", got.period_s), ("stroke", got.stroke_m), ("step-height", got.step_height_m))
        return " ".join(f"--{flag} {value:.3g}" for flag, value in flags if value is not None)
    lo, hi, ok = 0.0, engine.gait.speed_mps, None
    for _ in range(BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        e = _try(build, speed=mid)
        if e is not None and ratio(e) <= 1.0:
            lo, ok = mid, mid
        else:
            hi = mid
    if ok is None:
        return None
    nice = math.floor(ok * 1000) / 1000
    e = _try(build, speed=nice) if nice > 0 else None
    return f"--speed {nice:g}" if e is not None and ratio(e) <= 1.0 else f"--speed {ok:.4g}"
