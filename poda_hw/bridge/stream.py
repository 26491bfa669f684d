"""The bridge's stream: frames → rig map → safety → one thread per bus → servos, on a fixed clock.

    with Stream(rig, drivers, StreamOptions(rate_hz=100)) as s:   # drivers: one per rig bus
        s.open()                      # open, identify, configure (arms the bus watchdog), read present
        result = s.run(frames, signals)   # torque on, soft start, frames, soft stop
    # leaving the block (or the process, via atexit) turns torque off unless the rig says `hold`

Clock: slot k is due at t0 + k / rate_hz on `time.perf_counter` (CLOCK_MONOTONIC), an absolute deadline,
so no drift accumulates; the clock thread sleeps to it (no busy wait of its own). At each slot it hands
every bus worker its goal ticks, waits until every bus has written them (one sync write each) — that
instant is the frame's send time — and records the row. Before it sleeps to a slot it hands each
driver the goals it will send there (`Driver.prepare_goal`), so that their packet is built in the
slack and the write at the slot only transmits. The workers then read present positions (every
`feedback_every` slots) while the clock thread sleeps.

Overrun policy: a frame whose slot is already more than one period past when the clock thread gets to
it is skipped (not sent; counted in `skipped`) so the stream catches up with the clock instead of
falling behind it; a frame less than a period late is sent late (its lateness is recorded). A frame's
command is proposed by the safety layer and committed only when it is sent, so a skipped frame changes
neither the slew state nor the clamp and slew counts: what is sent still respects the slew cap.

Frames are computed by the caller's iterator in the clock thread, in the slack after each send (the
CLI's is the live frame source, poda_hw.live.performer: a block at a time, each checked before it is
sent). An exception from the iterator (an e-stop) ends the run; the caller's shutdown turns torque off.
A producer thread would compete with the bus workers for the GIL (5 ms switch interval); instead the
stream lowers the switch interval to 0.5 ms while it runs so a waking thread gets the GIL quickly.
With `realtime_priority` > 0 the clock thread (for the run) and the bus threads run under SCHED_FIFO
(Linux, where permitted), so other processes' load does not delay a send or a reply's read.

The bus workers and the typed messages they pass back are in poda_hw.bridge.worker. What the stream
learns of each servo (goal sent, present read, health, faults) is kept for a live panel in `telemetry`
(poda_hw.bridge.telemetry: references assigned, nothing converted in the clock thread).

Keeping up: a run whose slots are all reached more than a period late for `MAX_OVERRUN_S` in a row
stops as a fault, and one that skips more than `MAX_SKIPPED_FRACTION` of its frames ends as one: "the
bus could not keep up with N Hz".

Shutdown (poda_hw.bridge.shutdown): every option is checked when the options are made, the soft
start's target before torque goes on; every wait of the clock thread polls the signal flag at least
every `POLL_S`; `close()` is shielded from signals and retries torque off (the driver's), naming the
servos it could not reach.

E-STOP (`estop(error)`, from any thread: an input's, through the inbox): torque off at once in the
caller's thread, not at the clock thread's next step. Each bus's transactions are one at a time under
its lock (its worker's, the E-STOP's, the close's), so the E-STOP waits only for the transaction in
flight; once cut, no worker begins another and torque on is refused, so nothing is sent after it. The
clock thread sees it at its slot (torque is off already) and the run raises `error`; its close turns
torque off again, confirmed.

Faults: a failed transaction is retried while the frame's budget lasts (`retries`, and only before the
next slot is due); every failure is counted (`FaultLog`); a persistent or serious one ends the run
with a `SafeStop` message (poda_hw.bridge.faults). A present position more than `track_ticks` from the goal
triggers a health read, so a servo that dropped torque on a hardware error is named with its bits.
"""

from __future__ import annotations

import atexit
import gc
import math
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Protocol, TypeVar

import numpy as np

