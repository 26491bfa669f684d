"""The live commands: the one vocabulary every input turns into (keyboard, gamepad, OSC, a show file,
a recorded performance, the Python API), each validated when it is made.

    Command.make("speed", 0.05)          # m/s along the body's heading: walk at it (from a stop or a
                                         # posture too); speed 0 is the controlled stop
    Command.make("turn", 20.0)           # deg/s, positive turning left (counter-clockwise from +z)
    Command.make("gait", "trot")
    Command.make("period", 1.2)          # s
    Command.make("duty", 0.75)           # the gait's duty factor, in (0, 1); its period and the speed kept
    Command.make("path", "circle:1.0")   # a path spec (docs/paths.md), walked from where the body is
    Command.make("posture", "sit", 2.0)  # a figure's [postures.NAME]; seconds optional (None: the least
                                         # time every joint's speed limit allows)
    Command.make("start") / ("stop") / ("estop")
    Command.make("look", x, y, z)        # a world point (m) the non-leg chains look at; no args: release
    Command.make("figure", text)         # the figure file's whole TOML text, edited (the studio): its
                                         # [gaits] taken live (poda_hw.live.refigure)

A command is refused when it is made (PodaError, one line: the kind and what is wrong) — a wrong
type, a count of arguments, a number that is not finite or out of its range (config/bounds.py). What
the engine can do with a valid command is the engine's to decide (`apply`): it takes effect smoothly or
is refused and changes nothing. A command's JSON form (`to_json` / `from_json`) is what a recording's
commands table and a show file hold.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from ..config import bounds
from ..errors import PodaError
from .refigure import refigure

#: kind → (argument kinds, least count): "f" a finite number, "s" a name, "p" a path spec, "o" an
#: optional number (may be None), "t" a config file's text
_SIGNATURES: dict[str, tuple[str, int]] = {
    "speed": ("f", 1), "turn": ("f", 1), "gait": ("s", 1), "period": ("f", 1), "duty": ("f", 1), "path": ("p", 1),
    "posture": ("so", 1), "start": ("", 0), "stop": ("", 0), "estop": ("", 0), "look": ("fff", 0),
    "figure": ("t", 1),
}
#: kind → {argument index: (lo, hi)} of its numbers, in its units
_RANGES: dict[str, dict[int, tuple[float, float]]] = {
    "speed": {0: (0.0, bounds.MAX_SPEED_MPS)},
    "turn": {0: (-bounds.MAX_TURN_RATE_DPS, bounds.MAX_TURN_RATE_DPS)},
    "period": {0: (bounds.MIN_PERIOD_S, bounds.MAX_DURATION_S)},
    "duty": {0: (0.0, 1.0)},
    "posture": {1: (0.0, bounds.MAX_POSTURE_S)},
    "look": dict.fromkeys(range(3), (-bounds.MAX_PATH_M, bounds.MAX_PATH_M)),
}
#: the kinds whose number must be above its range's low end (a posture's seconds: more than none), and
#: below its high end (a duty factor: a leg both supports and transfers)
_OPEN_BELOW = frozenset({"posture", "duty"})
_OPEN_ABOVE = frozenset({"duty"})
_UNITS = {"speed": "m/s", "turn": "deg/s", "period": "s", "duty": "", "posture": "s", "look": "m"}
KINDS = tuple(_SIGNATURES)
#: the longest path spec accepted live (a file name or a preset)
MAX_SPEC_CHARS = 4096


@dataclass(frozen=True)
class Command:
    """One live command: `kind` (one of KINDS) and its validated `args` (a tuple of floats, str or
    None). Build it with `make` (or `from_json`), never directly."""

    kind: str
    args: tuple = ()

    @classmethod
    def make(cls, kind: Any, *args: Any) -> Command:
        """The command `kind` with `args`, validated; PodaError naming the kind and the problem."""
        if not isinstance(kind, str) or kind not in _SIGNATURES:
            raise PodaError(f"unknown command {kind!r}: the commands are {', '.join(KINDS)}")
        sig, least = _SIGNATURES[kind]
        if not least <= len(args) <= len(sig) or (kind == "look" and len(args) not in (0, 3)):
            want = {"look": "0 or 3"}.get(kind, f"{least}" if least == len(sig) else f"{least}..{len(sig)}")
            raise PodaError(f"command {kind}: {len(args)} argument{'s' * (len(args) != 1)}, it takes {want}")
        out: list[Any] = []
        for i, (code, a) in enumerate(zip(sig, args)):
            out.append(_argument(kind, i, code, a))
        return cls(kind, tuple(out))

    def to_json(self) -> str:
        """`["kind", arg, ...]`: the form a recording's commands table and a show file hold."""
        return json.dumps([self.kind, *self.args], allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> Command:
        """The command `to_json` wrote; PodaError for anything else."""
        try:
            row = json.loads(text)
        except (ValueError, RecursionError):
            raise PodaError(f"not a command: {text[:80]!r} is not JSON") from None
        if not isinstance(row, list) or not row:
            raise PodaError(f"not a command: {text[:80]!r} is not [kind, args...]")
        return cls.make(*row)

    def __str__(self) -> str:
        if self.kind == "figure":
            return f"figure ({len(self.args[0].splitlines())} lines)"
        return " ".join([self.kind, *(("-" if a is None else f"{a:g}" if isinstance(a, float) else a)
                                      for a in self.args)])


def _argument(kind: str, i: int, code: str, value: Any) -> Any:
    """Argument i of command `kind`, checked against its code ("f", "o", "s", "p") and range."""
    if code == "o" and value is None:
        return None
    if code in "fo":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise PodaError(f"command {kind}: argument {i + 1} must be a number, not {type(value).__name__}")
        try:
            v = float(value)
        except OverflowError:
            v = math.inf
        lo, hi = _RANGES[kind][i]
        lo_open, hi_open = kind in _OPEN_BELOW, kind in _OPEN_ABOVE
        if not math.isfinite(v) or not (lo < v if lo_open else lo <= v) or not (v < hi if hi_open else v <= hi):
            unit = f" {_UNITS[kind]}" if _UNITS[kind] else ""
            raise PodaError(f"command {kind}: {value!r}{unit} is out of range; it must be a finite "
                            f"number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}")
        return v
    if code == "t":
        if not isinstance(value, str) or not value.strip() or len(value) > bounds.MAX_CONFIG_BYTES:
            raise PodaError(f"command {kind}: argument {i + 1} must be a config file's text of 1.."
                            f"{bounds.MAX_CONFIG_BYTES} characters, not {str(value)[:40]!r}")
        return value
    limit = bounds.MAX_NAME_CHARS if code == "s" else MAX_SPEC_CHARS
    if not isinstance(value, str) or not value.strip() or len(value) > limit \
            or not value.isprintable():
        raise PodaError(f"command {kind}: argument {i + 1} must be a printable name of 1..{limit} "
                        f"characters, not {str(value)[:40]!r}")
    return value.strip()


def apply(engine: Any, command: Command, watch: Any = None, watch_s: float = 0.0) -> bool:
    """Apply a valid command (not `estop`, which is the stream's: torque off at once) to `engine`;
    PodaError, the engine unchanged, when the engine refuses it. `watch(frame)`: shown the frames of the
    engine's walk-through of a change (`Engine.command`, at least `watch_s` s of them); whether it was
    (a speed, turn, gait, period or path — and not a speed that starts a stopped walk, whose frames
    the walk-through does not see)."""
    k, a = command.kind, command.args
    walk = {"watch": watch, "watch_s": watch_s} if watch is not None else {}
    if k == "speed" and a[0] == 0.0:
        engine.stop()
    elif k == "speed":
        starts = engine.state().mode in ("stopping", "standing", "posing")
        engine.command(speed=a[0], **({} if starts else walk))
        if starts:
            engine.start()
        return bool(walk) and not starts
    elif k in ("turn", "gait", "period", "path"):
        engine.command(**{"turn_rate_dps" if k == "turn" else k: a[0]}, **walk)
        return bool(walk)
    elif k == "duty":
        g = engine.gait
        engine.command(gait=g.with_(duty=a[0], keep=("period_s", "speed_mps")), period=g.period_s, **walk)
        return bool(walk)
    elif k == "posture":
        engine.posture(a[0], a[1] if len(a) > 1 else None)
    elif k == "start":
        engine.start()
    elif k == "stop":
        engine.stop()
    elif k == "look":
        engine.look_at(None if not a else a)
    elif k == "figure":
        return refigure(engine, a[0], **walk)
    else:
        raise PodaError(f"command {k} is not applied to the engine")
    return False
