"""What `poda walk --rig` and `poda replay` share: rig flags, pre-flight, the --realtime check, the
stream (drivers from `_drivers`) with its status line and summary, and the recording written on every
exit path."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable

import numpy as np

from ..bridge.faults import SafeStop
from ..bridge.recording import Recorder
from ..bridge.rig import Rig
from ..bridge.safety import Safety, SpeedWatch
from ..bridge.scheduling import realtime, restore_scheduling
from ..bridge.shutdown import Interrupted, Signals, shielded, signal_name
from ..bridge.stream import EXIT_FAULT, Status, Stream, StreamOptions, StreamResult
from ..bridge.telemetry import Telemetry
from ..drivers.base import BusFault
from ..drivers.registry import load_driver
from ..errors import PodaError
from ..files import check_output
from ..live.inbox import Inbox
from ..live.performer import EStop, snapshot
from ..locomotion.engine import Engine
from ._drivers import make_drivers, port_overrides
from ._flags import fault_spec, file_name, integer, real

#: exit status of a run an e-stop command ended (torque off at once)
EXIT_ESTOP = 4
#: the longest soft start or stop (s)
MAX_RAMP_S = 60.0
#: the most retries of a transaction within a frame (each costs a reply timeout)
MAX_RETRIES = 10
#: the SCHED_FIFO priority of a rig's clock and bus threads when --realtime is not given, taken where
#: the system permits it: in process, the emulated bus, the studio's page and the live inputs share the
#: interpreter lock with the stream, and under load a 100 ms bus watchdog trips without it (docs/bridge.md)
AUTO_REALTIME = 10


def add_rig_flags(p, rig_required: bool) -> None:
    p.add_argument("--rig", required=rig_required, metavar="RIG", type=file_name,
                   help="stream to the servos of this rig (a rig TOML file or a shipped rig's name)")
    p.add_argument("--port", action="append", default=[], metavar="[BUS=]PORT",
                   help="override a bus's port (BUS= needed when the rig has several buses); "
                        "'emulated' runs an emulated bus in-process")
    p.add_argument("--emulate-faults", metavar="SPEC", default=None, type=fault_spec,
                   help="with --port emulated: fault injection, e.g. 'drop=0.01,corrupt=0.01,seed=1'")
    p.add_argument("--soft-start", type=real(0.0, MAX_RAMP_S, unit="s"), default=1.0, metavar="S",
                   help="seconds to move from the present positions to the first frame (default 1)")
    p.add_argument("--soft-stop", type=real(0.0, MAX_RAMP_S, unit="s"), default=0.0, metavar="S",
                   help="on a normal end, seconds to move to the rest pose before torque off (default 0: none)")
    p.add_argument("--feedback-every", type=integer(1, 1_000_000), default=1, metavar="K",
                   help="read present positions every K frames")
    p.add_argument("--health-every", type=real(0.0, 3600.0, unit="s"), default=0.0, metavar="S",
                   help="read every servo's error, temperature and load every S seconds (default 0: only "
                        "when a servo falls behind its goal)")
    p.add_argument("--retries", type=integer(0, MAX_RETRIES), default=2, metavar="N",
                   help="retries per transaction within a frame")
    p.add_argument("--silent-frames", type=integer(1, 1_000_000), default=5, metavar="N",
                   help="stop safely after a servo gives no valid status for N frames in a row (default 5)")
    p.add_argument("--force", action="store_true", help="stream even if the pre-flight speed check fails")
    p.add_argument("--realtime", type=int, default=AUTO_REALTIME, action=_Asked, metavar="PRIORITY",
                   help="run the clock and bus threads real-time (SCHED_FIFO at PRIORITY, 1-99; Linux, where "
                        f"permitted: root or CAP_SYS_NICE) so other load cannot delay a frame (default "
                        f"{AUTO_REALTIME} where permitted, else normal priority without a word; 0: off)")
    p.set_defaults(check=check_rig_flags, realtime_asked=False)


class _Asked(argparse.Action):
    """--realtime given on the command line (`realtime_asked`): a priority the system does not permit is
    then said; the default's is taken where permitted, silently."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        namespace.realtime_asked = True


def check_rig_flags(args) -> None:
    """What the rig flags say together: fault injection is for an emulated bus only."""
    if args.emulate_faults and not any(p.rpartition("=")[2] == "emulated" for p in args.port):
        raise PodaError(f"--emulate-faults {args.emulate_faults}: fault injection needs an emulated bus "
                        f"(--port emulated); real servos cannot be made to fail on request")


def check_preflight(rig: Rig, q: np.ndarray, rate_hz: float, force: bool, feedback_every: int = 1) -> SpeedWatch:
    """Refuse (PodaError) a frame rate the rig's buses cannot keep with present positions read every
    `feedback_every` frames (`Rig.check_rate`), and a planned run
    q (T, n) that moves a joint faster than its servo (naming the worst move), unless `force`; say how
    many commands the limits will clamp. Returns the joints' peak speeds (`SpeedWatch`)."""
    _bus_notes(rig, rate_hz, feedback_every)
    watch = SpeedWatch(Safety(rig, rate_hz))
    watch.add(np.asarray(q), 0)
    _preflight_verdict(watch, len(q) / rate_hz, force, None)
    return watch


