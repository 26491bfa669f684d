"""A walking engine refitted to an edited figure mid-walk, from the next frame: new steps (the legs' key
leg positions with their centre angles and gains, paper *Leg Support and Transfer Trajectories*), new
dynamics (the body's mass and the legs' force limits, eq. 14–15).

    restep(engine, steps)          # PodaError (one line, why) and the engine as it was, or taken
    redynamics(engine, dynamics)   # likewise
    rereference(engine, figure)    # likewise: the figure's legs' new reference positions

Here: what may be refitted when, and why not; the refit itself is the engine's (`Engine.refit`).
Each leg walks its new step from its next lift-off: the engine's blocks computed ahead are undone
from the next frame on, so every lift-off from then on adapts the new step
(`Step.adapt`, eq. 11's foothold unchanged), while a transfer in flight keeps the step it began with
(its `Transfer` holds it). The change is checked as a gait change is: the plan's steady check
(`WalkPlan.check`: the top of each step in reach under the body's bounce, the feet's speed), then the
engine's walk-through on a copy (reach, IK residual, ground) as long as `Engine._probe_end` says —
2.5 periods, or on a straight path with the body settled on it until every leg lands after its next
two lift-offs —, every leg's next transfer and landing; the walk-through's frames are kept as the
engine's next ones, as a command's are.

New dynamics swap the body model's horizontal parameters at the next frame (`DynamicBody.set_forces`:
its position, velocity, yaw and turn rate there kept, so the motion is continuous and only its
acceleration answers to the new force cap, eq. 14–15), walked through the same way. A new vertical
leg force (or mass, with one set) fixes a new transfer (eq. 13): the gait walked is then re-timed by
the engine's own gait change (`Engine.command(gait=...)`: each leg at its next mid-stance, the bounce
cross-fading), both undone together when it is refused.
A new gravity scales each leg's ballistic contribution to the bounce (its share g/N_s, eq. 12–13):
the body's height cross-fades to the same rhythm's under it over FADE_PERIODS periods
(`DynamicBody.set_gravity`, as a gait change's cross-fade), the plan checked against the new
bounce; only while walking steadily without sway (the sway's time constant is √(h/g)). No dynamics
are taken while the engine is stopping or starting (its stance brakes with the forces it began with).

New reference leg positions (the mid-stance feet, paper fig. 10): every foothold planned from the next
lift-off on is the new reference carried to the world at the predicted body pose (eq. 11), each planted
foot staying where it was placed (eq. 10) until its leg lifts; the steady plan is checked against the
legs' reach from the new references (a `LegReach` on them, the IK solver shared), then walked through.
The engine's figure becomes one whose changed legs are copies with their new reference (the other
chains shared), and the tables that read the references follow it: the reach, the footholds' planner
and its centre-of-mass offsets on a bend (`centred`), the sway's. Not taken: a reference's height
(its z sets the body's standing height, which the body model walks at), a reference change while the
body sways over its feet (the sway's error is taken about the references, eq. 9's support, and
would jump) or while posing.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

from ..errors import PodaError
from ..figure.model import Dynamics, Figure
from .engine import Engine, Frame
from .stance import StanceBody
from .step import Step


def restep(engine: Engine, steps: tuple[Step, ...], watch: Callable[[Frame], None] | None = None,
           watch_s: float = 0.0) -> None:
    """Walk `steps` (one per leg) from the next frame on (module doc), or raise PodaError and leave
    `engine` as it was. `watch(frame)` sees each frame of the walk-through (at least `watch_s` s of
    it), as in `Engine.command`; a PodaError it raises refuses the change."""
    if len(steps) != len(engine.legs):
        raise PodaError(f"steps: {len(steps)} given for {len(engine.legs)} legs")
    engine.refit(steps=tuple(steps), watch=watch, watch_s=watch_s)


def redynamics(engine: Engine, dyn: Dynamics, watch: Callable[[Frame], None] | None = None,
               watch_s: float = 0.0) -> None:
    """Walk with the dynamics `dyn` from the next frame on (module doc), or raise PodaError and leave
    `engine` as it was; `watch`, `watch_s` as in `restep`."""
    old = engine.dynamics
    gravity = dyn.gravity_mps2 != old.gravity_mps2
    retimed = not engine.kinematic and (dyn.vertical_force_n != old.vertical_force_n or (
        dyn.vertical_force_n is not None and (dyn.mass_kg != old.mass_kg or gravity)))
    b = engine.body
    if isinstance(b, StanceBody) and not (engine.settled and b.k1 is None):
        raise PodaError("dynamics: not taken while the figure is stopping or starting (its stance brakes with "
                        "the forces it began with); send it again once it walks or stands")
    if gravity and (isinstance(b, StanceBody) or any(g for _, g in engine.sway.gains)):
        raise PodaError("dynamics: a new gravity is taken only while walking without sway (the bounce "
                        "cross-fades under way, eq. 12; the sway's time constant is √(h/g))")
    if not retimed:
        engine.refit(dynamics=dyn, watch=watch, watch_s=watch_s)
        return
    saved = copy.deepcopy(engine)
    engine.refit(dynamics=dyn)                  # `watch` rides on the re-timing's walk-through
    try:                 # eq. 13's transfer from the new vertical force: the gait walked re-timed
        engine.command(gait=engine.gait.name, watch=watch, watch_s=watch_s)
    except BaseException:
        vars(engine).update(vars(saved))
        raise


def rereference(engine: Engine, figure: Figure, watch: Callable[[Frame], None] | None = None,
                watch_s: float = 0.0) -> None:
    """Plan the footholds from `figure`'s legs' reference positions (`figure` the engine's with only
    those changed: `referenced`) from the next lift-off on (module doc), or raise PodaError and leave
    `engine` as it was; `watch`, `watch_s` as in `restep`."""
    for c, d in zip(engine.legs, figure.legs):
        a, b = np.asarray(c.reference_in_parent), np.asarray(d.reference_in_parent)
        if a[2] != b[2]:
            raise PodaError(f"figure: leg {c.name}'s reference height changed ({a[2]:.4f} → {b[2]:.4f} m in its "
                            f"section): it sets the body's standing height, which a walking engine keeps; "
                            f"taken when the figure is loaded again (Save, then a new run)")
    if any(g for _, g in engine.sway.gains):
        raise PodaError(f"figure: reference positions not taken while the body sways over its feet (gait "
                        f"{engine.gait.name}'s sway gain, the figure's [sway]): the sway is taken about them")
    if engine.posing:
        raise PodaError("figure: reference positions not taken while posing; send them again once it walks or stands")
    engine.refit(figure=figure, watch=watch, watch_s=watch_s)


def referenced(old: Figure, fresh: Figure) -> Figure:
    """`old` with its legs' reference positions `fresh`'s: each changed leg a copy of its chain with
    the new reference, the other chains the same objects (the engine's tables are built on them),
    the standing pose `fresh`'s (it solves each leg at its reference)."""
    chains = []
    for c, d in zip(old.chains, fresh.chains):
        ref = d.reference_in_parent
        if c.is_leg and ref is not None and not np.array_equal(np.asarray(c.reference_in_parent), ref):
            c = copy.copy(c)
            c.reference_in_parent = ref.copy()
        chains.append(c)
    new = copy.copy(old)
    new.chains = chains
    new.__post_init__()
    new.reference_q = fresh.reference_q.copy()
    return new
