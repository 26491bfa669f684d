"""A walking engine refitted to an edited figure mid-walk, from the next frame: new steps (the legs' key
leg positions with their centre angles and gains, paper *Leg Support and Transfer Trajectories*), new
dynamics (the body's mass and the legs' force limits, eq. 14–15).

    restep(engine, steps)          # PodaError (one line, why) and the engine as it was, or taken
    redynamics(engine, dynamics)   # likewise

Each leg walks its new step from its next lift-off: the engine's blocks computed ahead are undone
from the next frame on (`Engine._rewind_block`), so every lift-off from then on adapts the new step
(`Step.adapt`, eq. 11's foothold unchanged), while a transfer in flight keeps the step it began with
(its `Transfer` holds it). The change is checked as a gait change is: the plan's steady check
(`WalkPlan.check`: the top of each step in reach under the body's bounce, the feet's speed), then the
engine's walk-through on a copy (`Engine._probe`: reach, IK residual, ground) over 2.5 periods, every
leg's next transfer and landing; the walk-through's frames are kept as the engine's next ones
(`Engine._adopt`), as a command's are.

New dynamics swap the body model's horizontal parameters at the next frame (`DynamicBody.set_forces`:
its position, velocity, yaw and turn rate there kept, so the motion is continuous and only its
acceleration answers to the new force cap, eq. 14–15), walked through the same way. Gravity and the
vertical leg force are not taken: the first moves the bounce under way (eq. 12) and the sway's time
constant, the second re-times the gait (eq. 13), neither with a smooth way in yet; nor any dynamics
while the engine is stopping or starting (its stance brakes with the forces it began with).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from ..errors import PodaError
from ..figure.model import Dynamics
from .dynamics import DynamicBody
from .engine import _Change
from .stance import StanceBody
from .step import Step


def restep(engine: Any, steps: tuple[Step, ...], watch: Callable[[Any], None] | None = None,
           watch_s: float = 0.0) -> None:
    """Walk `steps` (one per leg) from the next frame on (module doc), or raise PodaError and leave
    `engine` as it was. `watch(frame)` sees each frame of the walk-through (at least `watch_s` s of
    it), as in `Engine.command`; a PodaError it raises refuses the change."""
    if len(steps) != len(engine.legs):
        raise PodaError(f"steps: {len(steps)} given for {len(engine.legs)} legs")
    plan = engine.plan.with_(steps=tuple(steps))
    plan.check(engine._reach, *engine.checked_height_m)

    def swap(e: Any) -> None:                       # the planner adapts them at each lift-off
        e.plan = plan
        e.footholds.steps = plan.steps
    _walked(engine, swap, watch, watch_s)


def redynamics(engine: Any, dyn: Dynamics, watch: Callable[[Any], None] | None = None,
               watch_s: float = 0.0) -> None:
    """Walk with the dynamics `dyn` from the next frame on (module doc), or raise PodaError and leave
    `engine` as it was; `watch`, `watch_s` as in `restep`."""
    old = engine.dynamics
    for key, what in (("gravity_mps2", "moves the bounce under way (eq. 12)"),
                      ("vertical_force_n", "re-times the gait (eq. 13)")):
        if getattr(dyn, key) != getattr(old, key):
            raise PodaError(f"dynamics: a new {key} {what}, which a walking engine has no smooth way into yet; "
                            f"taken when the figure is loaded again (Save, then a new run)")
    if dyn.mass_kg != old.mass_kg and dyn.vertical_force_n is not None:
        raise PodaError("dynamics: a new mass_kg with a vertical_force_n re-times the gait (eq. 13), which a "
                        "walking engine has no smooth way into yet; taken when the figure is loaded again")
    b = engine.body
    if isinstance(b, StanceBody) and not (engine.settled and b.k1 is None):
        raise PodaError("dynamics: not taken while the figure is stopping or starting (its stance brakes with "
                        "the forces it began with); send it again once it walks or stands")

    def swap(e: Any) -> None:
        model = e.body.walking if isinstance(e.body, StanceBody) else e.body
        if isinstance(model, DynamicBody):
            model.set_forces(e.index, dyn)
        e.dynamics, e._forces = dyn, None             # (a stop's braking limit, eq. 14: from these)
        e.bend.rewind(e.index)
    _walked(engine, swap, watch, watch_s)


def _walked(engine: Any, swap: Callable[[Any], None], watch: Callable[[Any], None] | None,
            watch_s: float) -> None:
    """`swap(e)` made on a copy of `engine` from its next frame (its blocks ahead undone), walked
    through (`Engine._probe`: UnreachableError, the engine untouched), then on the engine: the
    walk-through's frames kept as its next ones where they can be (`Engine._adopt`)."""
    lo, hi = engine.checked_height_m
    change = _Change(engine.plan, engine._steer, False, False, lo, hi, engine.index * engine.dt)
    trial = copy.deepcopy(engine, engine._copy_memo())
    trial._rewind_block()
    swap(trial)
    kept = engine._probe(trial, change, watch, watch_s)
    if kept is not None:
        engine._adopt(*kept)
    else:
        engine._rewind_block()
        swap(engine)