def speed_watch(rig: Rig, engine: Engine, seconds: float) -> SpeedWatch:
    """Each servo's peak speed over the next `seconds` of `engine`'s frames, computed on a copy block
    by block (nothing kept but a block and the peaks) — the engine itself is left as it was."""
    watch = SpeedWatch(Safety(rig, engine.rate_hz))
    probe = snapshot(engine)
    left = int(round(seconds * engine.rate_hz))
    while left > 0:
        k0 = probe.index
        q = np.array([probe.step().q for _ in range(min(left, probe.block_frames))])
        watch.add(q, k0)
        left -= len(q)
    return watch


def check_engine_preflight(rig: Rig, engine: Engine, seconds: float, force: bool,
                           advice: Callable[[], str | None] | None = None, feedback_every: int = 1) -> SpeedWatch:
    """`check_preflight` for the next `seconds` of `engine`'s frames (`speed_watch`); a refusal names
    the worst move and `advice()`, a change computed and checked to pass (None: none found)."""
    _bus_notes(rig, engine.rate_hz, feedback_every)
    watch = speed_watch(rig, engine, seconds)
    _preflight_verdict(watch, seconds, force, advice)
    return watch


def _bus_notes(rig: Rig, rate_hz: float, feedback_every: int) -> None:
    rig.check_rate(rate_hz, feedback_every)
    for bus in rig.buses:
        if not load_driver(bus.driver).feedback:
            print(f"pre-flight: bus '{bus.name}' ({bus.driver}) has no position feedback: it starts from the "
                  f"figure's reference pose and nothing is read back", file=sys.stderr)


def _preflight_verdict(watch: SpeedWatch, seconds: float, force: bool,
                       advice: Callable[[], str | None] | None) -> None:
    v = watch.worst()
    if v is not None:
        if not force:
            works = advice() if advice is not None else None
            fix = f"{works} passes it (checked)" if works else "slow the gait down"
            raise PodaError(f"pre-flight: {v} — the worst of the first {seconds:g} s; {fix}, or pass --force")
        print(f"pre-flight (forced): {v} — the worst of the first {seconds:g} s", file=sys.stderr)
    if watch.beyond:
        print(f"pre-flight: {watch.beyond} commands beyond a joint limit will be clamped", file=sys.stderr)