from ..drivers.base import BusFault, Driver
from ..errors import PodaError
from .faults import TRANSIENT, FaultLog, SafeStop
from .rig import Rig
from .safety import Command, Safety
from .scheduling import realtime, restore_scheduling
from .shutdown import Interrupted, Signals, exit_code, shielded, signal_name
from .spool import Column
from .streamlog import Lateness, StreamLog
from .telemetry import Telemetry
from .worker import BusOk, BusWorker, Crashed, Failed, HealthRead, Job, Present

#: exit status of a run ended by a bus fault (SafeStop); 0 normal, 128 + n a signal, 1 user error
EXIT_FAULT = 3
#: the longest the clock thread waits without looking at the signal flag (s)
POLL_S = 0.1
#: every slot reached more than a period late for this long (s) in a row: the bus cannot keep up
MAX_OVERRUN_S = 1.0
#: a run that skipped more than this fraction of its frames did not keep up
MAX_SKIPPED_FRACTION = 0.1
SWITCH_INTERVAL_S = 0.0005
#: a set-up step (identify, configure: ~80 transactions each, all or nothing) is tried this often on
#: transient faults (at 2 % faulty replies one configure() of 12 servos succeeds ~20 % of the time)
SETUP_ATTEMPTS = 30
if TYPE_CHECKING:
    from .recording import Recorder

T = TypeVar("T")


class StreamFrame(Protocol):
    """What the stream needs of a frame (an engine `Frame` has more): its index, time (s) and joint
    angles q (n_joints,) rad."""

    @property
    def index(self) -> int: ...

    @property
    def t(self) -> float: ...

    @property
    def q(self) -> np.ndarray: ...


