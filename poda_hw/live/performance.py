"""A performance: a recording with a commands table, and what it means — the engine it was recorded
from (the figure file's text in `config`, the engine's arguments in `settings`) run with its commands
(`poda_hw.live.script`). Re-running it gives the recorded frames; `check_rerun` proves it.

    perf = Performance.of(load("show.npz"), "show.npz")    # None: no commands table
    q, dq = check_rerun(rec, perf, "show.npz")              # re-run's q, max |Δq| (PodaError past REPLAY_TOL)
    frames = perf.frames(perf.frame_count)                  # the frames again, computed

The engine's arguments are `settings["engine"]` (`engine_args`: what `poda play` writes); a recording
without it (`poda walk --record`) is rebuilt from the walk settings (gait, path, speed, stroke, step
height, rate, kinematic; the figure's [dynamics]), which `check_rerun` then confirms or refutes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from ..bridge.recording import Recording
from ..config.bounds import MAX_CONFIG_BYTES
from ..config.schema import Source
from ..errors import PodaError
from ..figure.loader import figure_from_source
from ..figure.model import Dynamics, Figure
from ..locomotion.engine import BLOCK_FRAMES, Engine, Frame
from .commands import Command
from .script import Cue, Script, run_script

#: the most a re-run's frame may differ from the recorded one (rad for q, m for body and feet)
REPLAY_TOL = 1e-9
#: the most frames a block a recording may ask its re-run's engine for (a live drive's are 16, the default 64)
MAX_BLOCK_FRAMES = 1024
#: Engine keyword → its key in `engine_args`
_ARGS = {"gait": "gait", "path": "path", "speed": "speed_mps", "period": "period_s", "stroke": "stroke_m",
         "step_height": "step_height_m", "rate_hz": "rate_hz", "kinematic": "kinematic"}


def engine_args(*, gait: str | None = None, path: str | None = None, speed_mps: float | None = None,
                period_s: float | None = None, stroke_m: float | None = None, step_height_m: float | None = None,
                rate_hz: float = 100.0, kinematic: bool = False, dynamics: Dynamics | None = None,
                joint_speed_rad_s=None, block_frames: int = BLOCK_FRAMES) -> dict:
    """The JSON form of an Engine's arguments (None: the figure's or the default), `settings["engine"]`;
    `joint_speed_rad_s` (n,) the joints' speed limits (a rig's servos'), which time postures;
    `block_frames` the frames it computes at a time — kept, because a steered walk's frames depend on
    it at the micrometre level (its path window regrows before a block: `Engine._steer_ahead`)."""
    out: dict[str, Any] = {"gait": gait, "path": path, "speed_mps": speed_mps, "period_s": period_s,
                           "stroke_m": stroke_m, "step_height_m": step_height_m, "rate_hz": float(rate_hz),
                           "kinematic": bool(kinematic), "block_frames": int(block_frames)}
    if dynamics is not None:
        out["dynamics"] = asdict(dynamics)
    if joint_speed_rad_s is not None:
        out["joint_speed_rad_s"] = [float(v) for v in joint_speed_rad_s]
    return out


def build_engine(figure: Figure, args: dict) -> Engine:
    """The Engine `args` (`engine_args`' form) describe for `figure`; PodaError for args that are not."""
    try:
        kw: dict[str, Any] = {k: args.get(key) for k, key in _ARGS.items() if args.get(key) is not None}
        d = args.get("dynamics")
        if d is not None:
            names = {f.name for f in fields(Dynamics)}
            if not isinstance(d, dict) or set(d) - names:
                raise TypeError(f"dynamics {d!r}")
            kw["dynamics"] = Dynamics(**d)
        speeds = args.get("joint_speed_rad_s")
        if speeds is not None:
            if not isinstance(speeds, list) or len(speeds) != figure.n_joints or not all(
                    isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0
                    for v in speeds):
                raise TypeError(f"joint_speed_rad_s: {figure.n_joints} positive speeds, not {speeds!r}")
            kw["joint_speed_rad_s"] = np.array(speeds, dtype=float)
        block = args.get("block_frames", BLOCK_FRAMES)   # (a recording from before it was kept: the default)
        if isinstance(block, bool) or not isinstance(block, int) or not 1 <= block <= MAX_BLOCK_FRAMES:
            raise TypeError(f"block_frames: an integer in [1, {MAX_BLOCK_FRAMES}], not {block!r}")
        return Engine(figure, block_frames=block, **kw)
    except (TypeError, ValueError) as e:
        raise PodaError(f"engine arguments {args!r} are not an engine's ({e})") from None


def _walk_args(settings: dict) -> dict:
    """Engine arguments from the settings `poda walk --record` writes (cli/_common.py settings_of)."""
    return {"gait": settings.get("gait"), "path": settings.get("path"), "speed_mps": settings.get("speed_mps"),
            "stroke_m": settings.get("stroke_m"), "step_height_m": settings.get("step_height_m"),
            "rate_hz": settings.get("rate_hz", 100.0), "kinematic": bool(settings.get("kinematic", False))}


@dataclass
class Performance:
    """`figure` and its engine's `args`, the `script` of commands, and `frame_count` frames recorded
    (the last frame index + 1: frames skipped by the stream count)."""

    figure: Figure
    args: dict
    script: Script
    frame_count: int

    @classmethod
    def of(cls, rec: Recording, name: str) -> Performance | None:
        """The performance a validated recording holds (None: it has no commands table). Each
        `command_json` row is parsed (`Command.from_json`); PodaError naming the file and the row."""
        if "command_frame" not in rec.arrays:
            return None
        cues = []
        for i, (k, source, text) in enumerate(zip(rec.command_frame, rec.command_source, rec.command_json)):
            try:
                command = Command.from_json(str(text))
            except PodaError as e:
                raise PodaError(f"{name}: command_json[{i}]: {e}") from None
            if command.kind == "estop":
                raise PodaError(f"{name}: command_json[{i}]: estop is the stream's (torque off), not a command "
                                f"an engine re-runs")
            cues.append(Cue(int(k), command, f"{name}: command row {i} (from {source})", str(source)))
        text = str(rec.config)
        if len(text.encode()) > MAX_CONFIG_BYTES:
            raise PodaError(f"{name}: config: {len(text.encode())} bytes, over the {MAX_CONFIG_BYTES} a figure file "
                            f"may have")
        try:
            src = Source.parse(text, str(rec.settings.get("figure", name)))
            figure = figure_from_source(src)
        except PodaError as e:
            raise PodaError(f"{name}: config: the figure's text does not load: {str(e).splitlines()[0]}") from None
        args = rec.settings.get("engine")
        if not isinstance(args, dict):
            args = _walk_args(rec.settings)
        index = rec.arrays.get("frame_index")
        count = int(index[-1]) + 1 if index is not None and len(index) else len(rec)
        return cls(figure, args, Script(cues, rerun=True), count)

    def engine(self) -> Engine:
        return build_engine(self.figure, self.args)

    def frames(self, count: int | None = None, applied: Callable[[int, Cue], None] | None = None
               ) -> Iterator[Frame]:
        """Frames 0 … count − 1 of a fresh engine run with the script (None: without end)."""
        return run_script(self.engine(), self.script, count, applied)


def check_rerun(rec: Recording, perf: Performance, name: str) -> tuple[np.ndarray, float]:
    """Re-run `perf` over the recording's frames and compare each recorded frame (by `frame_index`)
    with the re-run's: q, body and feet within REPLAY_TOL, else PodaError naming the first frame that
    differs. Returns the re-run's joint angles (frame_count, n) and the largest |Δq| (rad)."""
    index = rec.arrays.get("frame_index", np.arange(len(rec)))
    row = dict(zip((int(k) for k in index), range(len(rec))))
    worst = 0.0
    q = np.empty((perf.frame_count, perf.figure.n_joints))
    for frame in perf.frames(perf.frame_count):
        q[frame.index] = frame.q
        r = row.get(frame.index)
        if r is None:   # a frame the stream skipped: the re-run has it
            continue
        dq = float(np.max(np.abs(frame.q - rec.q[r]), initial=0.0))
        d = max(dq, float(np.max(np.abs(frame.body_in_world - rec.body[r]))),
                float(np.max(np.abs(frame.feet_in_world - rec.feet[r]), initial=0.0)))
        if not d <= REPLAY_TOL or math.isnan(d):
            raise PodaError(f"{name}: the re-run differs from the recorded frame {frame.index} by {d:.3g} "
                            f"(over {REPLAY_TOL:g}): the engine or its settings are not those that recorded it "
                            f"(replay the recorded frames with --frames)")
        worst = max(worst, dq)
    return q, worst
