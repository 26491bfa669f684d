"""A walking engine refitted to an edited figure mid-walk: new steps (the legs' key leg positions with
their centre angles and gains, paper *Leg Support and Transfer Trajectories*) taken from the next frame.

    restep(engine, steps)          # PodaError (one line, why) and the engine as it was, or taken

Each leg walks its new step from its next lift-off: the engine's blocks computed ahead are undone
from the next frame on (`Engine._rewind_block`), so every lift-off from then on adapts the new step
(`Step.adapt`, eq. 11's foothold unchanged), while a transfer in flight keeps the step it began with
(its `Transfer` holds it). The change is checked as a gait change is: the plan's steady check
(`WalkPlan.check`: the top of each step in reach under the body's bounce, the feet's speed), then the
engine's walk-through on a copy (`Engine._probe`: reach, IK residual, ground) over 2.5 periods, every
leg's next transfer and landing; the walk-through's frames are kept as the engine's next ones
(`Engine._adopt`), as a command's are.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from ..errors import PodaError
from .engine import _Change
from .step import Step


def restep(engine: Any, steps: tuple[Step, ...], watch: Callable[[Any], None] | None = None,
           watch_s: float = 0.0) -> None:
    """Walk `steps` (one per leg) from the next frame on (module doc), or raise PodaError and leave
    `engine` as it was. `watch(frame)` sees each frame of the walk-through (at least `watch_s` s of
    it), as in `Engine.command`; a PodaError it raises refuses the change."""
    if len(steps) != len(engine.legs):
        raise PodaError(f"steps: {len(steps)} given for {len(engine.legs)} legs")
    k = engine.index
    lo, hi = engine.checked_height_m
    plan = engine.plan.with_(steps=tuple(steps))
    plan.check(engine._reach, lo, hi)
    steer = engine._steer
    change = _Change(plan, steer, False, False, lo, hi, k * engine.dt)
    trial = copy.deepcopy(engine, engine._copy_memo())
    trial._rewind_block()
    _swap(trial, plan)
    kept = engine._probe(trial, change, watch, watch_s)
    if kept is not None:             # the walk-through's frames are the engine's next ones
        engine._adopt(*kept)
    else:
        engine._rewind_block()
        _swap(engine, plan)


def _swap(engine: Any, plan: Any) -> None:
    """The plan with its new steps in force on `engine` (its blocks ahead undone), and on the
    planner that adapts them at each lift-off."""
    engine.plan = plan
    engine.footholds.steps = plan.steps
