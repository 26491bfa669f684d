"""A live `figure` command (the studio's edits): the figure file's whole text, edited, taken by a
walking engine where the engine can take it smoothly.

    refigure(engine, text)      # PodaError (one line, why) and the engine as it was, or taken
    not_live(old_text, text)    # what of an edit a walking engine cannot take: [] when all of it

The text is loaded by the figure loader (`poda check`'s) under the engine's file name, so a refusal
names that file, its line and key. What the engine takes live:
- the figure's `[gaits]` (a gait's phases, duty, period, …): when the gait being walked is one whose
  table changed, `Engine.command(gait=NAME)` walks into its new timing — each leg at its next
  mid-stance, the body's height cross-fading over FADE_PERIODS (eq. 12–13), the whole change walked
  through first, as any gait change;
- the legs' steps (a `[[chain]]`'s `step`: key leg positions, their centre angles and gains, and
  the copies that inherit them): `locomotion.refit.restep` — each leg at its next lift-off, a
  transfer in flight keeping the step it began with, checked and walked through as a gait change;
- `[dynamics]` (`mass_kg`, `gravity_mps2`, `vertical_force_n`, `max_force_n`, …):
  `locomotion.refit.redynamics` — the body model's horizontal parameters (eq. 14–15) swapped at the
  next frame, its motion continuous; a new gravity's bounce cross-faded in (eq. 12–13); a new
  vertical force re-timing the gait walked (eq. 13's transfer) by the engine's gait change; each
  walked through likewise (not on an engine whose dynamics were given apart from its figure: `poda
  walk --mass ...`).
- the legs' reference positions (`reference_from_hip_m`, x and y; the copies that inherit them):
  `locomotion.refit.rereference` — every foothold planned from the next lift-off on is the new
  reference carried to the world (eq. 11), each planted foot staying put until its leg lifts (eq. 10),
  checked against the legs' reach from the new references and walked through (not a reference's
  height, which sets the body's standing height; nor while the body sways or poses).
The engine's figure becomes the new one (its sections and chains the objects the engine's tables are
built on, shared, but a moved leg's: a copy with its new reference; a chain's `step_keys` stay those
of the start, the walked steps are `engine.plan.steps`). A change anywhere else (the sections, a
chain's joints, a chain added, a reference's height, the postures, …) would need a new
body model or IK tables mid-walk, which the engine has no smooth way into yet: it is refused, naming
what changed, and taken when the figure is loaded again (the studio's Save, then a new run).
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable
from typing import Any

import numpy as np

from ..config.schema import Source
from ..errors import ConfigError, PodaError
from ..figure.loader import figure_from_source
from ..figure.model import Figure
from ..locomotion.refit import redynamics, referenced, rereference, restep
from ..locomotion.step import KeyPosition, Step

#: the top-level tables of a figure file a walking engine takes live, and the keys of a [[chain]]
LIVE_TABLES = frozenset({"gaits", "chain", "dynamics"})
LIVE_CHAIN_KEYS = frozenset({"step", "reference_from_hip_m"})


def changed_tables(old_text: str, new_text: str) -> list[str]:
    """The top-level keys whose values differ between two figure files' texts (comments and layout
    aside), sorted."""
    old, new = tomllib.loads(old_text), tomllib.loads(new_text)
    return sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))


def not_live(old_text: str, new_text: str) -> list[str]:
    """What changed between two figure files' texts that a walking engine cannot take live (module
    doc): `[TABLE]` for a table, `chain.NAME.KEY` for a chain's key, `dynamics.KEY`, `[[chain]] added,
    removed or renamed`."""
    old, new = tomllib.loads(old_text), tomllib.loads(new_text)
    out = [f"[{k}]" for k in changed_tables(old_text, new_text) if k not in LIVE_TABLES]
    a, b = old.get("chain", []), new.get("chain", [])
    if [c.get("name") for c in a] != [c.get("name") for c in b]:
        return out + ["[[chain]] added, removed or renamed"]
    for c, d in zip(a, b):
        out += [f"chain.{c.get('name')}.{k}" for k in sorted(c.keys() | d.keys())
                if k not in LIVE_CHAIN_KEYS and c.get(k) != d.get(k)]
        ra, rb = c.get("reference_from_hip_m"), d.get("reference_from_hip_m")
        if ra != rb and (ra is None or rb is None or ra[2] != rb[2]):
            out.append(f"chain.{c.get('name')}.reference_from_hip_m's height")
    return out


def loaded(text: str, name: str) -> Figure:
    """The figure of `text` (file name `name` in messages); PodaError, its first problem's line."""
    try:
        return figure_from_source(Source.parse(text, name))
    except ConfigError as e:
        more = f" (and {len(e.problems) - 1} more)" if len(e.problems) > 1 else ""
        raise PodaError(f"{e.problems[0]}{more}") from None


def _same_keys(a: list[KeyPosition] | None, b: list[KeyPosition] | None) -> bool:
    def same(x: np.ndarray | None, y: np.ndarray | None) -> bool:
        return x is y if x is None or y is None else np.array_equal(x, y)
    if a is None or b is None:
        return a is b
    return len(a) == len(b) and all(same(p.foot_m, q.foot_m) and same(p.centers, q.centers)
                                    and same(p.gains, q.gains) for p, q in zip(a, b))


def new_steps(engine: Any, old: Figure, fresh: Figure) -> tuple[Step, ...] | None:
    """The steps the engine walks with `fresh`'s legs' keys (`old` the figure of the engine's text),
    the walked one kept where a leg's keys are the same; None when none changed. PodaError for a leg
    whose own step is removed (its default step is built at the start, from the first stroke)."""
    steps, changed = list(engine.plan.steps), False
    for i, (c, was, now) in enumerate(zip(engine.legs, old.legs, fresh.legs)):
        if _same_keys(was.step_keys, now.step_keys):
            continue
        if now.step_keys is None:
            raise PodaError(f"figure: chain {c.name}'s step removed; a walking engine keeps its step until the "
                            f"figure is loaded again (its default step is built at the start): Save, then a new run")
        steps[i], changed = Step(now.step_keys, c.center, c.gain), True
    return tuple(steps) if changed else None


def refigure(engine: Any, text: str, watch: Callable[[Any], None] | None = None, watch_s: float = 0.0) -> bool:
    """Take the figure file `text` into `engine` (module doc) from the next frame, or raise PodaError
    and leave it as it was; whether the engine walked the change through under `watch` (as
    `commands.apply` says)."""
    old = engine.figure
    fresh = loaded(text, old.source)
    fixed = not_live(old.text, text)
    if fixed:
        raise PodaError(f"figure: {', '.join(fixed)} changed; a walking engine takes only [gaits], the legs' "
                        f"steps and reference positions and [dynamics] live (the rest when the figure "
                        f"is loaded again: Save, then a new run)")
    steps = new_steps(engine, loaded(old.text, old.source), fresh) if "chain" in changed_tables(old.text, text) \
        else None
    dynamics = fresh.dynamics if fresh.dynamics != old.dynamics else None
    if dynamics is not None and engine.dynamics != old.dynamics:
        raise PodaError("figure: [dynamics] changed, but this engine's dynamics were given apart from its figure "
                        "(poda walk --mass, --gravity, ...): they stay as given")
    moved = any(not np.array_equal(np.asarray(c.reference_in_parent), np.asarray(d.reference_in_parent))
                for c, d in zip(engine.legs, fresh.legs))
    name = engine.gait.name
    retimed = tomllib.loads(old.text).get("gaits", {}).get(name) != tomllib.loads(text).get("gaits", {}).get(name)
    new = copy.copy(referenced(old, fresh) if moved else old)    # the chains shared but the legs moved
    new.text, new.gaits, new.gait_walks = text, fresh.gaits, fresh.gait_walks
    new.dynamics = fresh.dynamics
    walk = {"watch": watch, "watch_s": watch_s} if watch is not None else {}
    # each change walked through in turn; `watch` rides on the last one's, whose frames are the
    # engine's next ones with every change made (the frame source's checks see them once, in order)
    made: list[Callable[..., object]] = []
    if steps is not None:
        made.append(lambda **w: restep(engine, steps, **w))
    if dynamics is not None:
        made.append(lambda **w: redynamics(engine, dynamics, **w))
    if moved:
        made.append(lambda **w: rereference(engine, new, **w))
    if retimed:
        made.append(lambda **w: engine.command(gait=name, **w))
    saved = copy.deepcopy(engine) if len(made) > 1 else None    # several changes: undone together
    engine.figure = new
    try:
        for i, change in enumerate(made):
            change(**(walk if i == len(made) - 1 else {}))
    except BaseException:
        if saved is not None:
            vars(engine).update(vars(saved))
        engine.figure = old
        raise
    return bool(walk) and bool(made)
