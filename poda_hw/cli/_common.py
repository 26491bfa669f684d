"""Flags shared by the commands that run the engine (walk, plot, preview)."""

from __future__ import annotations

from dataclasses import replace

from ..errors import PodaError
from ..figure.loader import load_figure
from ..locomotion.engine import Engine


def add_walk_flags(p, seconds: float | None = 10.0) -> None:
    p.add_argument("figure", metavar="FIGURE", help="a figure TOML file or a shipped figure's name")
    p.add_argument("--gait", help="a named gait (walk, trot, pace, canter, gallop_transverse, gallop_rotary, "
                                  "bound, pronk, tripod, ripple, wave, run) or one of the figure's [gaits]")
    p.add_argument("--path", help="straight[:L], circle[:R], eight[:R] (metres) or a path FILE.toml")
    p.add_argument("--speed", type=float, metavar="M_PER_S", help="body speed (m/s)")
    p.add_argument("--stroke", type=float, metavar="M", help="stroke: distance the body travels per support (m)")
    p.add_argument("--period", type=float, metavar="S", help="gait period (s), instead of --speed")
    p.add_argument("--step-height", type=float, metavar="M", help="height of the default step (m)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="frame rate (default 100)")
    d = p.add_argument_group("dynamics (PODA's simple dynamics; defaults from the figure's [dynamics])")
    d.add_argument("--kinematic", action="store_true",
                   help="no dynamics: the body follows the path exactly at the commanded speed")
    d.add_argument("--mass", type=float, metavar="KG", help="body mass (kg)")
    d.add_argument("--gravity", type=float, metavar="M_PER_S2", help="gravity (m/s², default 9.81)")
    d.add_argument("--vertical-force", type=float, metavar="N",
                   help="each leg's upward force in support (N; default: the force eq. 13 asks for)")
    d.add_argument("--max-force", type=float, metavar="N",
                   help="each supporting leg's largest horizontal force (N), eq. 14")
    if seconds is not None:
        p.add_argument("--seconds", type=float, default=seconds, metavar="S",
                       help=f"how long to run (default {seconds:g})")


def positive(args, *names) -> None:
    """Refuse a non-positive value of a numeric flag, naming it."""
    for n in names:
        v = getattr(args, n, None)
        if v is not None and not v > 0:
            raise PodaError(f"--{n.replace('_', '-')} must be > 0, got {v}")


def engine_from_args(args) -> Engine:
    positive(args, "rate", "stroke", "period", "mass", "gravity", "vertical_force", "max_force", "seconds")
    if args.speed is not None and args.speed < 0:
        raise PodaError(f"--speed must be >= 0, got {args.speed}")
    figure = load_figure(args.figure)
    changes = {k: v for k, v in (("mass_kg", args.mass), ("gravity_mps2", args.gravity),
                                 ("vertical_force_n", args.vertical_force), ("max_force_n", args.max_force))
               if v is not None}
    return Engine(figure, gait=args.gait, path=args.path, speed=args.speed, rate_hz=args.rate,
                  stroke=args.stroke, period=args.period, step_height=args.step_height,
                  kinematic=args.kinematic, dynamics=replace(figure.dynamics, **changes))


def settings_of(engine: Engine, args) -> dict:
    g = engine.gait
    return {"figure": str(engine.figure.source), "gait": g.name, "path": engine.path.name,
            "speed_mps": g.speed_mps, "stroke_m": g.stroke_m, "period_s": g.period_s, "duty": g.duty,
            "phase": g.phase.tolist(), "rate_hz": engine.rate_hz,
            "step_height_m": engine.step_height_m, "seconds": getattr(args, "seconds", None),
            "kinematic": engine.kinematic}
