"""Tuning one gait of a figure in physics (`poda tune`): candidates are settings of the gait's
`[gaits.NAME]` table, each checked by the engine and simulated as `poda preview --physics` runs it,
scored against the physics table's bar, searched by `poda_hw.sim.search`.

- **Settings** (`KNOBS`): `period_s`, `duty`, `stroke_m`, `step_height_m`, and the default step's lift
  timing `step_lift`, `step_land` (poda_hw.locomotion.gaitwalk) — what a `[gaits.NAME]` table holds,
  so the winner written there walks exactly as it was simulated. The search box (`space_around`) is
  set around the start: period ×0.6–2, duty −0.1…+0.25, stroke ×0.5–1.25, step height ×0.5–2,
  lift and land 0.05–0.35; period, stroke and height on log scales. A figure whose every leg has its
  own `step` keys is tuned on period, duty and stroke only.
- **The start** (`start_settings`): the figure's own `[gaits.G]` as shipped (what the physics table
  previews: its period even where its frames leave the legs' reach, as the PODA bound's swinging front
  legs do at 0.4 s); for a gait the figure has no table for, or one the engine refuses to build,
  the walk `poda preview FIGURE --gait G --physics` takes ([locomotion], else the library's; a flight
  gait's period shortened to reach, as the tempo fit does). The start is previewed whatever its
  reach, as the reference the candidates are measured against; out of reach it is shown so, never
  written (it is the figure's already), and the search is not refined around it (its score is told
  as a refusal's).
- **Checks before a candidate is simulated** (`evaluate`): no slower than `min_speed_mps`; the engine
  builds (the plan's reach, the bounce); its first three periods keep every foot on its target
  (`tempo.walks`: the engine's residual bound, 0.1 mm, on every leg and frame); and the caller's
  `check` (`poda tune --rig`: the rig's servos' speeds, by the very pre-flight `poda walk --rig`
  runs). A refused candidate costs no preview.
- **The preview**: the candidate walks `distance_m` of commanded distance (the table's 2 m), in
  physics, with the rig's servos as actuators when a rig is given, ending early once it is down;
  closed loop (the engine steered from the measured pose, `steering.PoseSteering`: the physics
  table's default, what a user previewing a path asks) unless `Walk.closed_loop` is False (the
  engine's frames as planned, `poda tune --open-loop`).
- **The bar** (`meets_bar`, bench/physics_table.py's): distance along the path ≥ 90 % of the commanded
  distance, heading error ≤ 10° against both the engine's body heading and the path's tangent, min
  uprightness > 0.8, no fall. **The score** (`score`, higher is better, 1 the best): the distance
  ratio up to 1 (less half of any excess over 110 %), less the worse heading error / 90°, less
  (1 − min uprightness), less 1 for a fall, less SCORE_SLOWER × the fraction by which the candidate
  walks slower than the start (a slower walk meets the bar more easily; tuning should not buy it
  with the walk's speed alone). The search maximises the score plus 1 for meeting the bar.
- **Re-runs** (`confirm`): one preview is not repeatable for a chaotic gait (the PODA bound's best
  candidates re-run with their settings rounded to 1 mm / 1 ms gave 86 % → 89 % and 20° off, or a
  fall). Before a winner is written the CONFIRM best candidates are previewed again RERUNS times each,
  their settings jittered (`jittered`: each length by up to JITTER_M, each other setting by up to
  JITTER_OF of itself, seeded), and ranked by their worst run (`worst_merit`); a winner meets the bar
  in every run.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from ..bridge.rig import Rig, load_rig
from ..config.bounds import DEFAULT_RATE_HZ
from ..errors import PodaError, UnreachableError
from ..figure.loader import load_figure
from ..figure.model import Figure
from ..locomotion.engine import DEFAULT_JOINT_SPEED_RAD_S, Engine
from ..locomotion.gait import Gait, named_gait
from ..locomotion.gaitwalk import DEFAULT_LIFT, GaitWalk
from ..locomotion.plan import UNREACHABLE_M
from ..locomotion.tempo import CHECK_PERIODS, fit_reach, out_of_reach, walks
from .preview import FALL_UPRIGHT, physics_preview
from .search import Search

#: the bar (issue 15, bench/physics_table.py): distance ≥ this fraction of the commanded distance
BAR_DISTANCE_OF_COMMANDED = 0.9
#: the bar: heading error (deg) against the engine's body heading and against the path's tangent
BAR_HEADING_DEG = 10.0
#: the score's heading term: this many degrees of error cost a whole unit
SCORE_HEADING_DEG = 90.0
#: the score's overshoot: distance ratio past this costs half its excess
SCORE_OVERSHOOT = 1.1
#: the commanded distance of a candidate's preview (m): the physics table's
DISTANCE_M = 2.0
#: the score's cost of walking slower than the start: this times the fraction slower
SCORE_SLOWER = 0.25
#: candidates slower than this fraction of the start's speed are refused (a crawl meets any bar)
MIN_SPEED_OF_START = 0.5
#: the search gives up after this many candidates per preview of the budget (most refused)
MAX_TRIES_PER_PREVIEW = 10
#: the re-runs: the best this many candidates, each previewed this many times more, jittered
CONFIRM = 3
RERUNS = 2
#: a re-run's jitter: lengths (m) by up to this, the other settings by up to this fraction of themselves
JITTER_M = 0.001
JITTER_OF = 0.01
#: the settings that are lengths (m), jittered by JITTER_M
LENGTH_KNOBS = ("stroke_m", "step_height_m")

#: the tuned settings, in the order a table shows them
KNOBS = ("period_s", "duty", "stroke_m", "step_height_m", "step_lift", "step_land")
#: the settings of the default step (a figure whose every leg has its own keys has none)
STEP_KNOBS = ("step_height_m", "step_lift", "step_land")


@dataclass(frozen=True)
class Knob:
    """One setting's range [lo, hi], searched on a log scale when `log` (a positive quantity whose
    effect goes with its ratio: a period, a length)."""

    name: str
    lo: float
    hi: float
    log: bool

    def value(self, u: float) -> float:
        """The setting at u in [0, 1]."""
        u = float(np.clip(u, 0.0, 1.0))
        return self.lo * (self.hi / self.lo) ** u if self.log else self.lo + (self.hi - self.lo) * u

    def unit(self, v: float) -> float:
        """Where the setting v lies in [0, 1] (clipped)."""
        if self.log:
            u = math.log(v / self.lo) / math.log(self.hi / self.lo)
        else:
            u = (v - self.lo) / (self.hi - self.lo)
        return float(np.clip(u, 0.0, 1.0))


@dataclass(frozen=True)
class Space:
    """The search box: one Knob per tuned setting."""

    knobs: tuple[Knob, ...]

    def settings(self, u) -> dict[str, float]:
        """{setting: value} at the point u (len(knobs),) of the unit cube."""
        return {k.name: k.value(x) for k, x in zip(self.knobs, u, strict=True)}

    def unit(self, settings: dict[str, float]) -> np.ndarray:
        return np.array([k.unit(settings[k.name]) for k in self.knobs])


def space_around(start: dict[str, float], own_steps: bool) -> Space:
    """The search box around the start's settings (module doc); without the step's settings when
    `own_steps` (every leg has its own step keys)."""
    p, d, s, h = start["period_s"], start["duty"], start["stroke_m"], start["step_height_m"]
    knobs = [Knob("period_s", 0.6 * p, 2.0 * p, True),
             Knob("duty", min(d, max(0.3, d - 0.1)), max(d, min(0.95, d + 0.25)), False),
             Knob("stroke_m", 0.5 * s, 1.25 * s, True)]
    if not own_steps:
        knobs += [Knob("step_height_m", 0.5 * h, 2.0 * h, True),
                  Knob("step_lift", 0.05, 0.35, False), Knob("step_land", 0.05, 0.35, False)]
    return Space(tuple(knobs))


@dataclass(frozen=True)
class Walk:
    """What every candidate of a tuning shares: the figure file, the gait, the path, the commanded
    distance (m), the rig file (None: the figure's own actuators), the start's speed (m/s; None:
    `tune` sets it; candidates under MIN_SPEED_OF_START of it are refused),
    `check(engine) -> refusal or None`, run on each built candidate before it is simulated (a
    picklable callable: the candidates run in other processes), and whether the previews are
    `closed_loop` (the physics table's default) or open loop."""

    figure: str
    gait: str
    path: str
    distance_m: float = DISTANCE_M
    rig: str | None = None
    start_speed_mps: float | None = None
    check: Callable[[Engine], str | None] | None = None
    closed_loop: bool = True


@dataclass
class Outcome:
    """A candidate's `settings`, and either why it was `refused` before its preview or the preview's
    `report` (`Report.as_dict()`); `of_start_speed` its speed over the start's; `index` its place in
    the search (0: the start)."""

    settings: dict[str, float]
    refused: str | None = None
    report: dict | None = None
    of_start_speed: float = 1.0
    index: int = field(default=0)
    #: why a previewed walk may not be written (the start out of the legs' reach); None: it may
    out_of_reach: str | None = None
    #: the re-runs' outcomes (`confirm`), jittered copies of these settings
    reruns: list[Outcome] = field(default_factory=list)

    @property
    def passes(self) -> bool:
        return self.report is not None and meets_bar(self.report)

    @property
    def writable(self) -> bool:
        """Previewed, and its walk within the engine's bounds: a winner may be written from it."""
        return self.report is not None and self.out_of_reach is None

    @property
    def worst_merit(self) -> float:
        """The least merit of this preview and its re-runs (a re-run refused: −inf)."""
        return min([self.merit] + [r.merit for r in self.reruns])

    @property
    def passes_every_run(self) -> bool:
        return self.passes and all(r.passes for r in self.reruns)

    @property
    def score(self) -> float:
        return score(self.report, self.of_start_speed) if self.report is not None else -math.inf

    @property
    def merit(self) -> float:
        """What the search maximises: the score, plus 1 for meeting the bar."""
        return self.score + (1.0 if self.passes else 0.0)


def heading_deg(r: dict) -> float:
    """A report's worse heading error (deg): against the engine's body heading or the path's tangent."""
    return max(r["heading_error_deg"], r["path_heading_error_deg"])


def distance_ratio(r: dict) -> float:
    c = r["commanded_distance_m"]
    return r["distance_m"] / c if c > 0 else 0.0


def meets_bar(r: dict) -> bool:
    """Whether a report (`Report.as_dict()`) meets the physics table's bar (module doc)."""
    return (distance_ratio(r) >= BAR_DISTANCE_OF_COMMANDED and heading_deg(r) <= BAR_HEADING_DEG
            and not r["fell"] and r["min_upright"] > FALL_UPRIGHT)


def score(r: dict, of_start_speed: float = 1.0) -> float:
    """A report's score (module doc): 1 for the commanded distance straight and upright, at the
    start's speed or faster (`of_start_speed`: the candidate's speed over the start's)."""
    ratio = distance_ratio(r)
    return (min(ratio, 1.0) - 0.5 * max(0.0, ratio - SCORE_OVERSHOOT) - heading_deg(r) / SCORE_HEADING_DEG
            - (1.0 - r["min_upright"]) - (1.0 if r["fell"] else 0.0)
            - SCORE_SLOWER * max(0.0, 1.0 - of_start_speed))


@lru_cache(maxsize=4)
def _figure(path: str) -> Figure:
    return load_figure(path)


@lru_cache(maxsize=4)
def rig_of(path: str) -> Rig:
    """The rig file `path`, loaded once per process."""
    return load_rig(path)


def _speeds(rig: Rig | None) -> np.ndarray | None:
    """The engine's joint speed limits under a rig (its servos'), None without one."""
    if rig is None:
        return None
    return np.where(np.isfinite(rig.max_speed_rad_s), rig.max_speed_rad_s, DEFAULT_JOINT_SPEED_RAD_S)


def start_settings(walk: Walk) -> dict[str, float]:
    """The start's settings (module doc): the figure's own [gaits.G] as shipped, else the walk
    `poda preview FIGURE --gait G --path P --physics` takes."""
    fig, rig = _figure(walk.figure), rig_of(walk.rig) if walk.rig else None

    def build(**kw) -> Engine:
        return Engine(fig, gait=walk.gait, path=walk.path, rate_hz=DEFAULT_RATE_HZ, joint_speed_rad_s=_speeds(rig),
                      **kw)
    try:
        own = build() if walk.gait in fig.gaits else None
    except UnreachableError:                       # the figure's own gait does not build: as preview takes it
        own = None
    e = own if own is not None else fit_reach(build, fig, walk.gait, DEFAULT_RATE_HZ).engine
    own = fig.gait_walks.get(walk.gait, GaitWalk())
    return {"period_s": e.gait.period_s, "duty": e.gait.duty, "stroke_m": e.stroke_m,
            "step_height_m": e.step_height_m, "step_lift": own.step_lift or DEFAULT_LIFT,
            "step_land": own.step_land or DEFAULT_LIFT}


def base_gait(fig: Figure, gait: str) -> Gait:
    """The gait a candidate varies: the figure's [gaits.NAME], else the library's."""
    if gait in fig.gaits:
        return fig.gaits[gait]
    return named_gait(gait, fig.hips_in_body(), fig.leg_names)


def candidate_figure(fig: Figure, gait: str, settings: dict[str, float]) -> Figure:
    """`fig` with its [gaits.NAME] table for `gait` replaced by the candidate's settings: what the
    figure file is once the candidate is written into it."""
    out = copy.copy(fig)
    g = base_gait(fig, gait).with_(duty=settings["duty"], period_s=settings["period_s"],
                                   stroke_m=settings["stroke_m"])
    out.gaits = {**fig.gaits, gait: g}
    out.gait_walks = {**fig.gait_walks, gait: GaitWalk(settings["stroke_m"], settings.get("step_height_m"),
                                                       settings.get("step_lift"), settings.get("step_land"))}
    return out


def speed_of(settings: dict[str, float]) -> float:
    """The body's speed (m/s) a candidate walks at: stroke over support time (eq. 7)."""
    return settings["stroke_m"] / (settings["duty"] * settings["period_s"])


def candidate_engine(walk: Walk, settings: dict[str, float]) -> Engine:
    """The candidate's engine, as the figure file with it written would build it (the period given:
    a [locomotion] period would not apply to it); raises PodaError when the engine refuses it."""
    fig, rig = _figure(walk.figure), rig_of(walk.rig) if walk.rig else None
    return Engine(candidate_figure(fig, walk.gait, settings), gait=walk.gait, path=walk.path,
                  rate_hz=DEFAULT_RATE_HZ, period=settings["period_s"], joint_speed_rad_s=_speeds(rig))


def evaluate(walk: Walk, settings: dict[str, float], start: bool = False) -> Outcome:
    """One candidate: refused by the first check it fails (module doc), else its physics preview.
    `start`: the start, previewed out of reach too (then marked `out_of_reach`, never written)."""
    speed = speed_of(settings)
    of_start = speed / walk.start_speed_mps if walk.start_speed_mps else 1.0
    if of_start < MIN_SPEED_OF_START:
        return Outcome(settings, refused=f"{speed:.3f} m/s, under {MIN_SPEED_OF_START:.0%} of the start's "
                                         f"{walk.start_speed_mps:.3f}", of_start_speed=of_start)
    try:
        engine = candidate_engine(walk, settings)
    except (PodaError, ValueError) as e:
        return Outcome(settings, refused=str(e).splitlines()[0])
    far = out_of_reach(engine) if start else None
    if not start and not walks(engine):
        return Outcome(settings, refused=f"a foot leaves its target by more than {UNREACHABLE_M * 1000:g} mm "
                                         f"within {CHECK_PERIODS} periods")
    why = walk.check(engine) if walk.check else None
    if why:
        return Outcome(settings, refused=why)
    rig = rig_of(walk.rig) if walk.rig else None
    rep = physics_preview(engine, walk.distance_m / engine.gait.speed_mps, rig=rig, stop_when_fallen=True,
                          closed_loop=walk.closed_loop)
    return Outcome(settings, report=rep.as_dict(), of_start_speed=of_start, out_of_reach=far)


def n_initial(budget: int) -> int:
    """The Latin hypercube's size for a budget of previews: half of it, 2 to 24."""
    return max(2, min(24, budget // 2))


OnDone = Callable[[Outcome], None]


def tune(walk: Walk, budget: int, seed: int = 0, executor: Executor | None = None,
         on_done: OnDone | None = None, confirm: int = CONFIRM, reruns: int = RERUNS
         ) -> tuple[Space, list[Outcome]]:
    """Search `walk`'s gait settings with at most `budget` physics previews: the start first (outcome
    0), then `Search`'s batches, each batch's candidates evaluated on `executor` (None: here, one at a
    time); then the best `confirm` candidates re-run `reruns` times each (`confirm_best`: their
    `reruns`). `on_done(outcome)` as each candidate ends; the outcomes come back in the order they were
    asked for, so a seed gives the same search however many processes run it."""
    if budget < 1:
        raise PodaError(f"--budget {budget}: at least 1 preview")
    fig = _figure(walk.figure)
    full = start_settings(walk)
    space = space_around(full, own_steps=all(c.step_keys for c in fig.legs))
    start = {k.name: full[k.name] for k in space.knobs}
    if walk.start_speed_mps is None:
        walk = replace(walk, start_speed_mps=speed_of(start))
    search = Search(space.unit(start), n_initial(budget), seed)
    outcomes: list[Outcome] = []
    done = on_done or (lambda o: None)
    previews = 0
    while previews < budget and len(outcomes) < MAX_TRIES_PER_PREVIEW * budget:
        points = search.ask(budget - previews)
        wanted = [start if not outcomes and k == 0 else space.settings(u) for k, u in enumerate(points)]
        batch = _run(walk, wanted, executor, done, start_first=not outcomes)
        for o in batch:
            o.index = len(outcomes)
            outcomes.append(o)
            previews += o.report is not None
        search.tell(points, [o.merit if o.writable else None for o in batch])      # not around a start out of reach
    confirm_best(walk, outcomes, confirm, reruns, seed, executor, done)
    return space, outcomes


def jittered(settings: dict[str, float], rng: np.random.Generator) -> dict[str, float]:
    """`settings` each moved by a uniform draw: a length (LENGTH_KNOBS) by up to JITTER_M, any other by
    up to JITTER_OF of itself."""
    out = {}
    for k, v in settings.items():
        u = float(rng.uniform(-1.0, 1.0))
        out[k] = v + u * JITTER_M if k in LENGTH_KNOBS else v * (1.0 + u * JITTER_OF)
    return out


def ranked(outcomes: list[Outcome]) -> list[Outcome]:
    """The writable outcomes best first: those re-run by their worst run (meeting the bar in every run
    first), ahead of the rest by their one preview."""
    ok = [o for o in outcomes if o.writable]
    rerun = sorted((o for o in ok if o.reruns), key=lambda o: (o.passes_every_run, o.worst_merit), reverse=True)
    once = sorted((o for o in ok if not o.reruns), key=lambda o: (o.passes, o.merit), reverse=True)
    return rerun + once


def confirm_best(walk: Walk, outcomes: list[Outcome], confirm: int, reruns: int, seed: int,
                 executor: Executor | None, done: OnDone) -> None:
    """Re-run the best `confirm` writable outcomes `reruns` times each, jittered (`jittered`, from a
    generator of `seed`, drawn in rank order), into their `reruns`."""
    best = sorted((o for o in outcomes if o.writable), key=lambda o: (o.passes, o.merit), reverse=True)[:confirm]
    if not best or reruns < 1:
        return
    rng = np.random.Generator(np.random.PCG64([seed, 1]))
    wanted = [jittered(o.settings, rng) for o in best for _ in range(reruns)]
    got = _run(walk, wanted, executor, done)
    for n, o in enumerate(best):
        o.reruns = got[n * reruns:(n + 1) * reruns]


def _run(walk: Walk, wanted: list[dict], executor: Executor | None, done: OnDone,
         start_first: bool = False) -> list[Outcome]:
    """Evaluate the settings `wanted`, returned in their order (the first as the start when
    `start_first`); `done` called as each ends."""
    starts = [start_first and k == 0 for k in range(len(wanted))]
    if executor is None:
        out = []
        for s, st in zip(wanted, starts):
            out.append(evaluate(walk, s, st))
            done(out[-1])
        return out
    futures = [executor.submit(evaluate, walk, s, st) for s, st in zip(wanted, starts)]
    for f in as_completed(futures):
        done(f.result())
    return [f.result() for f in futures]