@dataclass
class StreamOptions:
    """How to stream. Times in s; `rest_q` (n_joints,) rad is the soft stop's pose (None: the figure's
    reference pose); `status(Status)` is called at most `status_hz` times a second."""

    rate_hz: float = 100.0
    soft_start_s: float = 1.0
    soft_stop_s: float = 0.0
    rest_q: np.ndarray | None = None
    feedback_every: int = 1
    health_every_s: float = 0.0
    retries: int = 2
    silent_frames: int = 5
    track_ticks: int | None = None  # None: 4 × each servo's slew cap
    hang_s: float = 1.0
    status: Callable[[Status], None] | None = None
    status_hz: float = 4.0
    realtime_priority: int = 0  # > 0: clock and bus threads under SCHED_FIFO at it (Linux, if permitted)

    def __post_init__(self) -> None:
        """PodaError naming the first field out of its range (before anything reaches a servo)."""
        def number(name: str, ok: Callable[[float], bool], what: str) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(v)) or not ok(float(v)):
                raise PodaError(f"stream option {name} = {v!r}: must be {what}")

        def integer(name: str, least: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
                raise PodaError(f"stream option {name} = {v!r}: must be an integer >= {least}")

        for name in ("rate_hz", "hang_s", "status_hz"):
            number(name, lambda v: v > 0, "a finite number > 0")
        for name in ("soft_start_s", "soft_stop_s", "health_every_s"):
            number(name, lambda v: v >= 0, "a finite number >= 0")
        integer("feedback_every", 1)
        integer("retries", 0)
        integer("silent_frames", 1)
        integer("realtime_priority", 0)
        if self.track_ticks is not None:
            integer("track_ticks", 1)
        if self.rest_q is not None:
            rest = np.asarray(self.rest_q, dtype=float)
            if rest.ndim != 1 or not np.isfinite(rest).all():
                raise PodaError(f"stream option rest_q: must be finite joint angles (n_joints,), not {self.rest_q!r}")


@dataclass
class Status:
    frames: int
    elapsed_s: float
    rate_hz: float
    p99_late_s: float
    faults: int
    skipped: int


@dataclass
class StreamResult:
    """How a run ended: reason "end" | "fault" | a signal's name ("SIGINT", "SIGHUP", ...), its message and
    exit status."""

    reason: str
    message: str
    exit_code: int
    frames: int
    skipped: int
    lateness_s: np.ndarray  # (frames,) when the rows are kept, else (0,)
    lateness: Lateness = field(default_factory=Lateness)  # the whole run's, always
    close_faults: list[BusFault] = field(default_factory=list)


def sleep_until(deadline: float, stop: Callable[[], bool] = lambda: False) -> bool:
    """Sleep to an absolute perf_counter deadline, in steps of at most `POLL_S`; False as soon as
    `stop()` holds (checked before each step: a signal's handler only sets a flag, and the sleep it
    interrupts resumes), True at the deadline."""
    while not stop():
        dt = deadline - time.perf_counter()
        if dt <= 0:
            return True
        time.sleep(min(dt, POLL_S))
    return False


def joined(thread: threading.Thread, timeout_s: float) -> bool:
    """Join `thread` for up to `timeout_s`; whether it ended."""
    thread.join(timeout_s)
    return not thread.is_alive()


class Stream:
    """Streams frames to `drivers` (one per `rig.buses`, same order) under `Safety`; see the module doc.
    The rows of the frames sent (poda_hw.bridge.streamlog) are kept for `arrays()` in memory; with a
    `recorder`, each frame sent is added to it and the rows are kept where it keeps its own (a folder
    beside the recording: memory flat); with `keep_rows=False` and no recorder only a bounded window."""

    def __init__(self, rig: Rig, drivers: list[Driver], options: StreamOptions | None = None,
                 recorder: Recorder | None = None, keep_rows: bool = True, telemetry: Telemetry | None = None):
        if len(drivers) != len(rig.buses):
            raise PodaError(f"{len(drivers)} drivers for the rig's {len(rig.buses)} buses")
        self.rig, self.drivers = rig, list(drivers)
        self.options = o = options or StreamOptions()
        if o.rest_q is not None and np.shape(o.rest_q) != (rig.n_joints,):
            raise PodaError(f"stream option rest_q: {np.shape(o.rest_q)} angles for the rig's {rig.n_joints} joints")
        self.period_s = 1.0 / o.rate_hz
        self.safety = Safety(rig, o.rate_hz)
        self.faults = FaultLog({(b.name, s.id): s.joint for b in rig.buses for s in b.servos}, o.silent_frames)
        self.track = (np.full(rig.n_servos, o.track_ticks) if o.track_ticks
                      else 4 * self.safety.cap)
        ends = np.cumsum(rig.bus_sizes).tolist()
        self._slices = [slice(e - n, e) for e, n in zip(ends, rig.bus_sizes)]
        self._opened: list[Driver] = []
        self._workers: list[BusWorker] = []
        self._closed = False
        # each bus's transactions, one at a time: its worker's, the E-STOP's torque off, the close's
        self._bus_locks = [threading.Lock() for _ in rig.buses]
        self._cut = threading.Event()             # E-STOP: nothing more goes to any bus but torque off
        self._estop: BaseException | None = None  # what the run raises once cut
        self._stop: SafeStop | None = None
        self._last_health_check = -1e9
        self._health_due = [False] * len(rig.buses)
        self.skipped = 0
        self.ramp_slots = 0
        self._t0 = 0.0  # perf_counter time of slot 0
        self._overrun_since: float | None = None  # perf_counter time the current run of late slots began
        self._signals = Signals()  # the run's (not installed until run() is given one)
        self._slot = 0
        self._next_status = 0.0
        self.recorder = recorder
        self.log = StreamLog(rig.n_servos, keep_rows, recorder.folder if recorder is not None else None)
        self.present_at_start: np.ndarray | None = None
        #: what the stream last learnt of each servo (a live panel reads it from its own thread)
        self.telemetry = telemetry or Telemetry(rig)
        self.telemetry.attach(self.faults.counts, [d.feedback for d in self.drivers])

    # -- lifecycle ----------------------------------------------------------------------------
    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc) -> None:
        fault = exc[0] is not None and issubclass(exc[0], (SafeStop, BusFault))
        self.close(torque_off=not (fault and self.rig.on_fault == "hold"))

    def open(self) -> None:
        """Open every bus, check its servos, configure them (torque off, limits, watchdog) and read
        the present positions the soft start begins from; a bus without feedback (hobby PWM servos)
        begins from the figure's reference pose instead."""
        atexit.register(self._atexit)
        for drv in self.drivers:
            drv.open()
            self._opened.append(drv)
            self._setup(drv.identify, "identifying the servos")
            self._setup(drv.configure, "configuring the servos")
        declared = self.rig.to_ticks(self.rig.figure.reference_q)
        present = [self._setup(drv.read_present, "reading the present positions") if drv.feedback else start
                   for drv, start in zip(self.drivers, declared)]
        self.present_at_start = self.rig.join(present)
        self.safety.start(self.present_at_start)

    def _setup(self, fn: Callable[[], T], what: str) -> T:
        """A set-up step (idempotent), retried on transient faults; SafeStop when they persist;
        Interrupted when a signal came (checked before each attempt)."""
        attempts = 0
        while True:
            if self._signals.signum is not None:
                raise Interrupted(self._signals.signum)
            try:
                return fn()
            except BusFault as f:
                self.faults.add(-1, 0.0, f)
                attempts += 1
                if f.kind not in TRANSIENT or attempts == SETUP_ATTEMPTS:
                    raise SafeStop(f"{f} while {what}") from None

    def close(self, torque_off: bool = True) -> list[BusFault]:
        """Stop the workers (waiting up to `hang_s` for their transaction) and, unless `torque_off` is
        False, turn torque off and close every bus. Idempotent; signals meanwhile are recorded, never
        raised (`shielded`). Returns the faults met: one per servo whose torque off was not confirmed."""
        if self._closed:
            return []
        self._closed = True
        out: list[BusFault] = []
        with shielded():
            for w in self._workers:
                w.submit(None)
            end = time.perf_counter() + self.options.hang_s
            for w in self._workers:
                w.thread.join(timeout=max(0.0, end - time.perf_counter()))
            if torque_off:
                for b, drv in enumerate(self.drivers):
                    if drv in self._opened:
                        with self._bus(b):
                            out.extend(self._close_driver(self.rig.buses[b].name, drv))
            atexit.unregister(self._atexit)
        return out

    @contextmanager
    def _bus(self, b: int) -> Iterator[None]:
        """Bus `b` to oneself (its lock), waited for at most `hang_s`: past that its worker is hung in
        a transaction, and torque off is tried regardless (as a close always did)."""
        got = self._bus_locks[b].acquire(timeout=self.options.hang_s)
        try:
            yield
        finally:
            if got:
                self._bus_locks[b].release()

    def estop(self, error: BaseException) -> list[BusFault]:
        """E-STOP, from any thread: from now on no goal goes to any bus, torque goes off on every bus
        here and now (in the caller's thread, each bus's transaction in flight finished first: its
        lock), and the run raises `error` (at its clock's next step). The run's end then closes
        the stream as any (torque off again, confirmed, and the ports closed). Never raises; the faults
        met turning torque off (the close tries again). Idempotent; after the close, nothing."""
        if self._estop is None:
            self._estop = error
        self._cut.set()
        faults: list[BusFault] = []
        for b, drv in enumerate(self.drivers):
            with self._bus(b):
                if self._closed or drv not in self._opened:
                    continue
                try:
                    drv.torque(False)
                except BusFault as f:
                    faults.append(f)
                except Exception as e:  # a driver bug must not keep the other buses' servos on
                    faults.append(BusFault(self.rig.buses[b].name, None, "port", None, 0,
                                           f"driver failed turning torque off: {e!r}"))
        return faults

    def _cut_now(self) -> None:
        """Raise the E-STOP's error once the stream was cut (`estop`)."""
        if self._cut.is_set():
            assert self._estop is not None
            raise self._estop

    def _guarded(self, b: int, fn: Callable[[], T]) -> Callable[[], T]:
        """`fn` (a set-up write of the run: the start goal, torque on) under bus `b`'s lock, refused
        once cut: an E-STOP during the set-up is never followed by torque on."""
        def guarded() -> T:
            with self._bus_locks[b]:
                self._cut_now()
                return fn()
        return guarded

    def _close_driver(self, bus: str, drv: Driver) -> list[BusFault]:
        """`drv.close()` (torque off, retried by the driver); a driver that raises has every servo of
        its bus unconfirmed."""
        try:
            return drv.close()
        except Exception as e:  # a driver bug must not keep the other buses' servos on
            return [BusFault(bus, s.id, "port", None, 0, f"driver failed while closing: {e!r}")
                    for s in drv.bus.servos]

    def _atexit(self) -> None:
        self.close(torque_off=self.rig.on_fault != "hold")

    # -- the run ------------------------------------------------------------------------------
    def run(self, frames: Iterable[StreamFrame], signals: Signals | None = None) -> StreamResult:
        """Torque on, soft start from the present positions to the first frame, every frame at its
        slot, optional soft stop; ends on the last frame, a signal or a fault. `frames` yields engine
        `Frame`s (anything with `index`, `t` and `q`). From here on `signals` only set their flag (see
        poda_hw.bridge.shutdown); one before torque on raises Interrupted. PodaError, before torque
        on, for a first frame (the soft start's target) that is not finite."""
        o, sf = self.options, self.safety
        self._signals = signals = signals or Signals()
        signals.deferred = True
        it = iter(frames)
        first = next(it, None)
        if first is None:   # a live source ends without a frame on a signal: the run is that signal's
            if signals.signum is not None:
                return self.interrupted(signals.signum)
            return self._result("end", "no frames", 0)
        self._check_first(first)
        present = self.rig.split(sf.last.copy())
        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        gc.freeze()    # a full collection walks every object (numba's, LLVM's): 90-140 ms, all threads held
        # the clock thread's scheduling before torque on: the bus watchdog counts from there, and a
        # thread not yet under SCHED_FIFO could be starved past it before the first frame
        scheduling = realtime(o.realtime_priority)
        try:
            for b, (drv, p) in enumerate(zip(self.drivers, present)):   # torque on holds still
                self._setup(self._guarded(b, partial(drv.write_goal, p)), "writing the start goal")
            for b, drv in enumerate(self.drivers):
                self._setup(self._guarded(b, partial(drv.torque, True)), "turning torque on")
            self._workers = [BusWorker(b.name, d, o.retries, o.realtime_priority, lock, self._cut)
                             for b, d, lock in zip(self.rig.buses, self.drivers, self._bus_locks)]
            for w in self._workers:
                w.thread.start()
            self._t0 = time.perf_counter() + self.period_s
            self._slot = 0
            self._next_status = self._t0 + 1.0 / o.status_hz
            reason = self._stream(first, it, signals)
        finally:
            gc.unfreeze()
            sys.setswitchinterval(previous_interval)
            restore_scheduling(scheduling)
        return self._finish(reason, signals)

    def _check_first(self, first: StreamFrame) -> None:
        """The soft start's target (the first frame) must be finite joint angles (n_joints,) on every
        joint a servo drives."""
        q = np.asarray(first.q, dtype=float)
        if q.shape != (self.rig.n_joints,):
            raise PodaError(f"frame {first.index}: {q.shape} joint angles for the rig's {self.rig.n_joints} "
                            f"joints; torque stays off")
        bad = np.flatnonzero(~np.isfinite(q[self.safety.joint]))
        if len(bad):
            names = ", ".join(self.safety.names[i] for i in bad[:4]) + (" ..." if len(bad) > 4 else "")
            raise PodaError(f"frame {first.index} (the soft start's target): joint {names} is "
                            f"{q[self.safety.joint][bad[0]]}; torque stays off")

    def _stream(self, first: StreamFrame, it: Iterator[StreamFrame], signals: Signals) -> str:
        o, sf = self.options, self.safety
        for command in sf.ramp(self.rig.ticks(first.q), int(round(o.soft_start_s * o.rate_hz))):
            self.ramp_slots += 1
            if not self._send(command, None, signals):
                return self._why(signals)
        frame: StreamFrame | None = first
        while frame is not None:
            if not self._send(sf.propose(frame.q, frame.index), frame, signals):
                return self._why(signals)
            frame = next(it, None)
        if o.soft_stop_s > 0:
            rest = o.rest_q if o.rest_q is not None else self.rig.figure.reference_q
            for command in sf.ramp(np.rint(self.rig.ticks(rest)), int(round(o.soft_stop_s * o.rate_hz))):
                self.ramp_slots += 1
                if not self._send(command, None, signals):
                    return self._why(signals)
        for w in self._workers:  # the last frame's feedback
            w.submit(None)
            if not self._wait(partial(joined, w.thread), signals):
                break
        self._drain()
        if signals.signum is not None:
            return self._why(signals)
        return "fault" if self._stop else "end"

    def _why(self, signals: Signals) -> str:
        if signals.signum is not None:
            return signal_name(signals.signum)
        return "fault"

    def _wait(self, wait: Callable[[float], bool], signals: Signals) -> bool:
        """`wait(timeout_s)` (True once what it waits for happened) in steps of at most POLL_S, for up
        to `hang_s` in all; after a signal, one more step at most. Whether it happened."""
        steps = math.ceil(self.options.hang_s / POLL_S)
        for _ in range(steps):
            signalled = signals.signum is not None
            if wait(self.options.hang_s / steps):
                return True
            if signalled:
                return False
        return False

    def _keeping_up(self, deadline: float, index: int) -> bool:
        """Whether the clock thread reached this slot less than a period late, or has been late for less
        than MAX_OVERRUN_S; else the stream stops: the bus cannot keep up with the rate."""
        now = time.perf_counter()
        if now <= deadline + self.period_s:
            self._overrun_since = None
            return True
        if self._overrun_since is None:
            self._overrun_since = now
        if now - self._overrun_since < MAX_OVERRUN_S:
            return True
        self._set_stop(SafeStop(self._cannot_keep_up(f"every slot was over a period late for {MAX_OVERRUN_S:g} s "
                                                     f"(frame {index})")))
        return False

    def _cannot_keep_up(self, why: str) -> str:
        return f"the bus could not keep up with {self.options.rate_hz:g} Hz: {why}; lower --rate"

    def _send(self, command: Command, frame: StreamFrame | None, signals: Signals) -> bool:
        """Send `command` at the next slot and commit it to the safety layer; a frame too late is
        skipped (nothing sent, nothing committed). False when the stream must stop."""
        o = self.options
        slot = self._slot
        self._slot += 1
        deadline = self._t0 + slot * self.period_s
        for drv, sl in zip(self.drivers, self._slices):  # the packets built in the slack, not at the slot
            drv.prepare_goal(command.goal[sl])
        if not sleep_until(deadline, lambda: signals.signum is not None or self._cut.is_set()):
            self._cut_now()
            return False
        self._drain()
        if self._stop:
            return False
        index = frame.index if frame is not None else -1
        if not self._keeping_up(deadline, index):
            return False
        if frame is not None and time.perf_counter() > deadline + self.period_s:
            self.skipped += 1  # overrun: catch up with the clock
            return True
        goal = command.goal
        row = self.log.frames if frame is not None else -1
        t_s = frame.t if frame is not None else -1.0
        read = slot % max(1, o.feedback_every) == 0
        health = bool(o.health_every_s) and slot % max(1, int(round(o.health_every_s * o.rate_hz))) == 0
        budget_end = deadline + self.period_s - 0.001
        for b, (w, sl) in enumerate(zip(self._workers, self._slices)):
            fed = self.drivers[b].feedback  # a bus without feedback is only written
            w.submit(Job(slot, row, index, t_s, goal[sl], fed and (read or self._health_due[b]),
                         fed and (health or self._health_due[b]), budget_end))
            self._health_due[b] = False
        for w in self._workers:
            if not self._wait(w.wait_written, signals):
                self._cut_now()
                if signals.signum is not None:
                    return False
                self._stop = SafeStop(f"bus '{w.name}': the driver did not finish a write within "
                                      f"{o.hang_s:g} s (frame {index})")
                return False
        self._cut_now()          # cut meanwhile: what the workers had not begun was not sent
        self.safety.commit(command)
        self.telemetry.sent(goal)
        sent = max(w.sent_at for w in self._workers)
        if frame is not None:
            self.log.add(index, deadline - self._t0, sent - self._t0, goal, command.slewed)
            if self.recorder is not None:
                self.recorder.add(frame)
        if o.status is not None and sent >= self._next_status:
            self._next_status = sent + 1.0 / o.status_hz
            o.status(self.status())
        return True

    def _drain(self) -> None:
        """Take in what the workers learnt: faults, feedback, health."""
        for b, w in enumerate(self._workers):
            while w.results:
                item = w.results.popleft()
                frame = item.job.frame if item.job is not None else -1
                t_s = item.job.t_s if item.job is not None else -1.0
                match item:
                    case Failed(fault=f, final=final):
                        self.faults.add(frame, t_s, f)
                        if final:
                            self._set_stop(self.faults.failed(frame, t_s, f))
                    case BusOk():
                        self.faults.ok(w.name)
                    case Present(job=job, ticks=ticks):
                        self._feedback(b, job, ticks)
                    case HealthRead(health=health):
                        self.telemetry.health(b, health)
                        self._set_stop(self.faults.health(frame, t_s, w.name, health))
                    case Crashed(error=e):
                        self._set_stop(SafeStop(f"bus '{w.name}': driver failed: {e!r}"))

    def _set_stop(self, stop: SafeStop | None) -> None:
        if stop is not None and self._stop is None:
            self._stop = stop

    def _feedback(self, b: int, job: Job, present: np.ndarray) -> None:
        sl = self._slices[b]
        self.telemetry.present(b, present)
        if job.row >= 0:
            self.log.measured(job.row, sl.start, present)
        off = np.abs(np.asarray(present) - job.goal) > self.track[sl]
        if off.any() and time.perf_counter() - self._last_health_check > 1.0:
            # A servo far from its goal: its worker reads health next, to see whether it dropped
            # torque on a hardware error.
            self._last_health_check = time.perf_counter()
            self._health_due[b] = True

    # -- results ------------------------------------------------------------------------------
    def lateness_s(self) -> np.ndarray:
        """(frames,) send time minus deadline (s) when the rows are kept, else (0,)."""
        return self.log.lateness_s()

    @property
    def frames_sent(self) -> int:
        return self.log.frames

    def status(self) -> Status:
        rate, p99 = self.log.window()
        return Status(self.log.frames, self.log.last_sent_s(), rate, p99, self.faults.total, self.skipped)

    def _result(self, reason: str, message: str, code: int) -> StreamResult:
        return StreamResult(reason, message, code, self.log.frames, self.skipped, self.lateness_s(),
                            self.log.lateness)

    def _finish(self, reason: str, signals: Signals) -> StreamResult:
        self._cut_now()
        if reason == "fault":
            return self._result("fault", str(self._stop), EXIT_FAULT)
        if signals.signum is not None:
            return self.interrupted(signals.signum)
        total = self.log.frames + self.skipped
        if self.skipped > MAX_SKIPPED_FRACTION * total:
            return self._result("fault", self._cannot_keep_up(
                f"{self.skipped} of {total} frames skipped (more than {MAX_SKIPPED_FRACTION:.0%})"), EXIT_FAULT)
        return self._result("end", "", 0)

    def interrupted(self, signum: int) -> StreamResult:
        """The result of a run a signal stopped (also before it started: Interrupted)."""
        name = signal_name(signum)
        return self._result(name, f"stopped by {name}", exit_code(signum))

    def arrays(self) -> dict[str, np.ndarray]:
        """Recording arrays of the frames sent (T rows) and the rig's S servos: see docs/bridge.md
        (the rows empty when they are not kept)."""
        return {k: v.array() if isinstance(v, Column) else v for k, v in self.columns().items()}

    def columns(self) -> dict[str, np.ndarray | Column]:
        """`arrays()` with the per-frame ones as Columns (read chunk by chunk when saved)."""
        sf, n = self.safety, self.rig.n_joints
        rows = self.log.columns()

        def q_of(ticks: np.ndarray) -> np.ndarray:  # (k, S) ticks → (k, n) rad, NaN where not driven or read
            q = np.full((len(ticks), n), np.nan)
            q[:, sf.joint] = np.where(ticks >= 0, self.rig.servo_rad(ticks), np.nan)
            return q
        c = sf.clamps
        out: dict[str, np.ndarray | Column] = {
            **rows, "q_cmd": rows["cmd_ticks"].map(q_of, (n,), float),
            "q_meas": rows["meas_ticks"].map(q_of, (n,), float),
            "servo_bus": np.array([b.name for b in self.rig.buses for _ in b.servos], dtype=str),
            "servo_id": np.array([s.id for b in self.rig.buses for s in b.servos], dtype=np.int64),
            "servo_joint": np.array(sf.names, dtype=str),
            "tick_lo": sf.lo.copy(), "tick_hi": sf.hi.copy(), "slew_cap_ticks": sf.cap.copy(),
            "clamp_frame": np.array([x.frame for x in c], dtype=np.int64),
            "clamp_joint": np.array([x.joint for x in c], dtype=np.int64),
            "clamp_amount_rad": np.array([x.amount_rad for x in c], dtype=float),
        }
        out.update(self.faults.arrays())
        return out

    def summary(self, result: StreamResult) -> list[str]:
        """Lines for the end of a run: frames, timing, clamps, slew, faults, how it ended."""
        late = result.lateness
        lines = [f"stream: {result.frames} frames sent at {self.options.rate_hz:g} Hz"
                 f" (+{self.ramp_slots} soft start/stop), {result.skipped} skipped (overrun)"]
        if late.n:
            lines.append(f"  lateness: p50 {late.percentile(50) * 1e3:.3f} ms, p99 "
                         f"{late.percentile(99) * 1e3:.3f} ms, max {late.max_s * 1e3:.3f} ms")
        by, worst = self.safety.clamp_counts, self.safety.worst_clamp
        if worst is not None:
            lines.append(f"  clamped at a joint limit: {by.total()} commands ("
                         + ", ".join(f"{k} {v}" for k, v in by.most_common(4))
                         + f"); worst {worst.name} by {np.degrees(worst.amount_rad):.2f} deg at frame {worst.frame}")
        slewed = int(self.safety.slew_counts.sum())
        if slewed:
            lines.append(f"  slew-capped goals: {slewed}")
        lines.append(f"  bus faults: {self.faults.total}")
        lines.extend("    " + s for s in self.faults.summary())
        if result.close_faults:
            lines.append("  faults while turning torque off: " + "; ".join(str(f) for f in result.close_faults))
        return lines
