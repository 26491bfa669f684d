"""A `poda studio` run: the page, and the live runs it arms — the first at start, another after each
E-STOP when `Arm` is pressed.

    code = session(args, signals, Studio)

Each arming is a fresh `poda drive` start (`prepare`, `perform`): the start pre-flight, the soft start
from the servos' present positions, every block checked, the stream's safety and shutdown. E-STOP ends
the arming as it ends `poda drive` — torque off at once, through the stream's own close (measured on the
bus: tests/test_studio.py) — and the engine's process; the page stays and so does the bus (the emulated
servos of --port emulated, in their state; a real bus's port is opened again at Arm). Arm builds the
engine again from the flags with the gait walked at the E-STOP (its period, duty, speed: what the page
set) and the seconds left of --seconds; a pre-flight refusal says its line in the page and stays
disarmed. Ctrl-C and SIGTERM end the run, armed or not (torque off). The recording (--record) holds the
first arming: the later ones record nothing (said at Arm).

With a rig streaming under --realtime (PRIORITY ≥ 3: the stream's clock and bus threads at it, the frame
source's child one below), the page's threads run real-time too, at `PAGE_PRIORITY` (`page_priority`):
the studio is made — viser's event loop, the callbacks' pool it starts, the display thread — by a thread
under SCHED_FIFO, whose scheduling they inherit. Every thread of the process takes the interpreter lock
the stream's threads need, and a page thread the machine's ordinary load preempted while it held the
lock held the stream: the bus watchdog (100 ms) tripped within seconds of the walk at load 5-10
(docs/studio.md, "The stream beside the page"). Real-time, a page thread holding the lock runs until
it gives it up (within the switch interval) whatever else the machine runs; below the stream's, it
never delays a send.

With a rig the page also has the servo panel (the stream's `Telemetry`); Physics runs the physics
preview of the present settings in a process of its own (`PhysicsJob`).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from ..bridge.scheduling import realtime, restore_scheduling
from ..bridge.shutdown import Signals, exit_code
from ..bridge.telemetry import Telemetry
from ..errors import PodaError
from ..live.inbox import Inbox
from ._bridge import EXIT_ESTOP
from ._gaitwrite import is_shipped
from ._physics import PhysicsJob, present_args
from .drive import Drive, gait_names, perform, prepare, stopping_line

#: how often (s) a disarmed run looks at the signals and the clock while it waits for Arm
ARM_POLL_S = 0.1
#: the SCHED_FIFO priority of the page's threads beside a real-time stream (the lowest: below the
#: stream's and its frame source's)
PAGE_PRIORITY = 1


def page_priority(args, rig) -> int:
    """The page's threads' real-time priority for a run of `args` on `rig` (None: no rig): PAGE_PRIORITY
    when a rig streams under --realtime with room below it for the frame source's child (≥ 3), else 0
    (not real-time)."""
    return PAGE_PRIORITY if rig is not None and args.realtime >= PAGE_PRIORITY + 2 else 0


class _Now:
    """The arming in progress (its Drive) and what the page's status line shows of it."""

    def __init__(self, drive: Drive, armed) -> None:
        self.drive, self.armed = drive, armed

    def status(self) -> str:
        if not self.armed():
            return "disarmed (E-STOP): torque off, the engine stopped; Arm starts again"
        return self.drive.status()

    def state(self):
        performer = self.drive.status.performer
        return performer.state() if performer is not None else self.drive.engine.state()

    def outlook(self):
        """The engine's plan ahead (`Apart.outlook`), None before the frames run."""
        performer = self.drive.status.performer
        return None if performer is None else performer.outlook()


