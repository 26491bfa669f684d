"""A live `figure` command (the studio's edits): the figure file's whole text, edited, taken by a
walking engine where the engine can take it smoothly.

    refigure(engine, text)      # PodaError (one line, why) and the engine as it was, or taken

The text is loaded by the figure loader (`poda check`'s) under the engine's file name, so a refusal
names that file, its line and key. What the engine takes live is the figure's `[gaits]` (a gait's
phases, duty, period, …): the engine's figure becomes the new one (its sections and chains the
objects the engine's tables are built on, shared), and when the gait being walked is
one whose table changed, `Engine.command(gait=NAME)` walks into its new timing — each leg at its next
mid-stance, the body's height cross-fading over FADE_PERIODS (eq. 12–13), the whole change walked
through first, as any gait change. A change anywhere else (the sections, the chains and their
reference positions, `[dynamics]`, the postures, …) would need a new walk plan, body model and IK
tables mid-walk, which the engine has no smooth way into yet: it is refused, naming the tables, and
taken when the figure is loaded again (the studio's Save, then a new run).
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable
from typing import Any

from ..config.schema import Source
from ..errors import ConfigError, PodaError
from ..figure.loader import figure_from_source
from ..figure.model import Figure

#: the top-level tables of a figure file a walking engine takes live
LIVE_TABLES = frozenset({"gaits"})


def changed_tables(old_text: str, new_text: str) -> list[str]:
    """The top-level keys whose values differ between two figure files' texts (comments and layout
    aside), sorted."""
    old, new = tomllib.loads(old_text), tomllib.loads(new_text)
    return sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))


def loaded(text: str, name: str) -> Figure:
    """The figure of `text` (file name `name` in messages); PodaError, its first problem's line."""
    try:
        return figure_from_source(Source.parse(text, name))
    except ConfigError as e:
        more = f" (and {len(e.problems) - 1} more)" if len(e.problems) > 1 else ""
        raise PodaError(f"{e.problems[0]}{more}") from None


def refigure(engine: Any, text: str, watch: Callable[[Any], None] | None = None, watch_s: float = 0.0) -> bool:
    """Take the figure file `text` into `engine` (module doc) from the next frame, or raise PodaError
    and leave it as it was; whether the engine walked the change through under `watch` (as
    `commands.apply` says)."""
    old = engine.figure
    fresh = loaded(text, old.source)
    changed = changed_tables(old.text, text)
    fixed = [k for k in changed if k not in LIVE_TABLES]
    if fixed:
        raise PodaError(f"figure: {', '.join(f'[{k}]' for k in fixed)} changed; a walking engine takes only "
                        f"[gaits] edits live (the rest when the figure is loaded again: Save, then a new run)")
    name = engine.gait.name
    old_gaits = tomllib.loads(old.text).get("gaits", {})
    new_gaits = tomllib.loads(text).get("gaits", {})
    new = copy.copy(old)               # the sections and chains shared: the engine's tables are built on them
    new.text, new.gaits, new.gait_walks = text, fresh.gaits, fresh.gait_walks
    engine.figure = new
    if old_gaits.get(name) == new_gaits.get(name):
        return False
    walk = {"watch": watch, "watch_s": watch_s} if watch is not None else {}
    try:
        engine.command(gait=name, **walk)
    except BaseException:
        engine.figure = old
        raise
    return bool(walk)
