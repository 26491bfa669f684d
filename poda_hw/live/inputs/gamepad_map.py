"""A gamepad mapping file (configs/inputs/gamepad.toml is the default; docs/live.md, "Gamepad"): which
stick axes steer speed and turn, which buttons and hat directions give which command, which buttons
held together are the e-stop. Codes are Linux evdev names (linux/input-event-codes.h: BTN_SOUTH,
ABS_X, ABS_HAT0X...), checked against the `evdev` package's table; every problem is one line naming
file, line and key (config/schema.py).

    mapping = load_mapping(path, gait_names, posture_names)
    mapping.buttons[code]               # -> Action
    mapping.hats[(code, -1)]            # -> Action of the hat's negative direction (left, up)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...config import bounds
from ...config.schema import Source, Table
from ...figure.loader import resolve_shipped

#: what a button may do: a command kind, or "toggle" (stop when walking, else start)
ACTIONS = ("start", "stop", "toggle", "estop", "gait", "posture")
#: the longest interval between two axis commands a mapping may ask for (s)
MAX_INTERVAL_S = 2.0


@dataclass(frozen=True)
class Axis:
    """One stick axis steering `kind` ("speed" m/s or "turn" deg/s): evdev `code` (named `name`),
    `invert`ed or not, `max` at full deflection, `dead_zone` a fraction of the half-range around the
    centre."""

    kind: str
    code: int
    name: str
    invert: bool
    max: float
    dead_zone: float

    def value(self, raw: int, lo: int, hi: int) -> float:
        """The command value of the axis reading `raw` in [lo, hi] (speed: 0 behind the centre)."""
        half = (hi - lo) / 2.0
        x = 0.0 if half <= 0 else min(max((raw - (lo + hi) / 2.0) / half, -1.0), 1.0)
        x = -x if self.invert else x
        mag = max(abs(x) - self.dead_zone, 0.0) / (1.0 - self.dead_zone)
        if mag == 0.0 or (self.kind == "speed" and x < 0):
            return 0.0
        return mag * self.max * (1.0 if x > 0 else -1.0)


@dataclass(frozen=True)
class Action:
    """What a button does: `kind` (ACTIONS), and for gait/posture the figure's `name` or its 1-based
    `index`, for a posture optional `seconds`."""

    kind: str
    name: str | None = None
    index: int | None = None
    seconds: float | None = None

    def target(self, names: list[str]) -> str | None:
        """The gait or posture name this action picks among the figure's `names` (None: none)."""
        if self.name is not None:
            return self.name
        return names[self.index - 1] if self.index is not None and self.index <= len(names) else None

    def __str__(self) -> str:
        what = self.name if self.name is not None else f"#{self.index}" if self.index is not None else ""
        return " ".join(x for x in (self.kind, what, "" if self.seconds is None else f"{self.seconds:g}s") if x)


@dataclass(frozen=True)
class Mapping:
    """A validated mapping: `axes` (kind → Axis), `interval_s` between two commands of one axis,
    `buttons` (EV_KEY code → Action), `hats` ((EV_ABS code, ±1) → Action), `estop_together` (EV_KEY
    codes held together for the e-stop, empty: none), `labels` (each control's name in the file, by
    its key in `buttons`, `hats` or `estop_together`), `path` it came from."""

    axes: dict[str, Axis]
    interval_s: float
    buttons: dict[int, Action]
    hats: dict[tuple[int, int], Action]
    estop_together: tuple[int, ...]
    labels: dict[int | tuple[int, int], str]
    path: str