def session(args, signals: Signals, studio_class, token: str | None = None) -> int:
    """The studio run `args` asks for, served by `studio_class` (poda_hw.studio.server.Studio); the exit
    status (poda drive's: 4 when it ended disarmed, after an E-STOP); `token`: the one the page asks
    for (served beyond localhost), or None."""
    from ..studio.arming import ArmPanel
    from ..studio.document import FigureDocument
    from ..studio.physics import PhysicsPanel
    from ..studio.servos import ServoPanel
    from ..studio.step import StepPanel, walked_keys
    drive = prepare(args, signals)
    engine = drive.engine
    telemetry = Telemetry(drive.rig) if drive.rig is not None else None
    emulated: dict = {}
    arms: list[ArmPanel] = []
    now = _Now(drive, lambda: arms[0].armed)

    def arm_panel(s) -> ArmPanel:                      # just below E-STOP
        arms.append(ArmPanel(s.server, s.say, order=s.panels.estop.order + 0.5))
        return arms[0]
    def physics_panel(s) -> PhysicsPanel:             # the preview of the present settings
        return PhysicsPanel(s.server, s.say, lambda: PhysicsJob(present_args(args, now.state(), engine.figure)))
    def step_panel(s) -> StepPanel:                   # the walked legs' key positions, the handles following
        return StepPanel(s.server, s.editors, walked_keys(engine), lambda: s.latest)
    extras = [arm_panel, physics_panel, step_panel]
    if telemetry is not None:
        extras.append(lambda s: ServoPanel(s.server, telemetry.rows))
    host, port = args.http
    scheduling = realtime(page_priority(args, drive.rig))     # inherited by the threads the studio starts
    try:
        studio = studio_class(engine.figure, drive.inbox, now.status, gaits=gait_names(engine.figure),
                              postures=list(engine.figure.postures), speed_mps=engine.gait.speed_mps,
                              period_s=engine.gait.period_s, duty=engine.gait.duty, host=host, port=port,
                              extras=extras, document=FigureDocument.load(engine.figure.source),
                              gait=lambda: now.state().gait, unsaved=_unsaved(engine.figure.source),
                              outlook=now.outlook, token=token, timing=lambda: (now.state().period_s, now.state().duty))
    finally:
        restore_scheduling(scheduling)
    arm = arms[0]
    stream = {"telemetry": telemetry, "emulated": emulated} if drive.rig is not None else {}
    end_at = time.perf_counter() + args.seconds if args.seconds and math.isfinite(args.seconds) else math.inf
    try:
        print(f"studio on {studio.url}", file=sys.stderr, flush=True)
        print(stopping_line(engine, args.soft_stop if drive.rig is not None else 0.0), file=sys.stderr)
        while True:
            drive.performer.say = _both(drive.performer.say, studio.say)
            now.drive = drive
            arm.armed = True
            code = perform(drive, args, signals, studio.tap, **stream)
            if code != EXIT_ESTOP:
                return code
            arm.disarmed()
            studio.say("E-STOP: torque off, the engine stopped; Arm starts again")
            again = _rearm(args, signals, arm, now, drive.inbox, end_at, studio.say)
            if again is None:
                signum = signals.signum or signals.requested
                return exit_code(signum) if signum is not None else EXIT_ESTOP
            drive = again
    finally:
        for extra in studio.extras:
            if isinstance(extra, PhysicsPanel):
                extra.close()
        studio.close()
        for em in emulated.values():
            em.close()


def _unsaved(path: str) -> str | None:
    """Why the studio's Save does not write `path` (a shipped figure, the installed package's), or None."""
    if is_shipped(path):
        return (f"{Path(path).stem} is a shipped figure: copy {path} beside your project and run "
                f"poda studio on the copy")
    return None


def _signalled(signals: Signals) -> bool:
    return signals.signum is not None or signals.requested is not None


def _rearm(args, signals: Signals, arm, now: _Now, inbox: Inbox, end_at: float, say) -> Drive | None:
    """Wait, disarmed, for Arm; then the next arming made ready (`prepare` of the flags with the gait
    walked at the E-STOP and the seconds left), its pre-flight passed. None when the run ends first (a
    signal, --seconds over)."""
    while True:
        if _signalled(signals) or time.perf_counter() >= end_at:
            return None
        if not arm.wait(ARM_POLL_S):
            continue
        again = present_args(args, now.state(), now.drive.engine.figure)
        again.record = None
        if math.isfinite(end_at):
            again.seconds = max(end_at - time.perf_counter(), 1.0 / again.rate)
        try:
            drive = prepare(again, signals, inbox)
        except PodaError as e:
            say(f"refused: Arm: {e}")
            continue
        if args.record:
            say(f"armed again: {args.record} holds the first arming only")
        _keep_commands(inbox)
        return drive


def _keep_commands(inbox: Inbox) -> None:
    """Drop the E-STOPs pressed while disarmed (torque was off already); the other commands sent
    meanwhile stay, for the new arming's first frames."""
    for a in inbox.take():
        if a.command.kind != "estop":
            inbox.put(a.command, a.source)


def _both(*says):
    """A `say` that says a line to each of `says` (stderr and the page)."""
    def say(line: str) -> None:
        for s in says:
            s(line)
    return say

