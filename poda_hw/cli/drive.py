"""`poda drive FIGURE`: drive a walking figure live — from the keyboard, a gamepad, OSC or the Python
API (docs/live.md) — with a rig's servos following (`--rig RIG --port P|emulated`) or the engine alone
at frame rate.

Every command is tried as a whole before it takes effect (poda_hw.live.performer): one the engine
refuses, or whose frames a servo could not follow, changes nothing and says why in one line. The status
line shows the walk (speed, turn, gait, posture), the commands refused and inputs rejected, and with a
rig the bus's health. Ctrl-C: a controlled stop (the body stops, the feet plant, the rest posture, then
torque off); a second Ctrl-C, SIGTERM or the e-stop input: torque off at once. Exit status: 0 (the
--seconds ran out), 130 (SIGINT, also after a controlled stop), 143 (SIGTERM), 4 (e-stop), 3 (a bus
fault), 1 (a user error)."""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from ..bridge.recording import Recorder
from ..bridge.rig import Rig, load_rig
from ..bridge.safety import Safety
from ..bridge.shutdown import Interrupted, Signals, exit_code, shielded
from ..bridge.stream import sleep_until
from ..errors import PodaError
from ..figure.loader import load_figure
from ..figure.model import Figure
from ..live.apart import AHEAD_S, Apart
from ..live.inbox import Inbox
from ..live.inputs import open_input
from ..live.performer import FINALE_PREPARE_S, LEAD_MARGIN, EStop, Performer, SpeedCheck
from ..locomotion.engine import Engine, Frame
from ..locomotion.gait import NAMES, gait_pattern
from ._bridge import EXIT_ESTOP, add_record_flags, add_rig_flags, check_engine_preflight, recorder_for, stream_run
from ._common import add_walk_flags, engine_from_args, figure_for_rig, settings_of, stream_rate
from ._drivers import port_overrides
from ._flags import real, seconds
from ._twin import BusTwin, EngineTwin

#: frames the engine computes at a time in a live run: a block is computed in the clock thread between
#: sends, and before session 12 a posture's move cost ~3 ms a frame on servo_quadruped (12 on poda_quadruped),
#: so 64 frames at once held the clock past a 100 ms bus watchdog; the frames do not depend on it
LIVE_BLOCK_FRAMES = 16
#: without a rig (only a display follows the frames, no bus watchdog): a command prepared for the frame
#: its preparation is expected to end at (this × its recent cost ahead), and waited for when late
#: (live/performer.py `late_waits`)
NO_RIG_LEAD_MARGIN = 1.0


def register(sub) -> None:
    p = sub.add_parser("drive", help="drive a figure live (keyboard, gamepad, OSC), optionally on a rig's servos",
                       description=__doc__)
    add_drive_flags(p)
    p.add_argument("--input", metavar="SPEC", default=None,
                   help="keyboard, gamepad[:DEVICE][:MAPPING.toml] or osc[:[HOST:]PORT] (docs/live.md); "
                        "default: none (the Python API)")
    p.set_defaults(func=run)


def add_drive_flags(p) -> None:
    """The flags of a live run (`prepare`): poda drive's and poda studio's."""
    add_walk_flags(p, seconds=None)
    p.add_argument("--seconds", type=seconds, default=0.0, metavar="S",
                   help="end after S seconds (default 0: until Ctrl-C)")
    add_record_flags(p, "write the frames and the commands that took effect to a recording")
    add_rig_flags(p, rig_required=False)
    p.add_argument("--driver", default=None, help="with --rig: override the rig's driver on every bus")
    p.add_argument("--twin", action="store_true",
                   help="the MuJoCo twin: with --rig and --port emulated, its physics moves the emulated servos; "
                        "without a rig, it plays the engine's frames (docs/live.md)")
    p.add_argument("--preflight", type=real(0.0, 3600.0, lo_open=True, unit="s"), default=10.0, metavar="S",
                   help="with --rig: seconds of the walk to check before torque on (default 10)")


def gait_names(figure: Figure) -> list[str]:
    """The gaits `figure` can walk, by name: its own ([gaits]) then the named ones that fit its legs."""
    out = list(figure.gaits)
    for name in NAMES:
        try:
            gait_pattern(name, figure.hips_in_body(), figure.leg_names)
        except PodaError:
            continue
        if name not in out:
            out.append(name)
    return out