def load_mapping(path: str | Path | None, gait_names: list[str], posture_names: list[str]) -> Mapping:
    """The mapping file at `path` (or a shipped one by name; None: the default), validated against
    the figure's gaits and postures; ConfigError listing every problem."""
    src = Source.load(resolve_shipped(path or "gamepad", "inputs"))
    root = src.root()
    axes_t = root.table("axes", {})
    axes: dict[str, Axis] = {}
    interval = None
    if axes_t is not None:
        interval = axes_t.num("interval_s", 0.1, lo=0.0, hi=MAX_INTERVAL_S)
        for kind, unit, limit in (("speed", "max_mps", bounds.MAX_SPEED_MPS),
                                  ("turn", "max_dps", bounds.MAX_TURN_RATE_DPS)):
            t = axes_t.table(kind, None)
            if t is not None:
                axis = _axis(t, kind, unit, limit)
                if axis is not None:
                    axes[kind] = axis
                t.done()
        axes_t.done()
    buttons: dict[int, Action] = {}
    hats: dict[tuple[int, int], Action] = {}
    labels: dict[int | tuple[int, int], str] = {}
    buttons_t = root.table("buttons", {})
    if buttons_t is not None:
        for key in buttons_t.keys():
            text = buttons_t.text(key)
            action = None if text is None else _action(buttons_t, key, text, gait_names, posture_names)
            code = _control(buttons_t, key)
            if action is None or code is None:
                continue
            labels[code] = key
            if isinstance(code, tuple):
                hats[code] = action
            else:
                buttons[code] = action
    together: list[int] = []
    estop_t = root.table("estop", {})
    if estop_t is not None:
        for name in estop_t.strings("together", []) or []:
            code = _code(name, ("BTN_", "KEY_"))
            if code is None:
                estop_t.problem("together", f"{name!r} is not an evdev button (BTN_... or KEY_...)")
            else:
                together.append(code)
                labels[code] = name
        if len(together) == 1:
            estop_t.problem("together", "one button alone: map it to \"estop\" in [buttons] instead")
        estop_t.done()
    root.done()
    return src.valid(None if interval is None else
                     Mapping(axes, interval, buttons, hats, tuple(together), labels, str(src.name)))


def _axis(t: Table, kind: str, unit: str, limit: float) -> Axis | None:
    name = t.text("code")
    code = None if name is None else _code(name, ("ABS_",))
    if name is not None and code is None:
        t.problem("code", f"{name!r} is not an evdev axis (ABS_...)")
    invert = t.flag("invert", False)
    top = t.num(unit, lo=0.0, hi=limit, lo_open=True)
    dead = t.num("dead_zone", 0.1, lo=0.0, hi=1.0, hi_open=True)
    if name is None or code is None or invert is None or top is None or dead is None:
        return None
    return Axis(kind, code, name, invert, top, dead)


def _control(t: Table, key: str) -> int | tuple[int, int] | None:
    """The EV_KEY code of a button name, or (EV_ABS code, ±1) of a hat direction ("ABS_HAT0X-")."""
    if key[-1:] in "+-" and key.startswith("ABS_"):
        code = _code(key[:-1], ("ABS_HAT",))
        if code is not None:
            return code, (1 if key[-1] == "+" else -1)
        t.problem(key, "not a hat direction (ABS_HAT0X-, ABS_HAT0Y+, ...)")
        return None
    code = _code(key, ("BTN_", "KEY_"))
    if code is None:
        t.problem(key, "not an evdev button (BTN_... or KEY_...) nor a hat direction (ABS_HAT0X-)")
    return code


def _code(name: str, prefixes: tuple[str, ...]) -> int | None:
    from evdev import ecodes  # the `live` extra, checked by open_input
    code = ecodes.ecodes.get(name) if name.startswith(prefixes) else None
    return code if isinstance(code, int) else None


def _action(t: Table, key: str, text: str, gait_names: list[str], posture_names: list[str]) -> Action | None:
    """The Action of a button's command text ("start", "gait 2", "posture sit 1.5"), or None with a
    problem recorded."""
    words = text.split()
    kind = words[0] if words else ""
    if kind not in ACTIONS:
        t.problem(key, f"{text!r}: the actions are {', '.join(ACTIONS)} (gait and posture with a name or number)")
        return None
    if kind not in ("gait", "posture"):
        if len(words) > 1:
            t.problem(key, f"{text!r}: {kind} takes nothing after it")
            return None
        return Action(kind)
    most = 3 if kind == "posture" else 2
    if not 2 <= len(words) <= most:
        t.problem(key, f"{text!r}: write \"{kind} NAME\" or \"{kind} N\"" + (" [SECONDS]" if most == 3 else ""))
        return None
    seconds = None
    if len(words) == 3:
        try:
            seconds = float(words[2])
        except ValueError:
            seconds = -1.0
        if not 0.0 <= seconds <= bounds.MAX_POSTURE_S:
            t.problem(key, f"{text!r}: seconds must be a number in [0, {bounds.MAX_POSTURE_S:g}]")
            return None
    names = gait_names if kind == "gait" else posture_names
    if words[1].isdigit():
        index = int(words[1])
        if index < 1:
            t.problem(key, f"{text!r}: {kind}s are numbered from 1")
            return None
        return Action(kind, index=index, seconds=seconds)
    if words[1] not in names:
        t.problem(key, f"{text!r}: the figure has no {kind} {words[1]!r} (its {kind}s: "
                       f"{', '.join(names) or 'none'})")
        return None
    return Action(kind, name=words[1], seconds=seconds)
