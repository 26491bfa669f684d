"""`poda tune FIGURE --gait G [--rig RIG] [--path P] [--budget N] [--jobs J]`: search the gait's period,
duty, stroke, step height and lift timing in physics, show the best candidates, and write the winner
as the figure's `[gaits.G]` table.

Every candidate passes the engine's checks (reach; with --rig its servos' speeds, by the pre-flight
`poda walk --rig` runs) before it is simulated, as `poda preview --physics` would, for --distance of
commanded distance, closed loop (the engine steered from the measured pose, as the physics table
runs) unless --open-loop. The bar is the physics table's (docs/mujoco.md): ≥ 90 % of the commanded
distance, heading error ≤ 10°, no fall. The search (a seeded Latin hypercube, then an evolution
strategy around the best) spends at most --budget previews, --jobs at a time, and gives the same
answer for the same --seed. The search starts from the figure's own [gaits.G] as shipped (previewed as
the reference even where its frames leave the legs' reach; then it is never the winner). One preview
is not repeatable for a chaotic gait: the --confirm best candidates are previewed --reruns times more,
their settings jittered by up to 1 mm / 1 %, and ranked by their worst run. The winner, when it meets
the bar in every run, is written into the figure file (the old one kept as FILE.bak), or to --out FILE
(a shipped figure is never written: --out is needed).
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from typing import TYPE_CHECKING

from ..bridge.rig import load_rig
from ..errors import PodaError
from ..figure.loader import load_figure
from ..locomotion.gait import NAMES
from ._common import figure_for_rig
from ._flags import file_name, integer, real
from ._gaitwrite import conflicts, writable_target, write_gait
from ._tempo import DEFAULT_PREFLIGHT_S, servo_ratio

#: the tuner's re-runs (poda_hw.sim.tune.CONFIRM, RERUNS; repeated here so --help needs no MuJoCo)
CONFIRM, RERUNS = 3, 2

if TYPE_CHECKING:
    from ..sim.tune import Outcome

#: at most this many processes (previews in parallel)
MAX_JOBS = 64
#: the most previews a search may be given
MAX_BUDGET = 10_000


def register(sub) -> None:
    p = sub.add_parser("tune", help="search a gait's timing and step in physics; write the best as [gaits.G]",
                       description=__doc__)
    p.add_argument("figure", metavar="FIGURE", type=file_name, help="a figure TOML file or a shipped figure's name")
    p.add_argument("--gait", required=True, help="the gait to tune: a named gait or one of the figure's [gaits]")
    p.add_argument("--rig", type=file_name, default=None,
                   help="a rig driving the figure: its servos are the actuators, their speeds a check")
    p.add_argument("--path", type=file_name, default="straight:3",
                   help="the path walked (default straight:3; circle:R, eight:R, a path FILE.toml)")
    p.add_argument("--distance", type=real(0.05, 100.0, unit="m"), default=2.0, metavar="M",
                   help="commanded distance of each preview (m, default 2: the physics table's)")
    p.add_argument("--open-loop", action="store_true",
                   help="preview the engine's frames as planned (default: closed loop, steered from the "
                        "measured pose, as the physics table)")
    p.add_argument("--budget", type=integer(1, MAX_BUDGET), default=40, metavar="N",
                   help="physics previews to spend (default 40)")
    p.add_argument("--jobs", type=integer(1, MAX_JOBS), default=2, metavar="J",
                   help="previews in parallel, one process each (default 2)")
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0, help="the search's seed (default 0)")
    p.add_argument("--top", type=integer(1, 100), default=5, metavar="K", help="candidates shown (default 5)")
    p.add_argument("--confirm", type=integer(0, 100), default=CONFIRM, metavar="K",
                   help=f"the best K candidates re-run before a winner is taken (default {CONFIRM}; 0: none)")
    p.add_argument("--reruns", type=integer(1, 100), default=RERUNS, metavar="R",
                   help=f"re-runs of each, jittered by up to 1 mm / 1 %% (default {RERUNS}); ranked by the worst")
    p.add_argument("--out", type=file_name, default=None, metavar="FILE.toml",
                   help="write the tuned figure here (a new file) instead of into FIGURE")
    p.add_argument("--no-write", action="store_true", help="only show the candidates")
    p.set_defaults(func=run)


def servo_refusal(rig_path: str, distance_m: float, engine) -> str | None:
    """Why the rig's servos cannot follow `engine`'s walk (the pre-flight's check over its window of
    the preview's run), or None."""
    from ..sim.tune import rig_of
    rig = rig_of(rig_path)
    window = min(DEFAULT_PREFLIGHT_S, distance_m / engine.gait.speed_mps)
    ratio = servo_ratio(rig, window)(engine)
    if ratio > 1.0:
        return f"a joint needs {ratio:.2f}× its servo's speed ({rig.path.stem}'s pre-flight)"
    return None


class _Bar:
    """The progress bar (a terminal's only): previews done of the budget, the best score so far."""

    def __init__(self, bar, budget: int):
        self.bar, self.budget, self.previews = bar, budget, 0
        self.best: Outcome | None = None

    def done(self, outcome: Outcome) -> None:
        if outcome.report is None:
            return
        self.previews += 1
        best = outcome if self.best is None or outcome.merit > self.best.merit else self.best
        self.best = best
        meets = " (meets the bar)" if best.passes else ""
        self.bar.update(1, f"{self.previews}/{self.budget}, best {best.score:.3f}{meets}")


def run(args) -> int:
    from ..sim.tune import BAR_DISTANCE_OF_COMMANDED, BAR_HEADING_DEG, Walk, distance_ratio, heading_deg, ranked, tune
    from ..sim.video import Progress

    source, target = writable_target(args.figure, args.out) if not args.no_write else (None, None)
    figure = load_figure(args.figure)
    if not args.no_write and (why := conflicts(figure)):
        raise PodaError(why.replace("{gait}", args.gait))
    rig = load_rig(args.rig) if args.rig else None
    if rig is not None:
        figure_for_rig(args.figure, rig)
    walk = Walk(figure=str(figure.source), gait=args.gait, path=args.path, distance_m=args.distance,
                rig=str(rig.path) if rig else None, closed_loop=not args.open_loop,
                check=partial(servo_refusal, str(rig.path), args.distance) if rig else None)
    total = args.budget + args.confirm * args.reruns
    progress = _Bar(Progress(total, f"tune {figure.name} {args.gait}", log=False), total)
    try:
        if args.jobs > 1:
            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                space, outcomes = tune(walk, args.budget, args.seed, pool, progress.done, args.confirm, args.reruns)
        else:
            space, outcomes = tune(walk, args.budget, args.seed, None, progress.done, args.confirm, args.reruns)
    finally:
        progress.bar.close()
    simulated = [o for o in outcomes if o.report is not None]
    best_first = ranked(outcomes)
    start = outcomes[0]
    shown = best_first[:args.top] + ([start] if start.report is not None and start not in best_first[:args.top]
                                     else [])
    reruns = sum(len(o.reruns) for o in outcomes)
    loop = "open" if args.open_loop else "closed"
    print(f"{figure.name}, gait {args.gait}, {args.path}, {args.distance:g} m, {loop} loop: {len(simulated)} previews "
          f"and {reruns} re-runs (seed {args.seed}); bar: ≥ {BAR_DISTANCE_OF_COMMANDED:.0%} of the distance, heading ≤ "
          f"{BAR_HEADING_DEG:g}°, no fall" + (", in every run" if reruns else ""))
    if start.report is None:
        print(f"the start (#0) is refused before its preview: {start.refused}")
    elif start.out_of_reach:
        print(f"the start (#0, the figure's own) is previewed as it is, but its frames leave the legs' reach "
              f"(the engine's 0.1 mm bound), so it is not a candidate: {start.out_of_reach}")
    print("\n".join(table(shown, [k.name for k in space.knobs], start)))
    refused = [o for o in outcomes if o.refused]
    if refused:
        first = refused[0]
        print(f"{len(refused)} candidates refused before their preview (e.g. #{first.index}: {first.refused})")
    if not best_first or not best_first[0].passes_every_run:
        print("no candidate meets the bar" + (" in every run" if reruns else "") + "; nothing written (a larger "
              "--budget, another --path, or another gait)", file=sys.stderr)
        return 1
    best = best_first[0]
    if args.no_write:
        return 0
    assert source is not None and target is not None
    base = args.gait if args.gait in NAMES and args.gait not in figure.gaits else None
    r = best.report
    runs = [o.report for o in best.reruns]
    worst = (f"; its {len(runs)} jittered re-runs ≥ {min(100 * distance_ratio(x) for x in runs):.0f} %, "
             f"≤ {max(heading_deg(x) for x in runs):.1f} deg") if runs else ""
    comment = (f"poda tune: {100 * distance_ratio(r):.0f} % of {args.distance:g} m on "
               f"{args.path} ({loop} loop), heading error {heading_deg(r):.1f} deg{worst} "
               f"(seed {args.seed}, {len(simulated)} previews" + (f", rig {rig.path.stem})" if rig else ")"))
    written = write_gait(source, target, args.gait, best.settings, base, comment)
    print(f"wrote [gaits.{args.gait}] (#{best.index}) to {written}" + (" (the old file kept as .bak)"
                                                                        if written == source else ""))
    return 0


def table(outcomes, knobs: list[str], start) -> list[str]:
    """Markdown rows of simulated candidates: their settings, speed, distance %, heading error,
    uprightness, fall, score, the worst re-run's score ("-": not re-run) and the bar (in every run);
    the start marked."""
    from ..sim.tune import distance_ratio, heading_deg, speed_of
    names = {"period_s": "period s", "duty": "duty", "stroke_m": "stroke mm", "step_height_m": "step mm",
             "step_lift": "lift", "step_land": "land"}
    scale = {"stroke_m": 1000.0, "step_height_m": 1000.0}
    head = ["#"] + [names[k] for k in knobs] + ["speed m/s", "distance %", "heading °", "upright", "fell", "score",
                                                 "worst re-run", "bar"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for o in outcomes:
        r = o.report
        label = f"{o.index} (start)" if o is start else str(o.index)
        cells = [label] + [f"{o.settings[k] * scale.get(k, 1.0):.3g}" for k in knobs]
        cells += [f"{speed_of(o.settings):.3f}", f"{100 * distance_ratio(r):.0f}", f"{heading_deg(r):.1f}",
                  f"{r['min_upright']:.3f}",
                  "yes" if r["fell"] else "no", f"{o.score:.3f}",
                  f"{min(x.score for x in o.reruns):.3f}" if o.reruns else "-",
                  "meets" if o.passes_every_run else "no"]
        rows.append("| " + " | ".join(cells) + " |")
    return rows