def _status_printer(live: Callable[[], str] | None = None):
    """The stream's status line (on a terminal rewritten in place), after `live()` (what `poda drive`
    shows of the walk) when given."""
    tty = sys.stderr.isatty()

    def show(s: Status) -> None:
        line = (f"frame {s.frames}  {s.rate_hz:6.1f} Hz  p99 late {s.p99_late_s * 1e3:.2f} ms  "
                f"faults {s.faults}  skipped {s.skipped}")
        if live is not None:
            line = f"{live()}  |  {line}"
        print(("\r" + line + "   ") if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
    return show, (4.0 if tty else 0.2)


def check_realtime(priority: int, asked: bool = True) -> None:
    """--realtime: 0 (off) or a SCHED_FIFO priority 1-99; says so when the system does not permit a
    priority `asked` for (the default's is taken where permitted, silently)."""
    if not 0 <= priority <= 99:
        raise PodaError(f"--realtime {priority}: a real-time priority is 1-99 (0: off)")
    before = realtime(priority)
    restore_scheduling(before)
    if priority and before is None and asked:
        print(f"--realtime {priority}: real-time scheduling is not permitted here (it needs Linux and root or "
              f"CAP_SYS_NICE); running at normal priority", file=sys.stderr)


def add_record_flags(p, what: str) -> None:
    p.add_argument("--record", metavar="FILE.npz", type=file_name, help=what)
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file (default: refuse)")


def recorder_for(args, joint_names, leg_names, rate_hz: float, config: str, settings: dict) -> Recorder | None:
    """With --record: a Recorder whose rows go to a folder beside the file, once the file is known to
    be writable (refused now, before any port opens, when it exists without --overwrite or cannot be
    written)."""
    if not args.record:
        return None
    path = check_output(args.record, args.overwrite, "--record")
    return Recorder(joint_names, leg_names, rate_hz, config=config, settings=settings, beside=path)


def torque_after(close_faults: list[BusFault], hold: bool) -> str:
    """What the servos were left in, truthfully: "torque off", holding, or the servos not confirmed off."""
    if hold:
        return "holding torque (rig on_fault = hold)"
    if not close_faults:
        return "torque off"
    by_bus: dict[str, list[BusFault]] = {}
    for f in close_faults:
        by_bus.setdefault(f.bus, []).append(f)
    parts = []
    for bus, faults in by_bus.items():
        ids = [str(f.servo_id) for f in faults if f.servo_id is not None]
        parts.append(f"bus '{bus}'" + (f" servo{'s' if len(ids) > 1 else ''} {', '.join(ids)}" if ids else "")
                     + f" ({faults[-1]})")
    return "torque NOT confirmed off on " + "; ".join(parts)


def stream_run(rig: Rig, frames, args, rate_hz: float, recorder: Recorder | None, signals: Signals,
               live: Callable[[], str] | None = None, telemetry: Telemetry | None = None,
               emulated: dict | None = None, inbox: Inbox | None = None) -> int:
    """Stream `frames` to the rig's servos; print the summary; save the recording to --record (every
    exit path once a frame was sent: a run that sent nothing leaves an existing file as it was).
    The one shutdown path: whatever ends the stream (its end, a fault, a signal, an e-stop, an
    exception) closes it — torque off unless the rig holds on a fault — and saves the recording,
    shielded from signals. A run that ended after a request (`Signals.requested`: the controlled stop
    of `poda drive`) exits as that signal. `live()`: the start of the status line; `telemetry`: where
    the stream keeps what it learns of each servo (the studio's servo panel); `emulated`: the emulated
    buses of --port emulated to serve the rig with (`make_drivers`), kept open for the caller (the studio
    arms again on the same servos after an E-STOP) — without it they are made here and closed. `inbox`:
    the live inputs' (poda_hw.live.inbox), whose `estop` cuts torque through the stream at once, in the
    input's own thread (`Stream.estop`), not when the frame loop next takes the inbox."""
    check_realtime(args.realtime, args.realtime_asked)
    show, hz = _status_printer(live)
    opts = StreamOptions(rate_hz=rate_hz, soft_start_s=args.soft_start, soft_stop_s=args.soft_stop,
                         feedback_every=args.feedback_every, health_every_s=args.health_every,
                         retries=args.retries, silent_frames=args.silent_frames, status=show, status_hz=hz,
                         realtime_priority=args.realtime)
    keep = emulated is not None
    drivers, emulated = make_drivers(rig, port_overrides(rig, args.port), args.driver, args.emulate_faults,
                                     emulated=emulated)
    stream = Stream(rig, drivers, opts, recorder=recorder, keep_rows=False, telemetry=telemetry)
    result: StreamResult | None = None
    hold = False
    close_faults: list[BusFault] = []
    saved = None
    if inbox is not None:
        inbox.on_estop = lambda source: stream.estop(EStop(source))
    try:
        try:
            stream.open()
            result = stream.run(frames, signals)
        except (SafeStop, BusFault) as e:
            result = StreamResult("fault", str(e), EXIT_FAULT, stream.frames_sent, stream.skipped,
                                  stream.lateness_s(), stream.log.lateness)
        except Interrupted as e:
            result = stream.interrupted(e.signum)
        except EStop as e:
            result = StreamResult("e-stop", f"stopped by an {e}", EXIT_ESTOP, stream.frames_sent, stream.skipped,
                                  stream.lateness_s(), stream.log.lateness)
        if result.reason == "end" and signals.requested is not None:
            name = signal_name(signals.requested)
            result = dataclasses.replace(stream.interrupted(signals.requested),
                                         message=f"a controlled stop on {name}")
    finally:
        with shielded():
            if inbox is not None:
                inbox.on_estop = None
            hold = rig.on_fault == "hold" and result is not None and result.reason == "fault"
            close_faults = stream.close(torque_off=not hold)
            for em in () if keep else emulated.values():
                em.close()
            if recorder is not None and stream.frames_sent:
                recorder.extra.update(stream.columns())
                recorder.settings["stream"] = {
                    "rig": str(rig.path), "reason": result.reason if result else "error",
                    "message": result.message if result else "", "skipped": stream.skipped,
                    "soft_start_s": opts.soft_start_s, "soft_stop_s": opts.soft_stop_s}
                saved = recorder.save(args.record, args.overwrite, "--record")
            if recorder is not None:
                recorder.close()
            stream.log.close()
            if result is None and close_faults:  # an exception is on its way out: say what it left on
                print(torque_after(close_faults, hold), file=sys.stderr)
    assert result is not None
    if sys.stderr.isatty():
        print(file=sys.stderr)
    result.close_faults = close_faults
    print("\n".join(stream.summary(result)))
    if recorder is not None:
        print(f"  recording: {saved}" if saved else f"  recording: not written (no frame was sent; {args.record} "
              "left as it was)")
    after = torque_after(close_faults, hold)
    if result.reason == "fault":
        print(f"stopped safely: {result.message}; {after}", file=sys.stderr)
    elif result.reason != "end":
        print(f"{result.message}; {after}", file=sys.stderr)
    elif close_faults:
        print(f"the run ended, but {after}", file=sys.stderr)
        return EXIT_FAULT
    return result.exit_code