@contextmanager
def live_input(spec: str | None, inbox: Inbox, engine: Engine) -> Iterator[list[str]]:
    """The input `spec` names (poda_hw.live.inputs), started, and closed on the way out; yields its
    help lines. Without a spec, none: commands come through the Python API (`Inbox.put`)."""
    if spec is None:
        yield []
        return
    inp = open_input(spec, inbox, gait_names(engine.figure), list(getattr(engine.figure, "postures", {})),
                     speed_mps=engine.gait.speed_mps)
    inp.start()
    try:
        yield list(inp.help_lines())
    finally:
        inp.close()


class StatusLine:
    """What the status line shows of the walk (the engine's state at the end of the block computed
    ahead): speed, turn, gait, posture, what it is doing, commands refused, inputs rejected."""

    def __init__(self, performer: Apart | None, inbox: Inbox):
        self.performer, self.inbox = performer, inbox   # the frame source, once it runs (`perform`)

    def __call__(self) -> str:
        if self.performer is None:
            return "starting"
        s = self.performer.state()
        return (f"speed {s.speed_mps:.3f} m/s  turn {s.turn_rate_dps:+.0f} deg/s  gait {s.gait}  "
                f"posture {s.posture or '-'}  {s.mode}  refused {self.performer.refused}  "
                f"rejected {self.inbox.rejected_counts.total()}")


@dataclass
class Drive:
    """A live run made ready (`prepare`): the rig (or None), the engine, the recording (or None), the
    inbox every input puts its commands in, the performer (the live frame source) and its status line."""

    rig: Rig | None
    engine: Engine
    recorder: Recorder | None
    inbox: Inbox
    performer: Performer
    status: StatusLine


def prepare(args, signals: Signals, inbox: Inbox | None = None) -> Drive:
    """The live run `args` asks for (poda drive's and poda studio's flags), checked before any port
    opens: the rig, the engine, the start pre-flight, the performer (its `say` prints a refused
    command's line: to stderr, unless replaced) reading `inbox` (None: a new one)."""
    rig = load_rig(args.rig) if args.rig else None
    if rig is None and args.driver is not None:
        raise PodaError(f"--driver {args.driver}: a driver needs a rig (--rig)")
    if rig is not None:
        stream_rate(args, rig)
        check_twin(rig, args)
    engine = engine_from_args(args, figure_for_rig(args.figure, rig) if rig else load_figure(args.figure), rig,
                              LIVE_BLOCK_FRAMES)
    figure = engine.figure
    settings = settings_of(engine, args)
    rec = recorder_for(args, figure.joint_names, figure.leg_names, engine.rate_hz, figure.text, settings)
    forever = not args.seconds or math.isinf(args.seconds)
    frames = None if forever else int(round(args.seconds * engine.rate_hz))
    if rig is not None:
        check_engine_preflight(rig, engine, args.preflight, args.force, feedback_every=args.feedback_every)
    inbox = inbox if inbox is not None else Inbox()
    performer = Performer(engine, inbox, _check(rig, engine, args.force), recorder=rec, frames=frames,
                          driven=rig.driven if rig is not None else None, background=True,
                          lead_margin=LEAD_MARGIN if rig is not None else NO_RIG_LEAD_MARGIN, late_waits=rig is None)
    return Drive(rig, engine, rec, inbox, performer, StatusLine(None, inbox))


def perform(drive: Drive, args, signals: Signals,
            tap: Callable[[Iterable[Frame]], Iterable[Frame]] | None = None, **stream) -> int:
    """Run the performer's frames, computed apart (`Apart`: a process of its own, off the stream's clock;
    AHEAD_S of frames ahead for a rig's bus watchdog, two frames without a rig: only a display follows;
    real-time just below the stream under a --realtime asked for, never by default: its posture
    moves and walk-throughs are seconds of CPU that would hold a core from every ordinary thread),
    through `tap` (None: as they are): streamed to the rig's servos (and the emulated buses' twin with
    --twin), or at frame rate without one (and the MuJoCo twin with --twin); the exit status. `stream`:
    more of `stream_run`'s arguments (the studio's `telemetry` and `emulated`)."""
    with Apart(drive.performer, stop_when=lambda: signals.requested is not None,
               interrupted=lambda: signals.signum is not None,
               priority=max(0, args.realtime - 1) if drive.rig is not None and args.realtime_asked else 0,
               ahead_s=AHEAD_S if drive.rig is not None else 0.0) as source:
        drive.status.performer = source
        frames = tap(source) if tap is not None else source
        if drive.rig is not None:
            with twin_ports(drive.rig, args):
                return stream_run(drive.rig, frames, args, drive.engine.rate_hz, drive.recorder, signals,
                                  live=drive.status, inbox=drive.inbox, **stream)
        return run_engine(frames, drive.engine.rate_hz, drive.recorder, signals, drive.status, args,
                          EngineTwin(drive.engine.figure, drive.engine.dt) if args.twin else None)


