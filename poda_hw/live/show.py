"""Show files: a TOML cue list of times and commands for a figure (format in docs/live.md).

    figure = "servo_quadruped"     # a shipped figure's name, or a figure file (relative to this file)
    seconds = 12.0                 # optional: the show's length (default: 2 s after the last cue)
    rate_hz = 100.0                # optional
    [walk]                         # optional: the walk at frame 0 (gait, path, speed_mps, period_s, ...)
    gait = "walk"
    [[cue]]
    at_s = 2.0                     # s from the start; cues in time order (equal times: in file order)
    command = "speed"              # a live command (poda_hw.live.commands), estop excepted
    args = [0.08]                  # its arguments (none for start, stop)

`load_show(path)` validates the whole file (every problem one line, file:line:key, via
poda_hw.config.schema) and returns a `Show`: its figure, engine arguments and cues as a `Script` (a cue
at t s is applied before frame round(t × rate_hz)). Running it is `poda_hw.live.script.run_script`; a
cue the engine refuses names its file, line and key.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import bounds
from ..config.schema import Source, Table
from ..errors import PodaError
from ..figure.loader import exists, load_figure, resolve_figure, resolve_shipped
from ..figure.model import Figure
from ..locomotion.engine import Engine
from .commands import KINDS, Command
from .performance import build_engine, engine_args
from .script import Cue, Script

#: a show without `seconds` runs this long after its last cue
TAIL_S = 2.0
#: the most cues a show file may hold
MAX_CUES = 100_000
#: the [walk] table's number keys and their ranges
_WALK_NUMBERS = {"speed_mps": (0.0, bounds.MAX_SPEED_MPS, False), "period_s": (0.0, bounds.MAX_DURATION_S, True),
                 "stroke_m": (0.0, bounds.MAX_LENGTH_M, True), "step_height_m": (0.0, bounds.MAX_LENGTH_M, False)}


@dataclass
class Show:
    """A validated show: `path`, its `figure`, the engine's `args` (`engine_args`' form), the cues'
    `script`, and `seconds` at `rate_hz`."""

    path: str
    figure: Figure
    args: dict
    script: Script
    seconds: float
    walk_where: str

    @property
    def rate_hz(self) -> float:
        return float(self.args["rate_hz"])

    @property
    def frame_count(self) -> int:
        return int(round(self.seconds * self.rate_hz))

    def engine(self) -> Engine:
        """The engine at frame 0; PodaError naming the show's [walk] (or its figure) when it refuses."""
        try:
            return build_engine(self.figure, self.args)
        except PodaError as e:
            raise PodaError(f"{self.walk_where}: {e}") from None


def load_show(path: str | Path) -> Show:
    """Read and validate a show file (or a shipped show's name: configs/shows/); ConfigError listing
    every problem (file:line: key: why)."""
    path = resolve_shipped(path, "shows")
    src = Source.load(path)
    root = src.root()
    here = path.parent
    figure_name = root.text("figure")
    rate_hz = root.num("rate_hz", 100.0, lo=bounds.MIN_RATE_HZ, hi=bounds.MAX_RATE_HZ)
    seconds = root.num("seconds", None, lo=0.0, hi=bounds.MAX_RUN_S, lo_open=True)
    walk = _walk(root.table("walk", {}), here)
    cues = _cues(src, root, here, rate_hz)
    root.done()
    src.raise_if_any()
    assert figure_name is not None and rate_hz is not None and walk is not None and cues is not None
    last = max((t for t, _ in cues), default=0.0)
    if seconds is not None and cues and last > seconds:
        src.problem(("seconds",), f"{seconds:g} s ends the show before its last cue (at {last:g} s)")
        src.raise_if_any()
    local = here / figure_name
    figure_path = local if not Path(figure_name).is_absolute() and exists(local) else resolve_figure(figure_name)
    if not exists(figure_path):
        src.problem(("figure",), f"no figure file '{figure_name}' (beside the show or from here) and no shipped "
                                 f"figure of that name")
        src.raise_if_any()
    figure = load_figure(figure_path)
    walk_where = f"{src.name}:{src.line(('walk',)) or src.line(('figure',))}: walk"
    return Show(str(path), figure, engine_args(rate_hz=rate_hz, **walk), Script([c for _, c in cues]),
                seconds if seconds is not None else last + TAIL_S, walk_where)


def _local(spec: str, here: Path) -> str:
    """A path file spec relative to the show file when it names a file there."""
    return str(here / spec) if spec.endswith(".toml") and not Path(spec).is_absolute() and exists(here / spec) \
        else spec


def _walk(t: Table | None, here: Path) -> dict | None:
    if t is None:
        return None
    out: dict[str, Any] = {"gait": t.text("gait", None), "kinematic": t.flag("kinematic", False)}
    path = t.text("path", None)
    out["path"] = None if path is None else _local(path, here)
    for key, (lo, hi, lo_open) in _WALK_NUMBERS.items():
        out[key] = t.num(key, None, lo=lo, hi=hi, lo_open=lo_open)
    t.done()
    return out


def _cues(src: Source, root: Table, here: Path, rate_hz: float | None) -> list[tuple[float, Cue]] | None:
    tables = root.tables("cue", [])
    if len(tables) > MAX_CUES:
        root.problem("cue", f"{len(tables)} cues, over the {MAX_CUES} a show may hold")
        return None
    out: list[tuple[float, Cue]] = []
    ok = True
    previous = 0.0
    for i, t in enumerate(tables):
        at_s = t.num("at_s", lo=0.0, hi=bounds.MAX_RUN_S)
        kind = t.text("command", choices=[k for k in KINDS if k != "estop"])
        t.used.add("args")
        args = t.data.get("args", [])
        t.done()
        if at_s is not None and at_s < previous:
            t.problem("at_s", f"{at_s:g} s is before the cue before it ({previous:g} s): cues are in time order")
            at_s = None
        previous = at_s if at_s is not None else previous
        command = None
        if not isinstance(args, list):
            t.problem("args", f"must be a list of the command's arguments, got {args!r:.60}")
        elif kind is not None:
            if kind == "path" and args and isinstance(args[0], str):
                args = [_local(args[0], here), *args[1:]]
            try:
                command = Command.make(kind, *args)
            except PodaError as e:
                t.problem("args", str(e))
        if at_s is None or command is None or rate_hz is None:
            ok = False
            continue
        where = f"{src.name}:{src.line(t.path + ('command',))}: cue[{i}]"
        out.append((at_s, Cue(int(round(at_s * rate_hz)), command, where, "show")))
    return out if ok else None
