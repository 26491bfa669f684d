"""Flags shared by the commands that run the engine (walk, plot, preview)."""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np

from ..bridge.rig import Rig
from ..config import bounds
from ..errors import PodaError, UnreachableError
from ..figure.loader import load_figure
from ..figure.model import Figure
from ..live.performance import engine_args
from ..locomotion.engine import BLOCK_FRAMES, DEFAULT_JOINT_SPEED_RAD_S, Engine
from ..locomotion.tempo import shorter_fitting
from . import _flags as flags
from ._flags import file_name, real
from ._tempo import fit

#: the most frames a run without a rig computes (it keeps them all: ~0.5 kB each): ~3 h at 100 Hz
MAX_OFFLINE_FRAMES = 1_000_000


def add_walk_flags(p, seconds: float | None = 10.0) -> None:
    p.add_argument("figure", metavar="FIGURE", type=file_name,
                   help="a figure TOML file or a shipped figure's name")
    p.add_argument("--gait", help="a named gait (walk, trot, pace, canter, gallop_transverse, gallop_rotary, "
                                  "bound, pronk, tripod, ripple, wave, run) or one of the figure's [gaits]")
    p.add_argument("--path", type=file_name,
                   help="straight[:L], circle[:R], eight[:R] (metres) or a path FILE.toml")
    p.add_argument("--speed", type=real(0.0, bounds.MAX_SPEED_MPS, unit="m/s"), metavar="M_PER_S",
                   help="body speed (m/s)")
    p.add_argument("--stroke", type=real(0.0, bounds.MAX_LENGTH_M, lo_open=True, unit="m"), metavar="M",
                   help="stroke: distance the body travels per support (m)")
    p.add_argument("--period", type=real(0.0, bounds.MAX_DURATION_S, lo_open=True, unit="s"), metavar="S",
                   help="gait period (s), instead of --speed")
    p.add_argument("--step-height", type=real(0.0, bounds.MAX_LENGTH_M, unit="m"), metavar="M",
                   help="height of the default step (m)")
    p.add_argument("--rate", type=real(bounds.MIN_RATE_HZ, bounds.MAX_RATE_HZ, unit="Hz"), metavar="HZ",
                   help=f"frame rate, {bounds.MIN_RATE_HZ:g}..{bounds.MAX_RATE_HZ:g} Hz (default "
                        f"{bounds.DEFAULT_RATE_HZ:g}, or the fastest the rig's buses keep with a margin)")
    d = p.add_argument_group("dynamics (PODA's simple dynamics; defaults from the figure's [dynamics])")
    d.add_argument("--kinematic", action="store_true",
                   help="no dynamics: the body follows the path exactly at the commanded speed")
    d.add_argument("--mass", type=real(0.0, bounds.MAX_MASS_KG, lo_open=True, unit="kg"), metavar="KG",
                   help="body mass (kg)")
    d.add_argument("--gravity", type=real(0.0, bounds.MAX_GRAVITY_MPS2, lo_open=True, unit="m/s²"), metavar="M_PER_S2",
                   help="gravity (m/s², default 9.81)")
    d.add_argument("--vertical-force", type=real(0.0, bounds.MAX_FORCE_N, lo_open=True, unit="N"), metavar="N",
                   help="each leg's upward force in support (N; default: the force eq. 13 asks for)")
    d.add_argument("--max-force", type=real(0.0, bounds.MAX_FORCE_N, lo_open=True, unit="N"), metavar="N",
                   help="each supporting leg's largest horizontal force (N), eq. 14")
    if seconds is not None:
        p.add_argument("--seconds", type=flags.seconds, default=seconds, metavar="S",
                       help=f"how long to run (default {seconds:g})")


def stream_rate(args, rig: Rig) -> None:
    """Without --rate, a stream to `rig` runs at the rate its buses keep (`Rig.default_rate_hz`: 100 Hz,
    or less where a bus's wire cannot keep that, said on stderr); written to `args.rate`."""
    if args.rate is None:
        args.rate = rig.default_rate_hz(args.feedback_every)
        if args.rate != bounds.DEFAULT_RATE_HZ:
            print(f"rate {args.rate:g} Hz: the fastest {rig.path.stem}'s buses keep with a margin (--rate to "
                  f"choose)", file=sys.stderr)


def offline_frames(args, rate_hz: float) -> int:
    """The frames of `--seconds` at `rate_hz` for a run without a rig, which keeps every frame: refuses
    0 and inf (until Ctrl-C: only streaming to a rig ends that way) and more than MAX_OFFLINE_FRAMES."""
    s = args.seconds
    if s == 0 or math.isinf(s):
        raise PodaError(f"--seconds {s:g}: runs until Ctrl-C only when streaming to a rig (--rig); "
                        f"give a finite --seconds > 0")
    n = int(round(s * rate_hz))
    if n > MAX_OFFLINE_FRAMES:
        raise PodaError(f"--seconds {s:g} at {rate_hz:g} Hz is {n} frames; a run without a rig keeps every "
                        f"frame in memory: at most {MAX_OFFLINE_FRAMES}")
    return n