def run(args) -> int:
    with Signals(requests=(signal.SIGINT,)) as signals:
        try:
            drive = prepare(args, signals)
            with live_input(args.input, drive.inbox, drive.engine) as help_lines:
                soft_stop_s = args.soft_stop if drive.rig is not None else 0.0
                for line in [*help_lines, stopping_line(drive.engine, soft_stop_s)]:
                    print(line, file=sys.stderr)
                return perform(drive, args, signals)
        except Interrupted as e:
            return exit_code(e.signum)


def stopping_line(engine: Engine, soft_stop_s: float) -> str:
    """How the run stops, with the controlled stop's bound at the walk's present speed (s)."""
    bound = FINALE_PREPARE_S + engine.rest_time_bound_s() + soft_stop_s
    rest = "the rest posture, " if "rest" in engine.figure.postures else ""
    return (f"Ctrl-C: a controlled stop (the body stops, the feet plant, {rest}then torque off) within {bound:.1f} s "
            f"at this speed; Ctrl-C again, SIGTERM or the e-stop input: torque off at once")


def check_twin(rig: Rig, args) -> None:
    """PodaError unless --twin (if given) has emulated servos to move: every bus on --port emulated."""
    if not args.twin:
        return
    ports = port_overrides(rig, args.port)
    if any(ports.get(b.name) != "emulated" for b in rig.buses):
        raise PodaError("--twin: the twin moves emulated servos: give --port emulated (every bus of the rig)")
    if args.emulate_faults:
        raise PodaError("--twin: --emulate-faults is not served behind the twin")


@contextmanager
def twin_ports(rig: Rig, args) -> Iterator[None]:
    """With --twin: the rig's emulated buses and the MuJoCo twin behind them in a process of their own
    (`BusTwin`), `args.port` pointed at their ptys; how the twin moved said at the end."""
    if not args.twin:
        yield
        return
    twin = BusTwin(rig)
    args.port = [f"{name}={path}" for name, path in twin.ports.items()]
    print(f"MuJoCo twin of {rig.figure.name} moves the emulated servos", file=sys.stderr, flush=True)
    try:
        yield
    finally:
        with shielded():
            print(twin.close().line, file=sys.stderr)


def _check(rig: Rig | None, engine: Engine, force: bool) -> SpeedCheck | None:
    """The check of every block: the rig's servo speeds (none without a rig, or with --force)."""
    return SpeedCheck(Safety(rig, engine.rate_hz)) if rig is not None and not force else None


def run_engine(frames: Iterable[Frame], rate_hz: float, rec: Recorder | None, signals: Signals, status: StatusLine,
               args, twin: EngineTwin | None = None) -> int:
    """Without a rig: hand out the (performer's) frames at frame rate (to the recording and the `twin`)
    until they end, a signal or an e-stop; save the recording; the exit status."""
    signals.deferred = True
    tty = sys.stderr.isatty()
    period_s = 1.0 / rate_hz
    t0 = next_status = time.perf_counter()
    code = 0
    try:
        for k, frame in enumerate(frames):
            if not sleep_until(t0 + k * period_s, lambda: signals.signum is not None):
                break
            if rec is not None:
                rec.add(frame)
            if twin is not None:
                twin.frame(frame)
            now = time.perf_counter()
            if now >= next_status:
                next_status = now + (0.25 if tty else 5.0)
                line = f"frame {frame.index}  {status()}"
                print(("\r" + line + "   ") if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
    except EStop as e:
        print(f"\nstopped by an {e}", file=sys.stderr)
        code = EXIT_ESTOP
    finally:
        with shielded():
            if twin is not None:
                print(f"\n{twin.line()}", file=sys.stderr)
            if rec is not None:
                if len(rec):
                    print(f"\n  recording: {rec.save(args.record, args.overwrite, '--record')}", file=sys.stderr)
                rec.close()
    if code:
        return code
    return exit_code(signals.exit_signal) if signals.exit_signal is not None else 0