def engine_from_args(args, figure: Figure | None = None, rig: Rig | None = None,
                     block_frames: int = BLOCK_FRAMES) -> Engine:
    """The engine the walk flags ask for: of `figure` (a rig's, `figure_for_rig`) or of the FIGURE
    argument, then for a run without a rig (`--seconds` checked for one). With `rig`, its servos'
    speeds are the joints' speed limits (postures and aiming move under them; joints no servo drives
    keep the engine's default). `block_frames`: the frames computed at a time (the frames do not
    depend on it; a live run keeps it small so no one computation holds the clock thread long).

    With neither --period nor --speed the tempo is fitted (`_tempo.fit`: a period the legs reach
    under the bounce and, with `rig`, the fastest the servos follow); what it chose is written back to
    `args` (so a recording's settings re-build this engine) and said on stderr."""
    if args.rate is None:
        args.rate = bounds.DEFAULT_RATE_HZ
    if figure is None:
        if getattr(args, "seconds", None) is not None:
            offline_frames(args, args.rate)
        figure = load_figure(args.figure)
    build = engine_builder(args, figure, rig, block_frames)
    if args.period is None and args.speed is None:
        return fit(args, build, figure, rig)
    try:
        return build()
    except UnreachableError as e:
        shorter = shorter_fitting(build, args.period, args.rate) if args.period is not None else None
        if shorter is None:
            raise
        raise UnreachableError(f"{e}; --period {shorter[0]:g} fits (checked)") from None


def engine_builder(args, figure: Figure, rig: Rig | None, block_frames: int = BLOCK_FRAMES):
    """`build(**changes)`: the engine the walk flags ask for, with `period`, `speed`, `stroke` or
    `step_height` replaced by `changes` (the tempo fit's trials)."""
    changes = {k: v for k, v in (("mass_kg", args.mass), ("gravity_mps2", args.gravity),
                                 ("vertical_force_n", args.vertical_force), ("max_force_n", args.max_force))
               if v is not None}
    speeds = None
    if rig is not None:
        speeds = np.where(np.isfinite(rig.max_speed_rad_s), rig.max_speed_rad_s, DEFAULT_JOINT_SPEED_RAD_S)
    dynamics = replace(figure.dynamics, **changes)

    def build(**kw) -> Engine:
        walk = {"speed": args.speed, "period": args.period, "stroke": args.stroke, "step_height": args.step_height}
        walk.update(kw)
        return Engine(figure, gait=args.gait, path=args.path, rate_hz=args.rate, kinematic=args.kinematic,
                      dynamics=dynamics, joint_speed_rad_s=speeds, block_frames=block_frames, **walk)
    return build


def figure_for_rig(name: str, rig: Rig) -> Figure:
    """The figure FIGURE names, to drive `rig`: refused (one line) unless its joints are the rig's,
    in order. The named file is what the engine walks (edits to it take effect); the rig's joint
    limits and servo speeds stay the rig's."""
    figure = load_figure(name)
    if figure.joint_names != rig.figure.joint_names:
        theirs = set(figure.joint_names) ^ set(rig.figure.joint_names)
        why = f"e.g. {sorted(theirs)[0]} is in one and not the other" if theirs else "in another order"
        raise PodaError(f"{name}: its joints are not those of the rig {rig.path}'s figure "
                        f"'{rig.figure.name}' ({why}); name a figure with the rig's joints")
    return figure


#: the walk flags an engine is built from → their `engine_args` keys (the rest are the engine's own)
_ENGINE_FLAGS = {"gait": "gait", "path": "path", "speed": "speed_mps", "period": "period_s", "stroke": "stroke_m",
                 "step_height": "step_height_m"}


def settings_of(engine: Engine, args) -> dict:
    """What a recording keeps of how it was made: the walk, and `engine`, the Engine's arguments a
    re-run of its performance builds the engine from (poda_hw.live.performance)."""
    g = engine.gait
    return {"figure": str(engine.figure.source), "gait": g.name, "path": engine.path.name,
            "speed_mps": g.speed_mps, "stroke_m": g.stroke_m, "period_s": g.period_s, "duty": g.duty,
            "phase": g.phase.tolist(), "rate_hz": engine.rate_hz,
            "step_height_m": engine.step_height_m, "seconds": getattr(args, "seconds", None),
            "kinematic": engine.kinematic,
            "engine": engine_args(**{key: getattr(args, flag, None) for flag, key in _ENGINE_FLAGS.items()},
                                  rate_hz=engine.rate_hz, kinematic=engine.kinematic, dynamics=engine.dynamics,
                                  joint_speed_rad_s=engine.joint_speed_rad_s, block_frames=engine.block_frames)}
