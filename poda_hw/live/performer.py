"""The live frame source: an engine steered by an inbox's commands, one checked block ahead.

    performer = Performer(engine, inbox, check=SpeedCheck(Safety(rig, rate_hz)), recorder=rec)
    stream.run(performer, signals)          # or: for frame in performer: ...

Blocks. The performer computes `engine.block_frames` frames at a time (the block), at most one block
ahead of the frame being sent, and checks each block before its first frame goes out: every driven
joint finite, and `check` (a servo's speed: the block joined to the frame sent before it, angles
clamped to the joint limits as the stream clamps them — `bridge.safety.preflight`). It keeps a snapshot
of the engine at the pending block's first frame (`snapshot`: `copy.deepcopy`, the compiled kernels and
the figure shared), holding that block (`Engine.compute_ahead`), so that a command can start from any
frame of the block without computing it again.

Commands. Before each frame k the inbox's arrivals are taken, in order, and each is tried as a whole:
from a snapshot at frame k, `commands.apply`, then the block after it, checked, and PROBE_PERIODS gait
periods and one old one past it, since a new gait or period reaches each leg only at its next
mid-stance. Those frames are the engine's own walk-through of the change (`Engine.command(watch=)`:
one walk serves its reach check and these, `_Watch`); a command the engine does not walk through (a
posture, a stop, a speed that starts a stopped walk) is walked on a copy here (`_probe`). A command the engine
refuses (PodaError) or whose block fails the checks is rolled back — the frames go on exactly as
before — and one line says which command and why. One that passes replaces the pending block; it is
recorded (`Recorder.add_command(k, source, json)`) as taking effect before frame k. `estop` raises
`EStop` at once (torque off is the stream's shutdown).

In the background (`background=True`, `poda drive`): a command's preparation (tens of ms) runs in a
thread of its own while the frames go on, for a frame far enough ahead for what preparations take
lately (LEAD_MARGIN × that), and is adopted before that frame — or tried again further ahead when it
came too late or the walk changed meanwhile (at most MAX_TRIES). Commands wait their turn, one
prepared at a time; a newer speed, turn, period or look replaces one of its kind still waiting. So a
command costs the stream no slot (and no bus watchdog), at the price of its latency. Where no servo
follows (no rig: only a display), `lead_margin=1` and `late_waits=True`: prepared for the frame its
preparation is expected to end at, and one not done by then waited for (at most LATE_WAIT_S) — a
display frame late, rather than prepared again further ahead.

Stopping. `finish()` (or `stop_when()` turning true, polled before each frame: a first SIGINT) is the
controlled stop: `engine.stop()` from the next frame, its blocks checked as any, until the engine has
settled (its last block's end); then the frames end (the stream's end turns torque off).

When the walk itself fails a block's check, with no command (the servos cannot follow where it goes),
the performer tries `stop` (the engine's controlled stop) in its place, from the block's first frame;
if that fails too, the frames end there (the stream's own end follows). A frame a check refused is
never handed out.

Memory: the pending block, two engine states and counters; nothing grows with the run.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import math
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, NoReturn

import numpy as np

from ..bridge.safety import Safety, SpeedViolation, preflight
from ..errors import PodaError
from ..locomotion.engine import Engine, Frame
from .commands import Command, apply
from .inbox import Arrival, Inbox


class EStop(BaseException):
    """An e-stop command arrived: torque off at once (BaseException: no `except Exception` keeps the
    servos on). `source`: the input it came from."""

    def __init__(self, source: str):
        self.source = source
        super().__init__(f"e-stop from {source}")


def _shared() -> dict[int, Any]:
    """A deepcopy memo of what never changes in an engine: the compiled kernels loaded (numba
    dispatchers, whose copy would pickle them: three quarters of a copy's time)."""
    prefix = __name__.split(".")[0] + ".compiled."
    return {id(v): v for name, module in list(sys.modules.items()) if name.startswith(prefix)
            for v in vars(module).values() if type(v).__module__.startswith("numba")}


def snapshot(engine: Engine) -> Engine:
    """An independent copy of `engine` (its frames from here equal the original's), sharing the figure
    and the compiled kernels."""
    return copy.deepcopy(engine, {**_shared(), id(engine.figure): engine.figure})


class SpeedCheck:
    """A block's joint speeds against each servo's slew cap (the stream's safety layer `safety`), the
    block joined to the frame before it; angles clamped to the joint limits first, as the stream and
    the start pre-flight treat them."""

    def __init__(self, safety: Safety):
        self.safety = safety

    def __call__(self, q_before: np.ndarray | None, q: np.ndarray, k0: int) -> SpeedViolation | None:
        """The first violation in q (T, n) rad, frames k0 … k0 + T − 1 (frame and time absolute), or None."""
        rows = q if q_before is None else np.vstack([q_before[None], q])
        v = preflight(self.safety, rows)
        if v is None:
            return None
        k = k0 + v.frame - (q_before is not None)
        return dataclasses.replace(v, frame=k, t_s=k / self.safety.rate_hz)

    def beyond(self, q: np.ndarray) -> int:
        """How many joint commands in q (T, n) lie beyond a joint limit (they are clamped when sent)."""
        qs = np.asarray(q)[:, self.safety.joint]
        return int(((qs < self.safety.lo_rad) | (qs > self.safety.hi_rad)).sum())


#: a block check: (the frame before or None, the block's q (T, n), its first frame index) → a reason or None
Check = Callable[[np.ndarray | None, np.ndarray, int], object | None]


#: a command is checked this many (new) gait periods past its block, plus one of the walk before it
#: (discarding the frames)
PROBE_PERIODS = 2.0
#: the longest a controlled stop may take to settle (s)
MAX_FINALE_S = 60.0
#: in the background, the longest the clock thread waits for the block computed ahead before it computes
#: the block itself (s)
AHEAD_WAIT_S = 1.0
#: in the background, the controlled stop's frames are prepared whole; not ready within this (s), the
#: standing stop in their place (computed block by block in the clock thread: it is quick); a loaded
#: machine takes 1.5 s to prepare them, and they are prepared for a frame 1.5 times that ahead
FINALE_PREPARE_S = 5.0
#: what preparing the controlled stop's frames is first taken to take (s): the rest posture's checks and
#: a few hundred frames (0.5 s alone on servo_quadruped, poda_quadruped, hexapod; more beside a stream)
FINALE_COST_S = 0.8
#: in the background: the commands waiting at most (the oldest dropped), the kinds a newer one of the
#: same kind replaces while waiting, the tries of a command prepared too late, the first guess of what
#: a preparation takes (s) and the margin of the frames ahead it is prepared for
MAX_WAITING = 64
SUPERSEDED = frozenset({"speed", "turn", "period", "look"})
MAX_TRIES = 4
FIRST_COST_S = 0.1
LEAD_MARGIN = 1.5
#: with `late_waits`, the longest a frame waits for the command prepared for it (s)
LATE_WAIT_S = 0.5


class _Refused(PodaError):
    """A frame of a command's walk-through failed the performer's checks: `why`."""

    def __init__(self, why: object):
        self.why = why
        super().__init__(str(why))


class _Watch:
    """The performer's checks riding on the engine's walk-through of a command (`Engine.command(watch=)`):
    the frames from k on, after q_before (n,) (None: the first), judged a `block` at a time by `judge`
    (the performer's `_judge`), raising _Refused at the first that fails; frames past `left` (None: no
    end) are never sent and not judged. `seen` counts the frames judged or waiting."""

    def __init__(self, judge: Callable[..., object | None], q_before: np.ndarray | None, k: int,
                 names: list[str], block: int, left: int | None):
        self.judge, self.q_before, self.k, self.names, self.block, self.left = judge, q_before, k, names, block, left
        self.rows: list[np.ndarray] = []
        self.seen = 0

    def __call__(self, frame: Frame) -> None:
        if self.left is not None and self.seen >= self.left:
            return
        self.rows.append(frame.q)
        self.seen += 1
        if len(self.rows) >= self.block and (why := self.flush()) is not None:
            raise _Refused(why)

    def flush(self) -> object | None:
        """Judge the frames waiting; why they fail, or None."""
        if not self.rows:
            return None
        q, self.rows = np.array(self.rows), []
        why = self.judge(self.q_before, q, self.k, self.names)
        self.q_before, self.k = q[-1], self.k + len(q)
        return why


def rest_command(engine: Engine) -> Command:
    """What the controlled stop applies: the figure's rest posture, or the standing stop without one."""
    return Command.make("posture", "rest") if "rest" in engine.figure.postures else Command.make("stop")


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@dataclasses.dataclass(frozen=True)
class _Plan:
    """A block ready to adopt: the engine at its end, a snapshot at its first frame k, its frames."""

    engine: Engine
    base: Engine
    frames: list[Frame]
    k: int


@dataclasses.dataclass
class _Ahead:
    """In the background: the block after the pending one, computed in a thread of its own from frame
    k against the walk of `epoch`; `outcome` a `_Plan` or why not, once `done`."""

    k: int
    epoch: int
    done: threading.Event = dataclasses.field(default_factory=threading.Event)
    outcome: object = None


@dataclasses.dataclass
class _Job:
    """A command prepared in the background for frame k, against the walk of `epoch`."""

    arrival: Arrival
    k: int
    epoch: int
    tries: int
    done: threading.Event = dataclasses.field(default_factory=threading.Event)
    outcome: object = None
    cost_s: float = 0.0
    finale: bool = False          # the controlled stop's frames, all of them, rather than a command's block


class Performer:
    """Frames of `engine` steered by `inbox` (see the module doc). `check` judges each block (None:
    only the engine's own refusals and finite angles; `driven` (n,) bool the joints a servo drives,
    default all); `recorder` gets the commands that took effect; `frames`: how many to yield (None:
    until stopped); `stop_when()`, polled before each frame, asks for the controlled stop;
    `background`: commands prepared in a thread of their own, for a frame `lead_margin` × what
    preparations take ahead, a late one waited for (`late_waits`) or prepared again further ahead;
    `say` prints a refusal's line. `applied` and `refused` count commands."""

    def __init__(self, engine: Engine, inbox: Inbox, check: Check | None = None, *,
                 recorder: Any = None, frames: int | None = None, driven: np.ndarray | None = None,
                 stop_when: Callable[[], bool] | None = None, background: bool = False,
                 lead_margin: float = LEAD_MARGIN, late_waits: bool = False, say: Callable[[str], None] = _say):
        self.inbox, self.check, self.recorder, self.say = inbox, check, recorder, say
        self.background, self.lead_margin, self.late_waits = background, lead_margin, late_waits
        self._waiting: collections.deque[Arrival] = collections.deque(maxlen=MAX_WAITING)
        self._job: _Job | None = None
        self._epoch = 0                # counts the changes of the walk a background job must start from
        self._cost_s = FIRST_COST_S    # what a command's preparation takes, lately (s)
        self.stop_when = stop_when
        self.finale: int | None = None  # the controlled stop's first frame, once under way
        self._asked: tuple[str, float] | None = None  # the controlled stop asked (source, perf_counter)
        self._finale_whole = False      # the controlled stop's frames were prepared whole (background)
        self._finale_cost_s = FINALE_COST_S
        self._ahead: _Ahead | None = None  # in the background: the next block, being computed
        self.limit = frames
        self.driven = np.ones(engine.figure.n_joints, bool) if driven is None else np.asarray(driven, bool)
        self.applied = 0
        self.refused = 0
        self.sent = 0                          # frames handed out
        self._last_q: np.ndarray | None = None
        self._engine = engine                  # at the end of the pending block
        self._base: Engine | None = None       # at the pending block's first frame
        self._next_base: Engine | None = None  # a snapshot of _engine, taken a frame early
        self._pending: list[Frame] = []
        self._k0 = engine.index                # the pending block's first frame
        self._pos = 0                          # the next frame's place in the pending block
        self._ended = False

    @property
    def engine(self) -> Engine:
        """The engine at the end of the pending block (read it, never change it: commands go through
        the inbox)."""
        return self._engine

    @property
    def next_index(self) -> int:
        """The index of the next frame handed out."""
        return self._k0 + self._pos

    def __iter__(self) -> Iterator[Frame]:
        return self

    def __next__(self) -> Frame:
        if self._ended or (self.limit is not None and self.sent >= self.limit):
            self._end()
        for arrival in self.inbox.take():
            if self.background and arrival.command.kind != "estop":
                self._queue(arrival)
            else:
                self.command(arrival.command, arrival.source)
        if self.background:
            self._service()
        if self.finale is None and self._asked is None and self.stop_when is not None and self.stop_when():
            self.finish("signal")
        if self._pos >= len(self._pending) and not (self._finale_block() if self.finale is not None
                                                    else self._next_block()):
            self._end()
        frame = self._pending[self._pos]
        self._pos += 1
        here = (self._epoch, self._k0 + len(self._pending))
        if self._ahead is not None and (self._ahead.epoch, self._ahead.k) != here:
            self._ahead = None                        # the walk changed (a command): computed again
        if self.background and self.finale is None and self._ahead is None:
            self._compute_ahead(frame)
        elif self._next_base is None and self._pos < len(self._pending):
            self._engine.compute_ahead()              # for the next block, in a frame of its own, and
            self._next_base = snapshot(self._engine)  # its snapshot holding it
        self.sent += 1
        self._last_q = frame.q
        return frame

    def _end(self) -> NoReturn:
        """No more frames: the commands still waiting for the background are refused, saying so."""
        self._ended = True
        waiting = ([self._job.arrival] if self._job is not None else []) + list(self._waiting)
        self._job = None
        self._waiting.clear()
        for a in waiting:
            self._refuse(a.command, a.source, self.next_index, "the frames ended first")
        raise StopIteration

    # -- commands -----------------------------------------------------------------------------
    def command(self, command: Command, source: str) -> bool:
        """Try `command` before the next frame; whether it took effect (a refusal prints its line)."""
        if command.kind == "estop":
            raise EStop(source)
        k = self.next_index
        why = ("a controlled stop is under way" if self.finale is not None or self._asked is not None
               else self._try(self._at(k), k, command))
        if why is not None:
            self._refuse(command, source, k, why)
            return False
        self._epoch += 1
        self._record(k, source, command)
        return True

    def _refuse(self, command: Command, source: str, k: int, why: object) -> None:
        self.refused += 1
        self.say(f"refused {command} ({source}) before frame {k}: {why}")

    # -- in the background --------------------------------------------------------------------
    def _queue(self, arrival: Arrival) -> None:
        """Wait for the background: a newer speed, turn, period or look replaces one still waiting."""
        if self.finale is not None or self._asked is not None:
            self._refuse(arrival.command, arrival.source, self.next_index, "a controlled stop is under way")
            return
        if self._waiting and self._waiting[-1].command.kind == arrival.command.kind in SUPERSEDED:
            self._waiting.pop()
        self._waiting.append(arrival)

    def _service(self) -> None:
        """Before a frame: adopt the job prepared for it, retry one that came too late or against a walk
        changed since, start the next."""
        job, k = self._job, self.next_index
        if self._asked is not None and self.finale is None:
            self._service_finale()
            return
        if job is not None and self.late_waits and job.k == k:
            job.done.wait(LATE_WAIT_S)
        if job is not None and job.done.is_set() and job.k <= k:
            self._job = None
            self._cost_s = max(job.cost_s, 0.5 * (self._cost_s + job.cost_s))
            if job.k < k or job.epoch != self._epoch:  # late, or the walk changed: again, further ahead
                if job.tries >= MAX_TRIES:
                    self._refuse(job.arrival.command, job.arrival.source, k,
                                 f"not prepared in time ({MAX_TRIES} tries, {job.cost_s * 1e3:.0f} ms each)")
                else:
                    self._cost_s *= 2 if job.k < k else 1
                    self._submit(job.arrival, job.tries + 1)
            elif isinstance(job.outcome, _Plan):
                self._adopt(job.outcome)
                self._epoch += 1
                self._record(k, job.arrival.source, job.arrival.command)
            else:
                self._refuse(job.arrival.command, job.arrival.source, k, job.outcome)
        if self._job is None and self._waiting and self._base is not None and self.finale is None:
            self._submit(self._waiting.popleft(), 1)

    def _service_finale(self) -> None:
        """The controlled stop asked in the background: a command job under way is refused when done;
        the finale's job adopted before its frame, or tried again further ahead; past FINALE_PREPARE_S
        without it, the standing stop at once (in this thread: it is quick)."""
        assert self._asked is not None
        source, asked_at = self._asked
        job, k = self._job, self.next_index
        if job is not None and job.done.is_set() and (not job.finale or job.k <= k):
            self._job = None
            self._cost_s = max(job.cost_s, 0.5 * (self._cost_s + job.cost_s))
            if not job.finale:
                self._refuse(job.arrival.command, job.arrival.source, k, "a controlled stop is under way")
            elif job.k == k and job.epoch == self._epoch and isinstance(job.outcome, _Plan):
                self._adopt(job.outcome)
                self.finale, self._finale_whole = k, True
                self._record(k, source, job.arrival.command)
                self.say(f"controlled stop from frame {k}: "
                         f"{'at rest' if job.arrival.command.kind == 'posture' else 'settled'} after "
                         f"{len(job.outcome.frames) / self._engine.rate_hz:.2f} s, then the frames end")
                return
            elif not isinstance(job.outcome, _Plan) and job.k >= k:
                self.say(f"the rest posture cannot be reached: {job.outcome}; the standing stop instead")
                self._finish_now(source, Command.make("stop"))
                return
        if time.perf_counter() - asked_at > FINALE_PREPARE_S:
            self.say(f"the controlled stop was not prepared within {FINALE_PREPARE_S:g} s: the standing stop instead")
            self._job = None
            self._finish_now(source, Command.make("stop"))
        elif self._job is None and self._base is not None:
            late = job is not None and job.finale
            self._finale_cost_s = 2 * self._finale_cost_s if late else max(self._finale_cost_s, self._cost_s)
            self._submit(Arrival(rest_command(self._engine), source, asked_at), 1, finale=True)

    def _submit(self, arrival: Arrival, tries: int, finale: bool = False) -> None:
        """Prepare `arrival` in a thread of its own for a frame far enough ahead for what it takes."""
        assert self._base is not None
        cost_s = self._finale_cost_s if finale else self._cost_s
        lead = 1 + math.ceil((LEAD_MARGIN if finale else self.lead_margin) * cost_s * self._engine.rate_hz)
        job = _Job(arrival, self.next_index + lead, self._epoch, tries, finale=finale)
        self._job = job
        args = (job, self._base, self._k0, self._left(job.k))
        threading.Thread(target=self._prepare_job, args=args, name="poda-command", daemon=True).start()

    def _prepare_job(self, job: _Job, base: Engine, k0: int, left: int | None) -> None:
        """The background's thread: `_prepare` the job's command at its frame, from `base` (frame k0)."""
        t0 = time.perf_counter()
        try:
            at, q_before = snapshot(base), None
            for _ in range(job.k - k0):
                q_before = at.step().q
            job.outcome = (self._prepare_finale(at, job.k, job.arrival.command, q_before) if job.finale
                           else self._prepare(at, job.k, job.arrival.command, None, q_before, left))
        except Exception as e:  # noqa: BLE001 - a bug refuses the command; it must not end the stream
            job.outcome = f"could not be prepared: {e!r}"
        job.cost_s = time.perf_counter() - t0
        job.done.set()

    def finish(self, source: str) -> None:
        """The controlled stop, from the next frame: `engine.rest()` (the body brakes, every foot plants
        at its reference, then the figure's rest posture, or the standing stop when it has none),
        block by block (each checked) until it is reached, then the frames end (the stream's end:
        torque off). Commands after it are refused. When a block of it cannot be made (refused, fails
        its check, not over within MAX_FINALE_S) the frames end there, saying why."""
        if self.finale is not None or self._asked is not None:
            return
        if self.background and self._base is not None:
            self._asked = (source, time.perf_counter())
            while self._waiting:
                a = self._waiting.popleft()
                self._refuse(a.command, a.source, self.next_index, "a controlled stop is under way")
            self._service_finale()
            return
        self._finish_now(source, rest_command(self._engine))

    def learn_finale_cost(self) -> None:
        """Prepare the controlled stop once from the engine's present frame (the frames discarded) to learn
        what it takes on this machine: the background then prepares it for a frame that far ahead
        (a loaded machine takes three times the quiet one's 0.5 s)."""
        t0 = time.perf_counter()
        at = snapshot(self._engine)
        self._prepare_finale(at, at.index, rest_command(at), None)
        self._finale_cost_s = max(FINALE_COST_S, time.perf_counter() - t0)

    def _finish_now(self, source: str, command: Command) -> None:
        """The controlled stop by `command` (the rest posture or the standing stop) from the next frame,
        its blocks computed as they are needed."""
        k = self.next_index
        at = self._at(k)
        self._epoch += 1
        try:
            bound = at.rest_time_bound_s() if command.kind == "posture" else at.stop_time_bound_s()
            apply(at, command)
        except PodaError as e:
            self.say(f"the controlled stop cannot be made: {e}; the frames end before frame {k}")
            self.finale, self._pending, self._pos = k, [], 0
            return
        self._engine, self._base, self._next_base, self._pending, self._k0, self._pos = at, None, None, [], k, 0
        self.finale = k
        self._record(k, source, command)
        self.say(f"controlled stop from frame {k}: {'at rest' if command.kind == 'posture' else 'settled'} "
                 f"within {bound:.2f} s, then the frames end")

    def _finale_block(self) -> bool:
        """The controlled stop's next block, checked; False when it is over (settled) or cannot go on."""
        at, k = self._engine, self.next_index
        if self.finale is None or self._finale_whole or (at.posed if at.state().posture else at.settled):
            return False
        why: object | None = None
        if (k - self.finale) / at.rate_hz >= MAX_FINALE_S:
            why = f"not settled within {MAX_FINALE_S:g} s"
        else:
            try:
                frames = [at.step() for _ in range(at.block_frames)]
                why = self._judge(self._last_q, np.array([f.q for f in frames]), k, at.figure.joint_names)
            except PodaError as e:
                why = e
        if why is not None:
            self.say(f"the controlled stop cannot go on: {why}; the frames end before frame {k}")
            return False
        self._pending, self._k0, self._pos = frames, k, 0
        return True

    def _prepare_finale(self, at: Engine, k: int, command: Command, q_before: np.ndarray | None) -> _Plan | object:
        """The controlled stop's frames, whole, from frame k (in the background's thread): `command`
        applied to `at`, then blocks, each checked, until it is over (posed or settled); or why not."""
        try:
            apply(at, command)
            frames: list[Frame] = []
            while not (at.posed if command.kind == "posture" else at.settled):
                if len(frames) / at.rate_hz >= MAX_FINALE_S:
                    return f"not over within {MAX_FINALE_S:g} s"
                block = [at.step() for _ in range(at.block_frames)]
                q = np.array([f.q for f in block])
                why = self._judge(q_before, q, k + len(frames), at.figure.joint_names)
                if why is not None:
                    return why
                frames += block
                q_before = q[-1]
        except PodaError as e:
            return e
        return _Plan(at, at, frames, k)

    def _record(self, k: int, source: str, command: Command) -> None:
        self.applied += 1
        if self.recorder is not None:
            self.recorder.add_command(k, source, command.to_json())

    def _at(self, k: int) -> Engine:
        """A fresh engine at frame k, the next to hand out: the pending block's first frame's snapshot,
        stepped on (the frames it steps over are those already handed out)."""
        if self._base is None or self._pos == len(self._pending):
            return snapshot(self._engine)
        at = snapshot(self._base)
        for _ in range(k - self._k0):
            at.step()
        return at

    def _try(self, at: Engine, k: int, command: Command | None, base: Engine | None = None) -> object | None:
        """`_prepare` from the next frame k, adopted when it passes, else why (nothing changed)."""
        plan = self._prepare(at, k, command, base, self._last_q, self._left(k))
        if not isinstance(plan, _Plan):
            return plan
        self._adopt(plan)
        return None

    def _left(self, k: int) -> int | None:
        """How many frames are to be handed out from frame k on (None: no end)."""
        return None if self.limit is None else self.limit - self.sent - (k - self.next_index)

    def _prepare(self, at: Engine, k: int, command: Command | None, base: Engine | None,
                 q_before: np.ndarray | None, left: int | None) -> _Plan | object:
        """Apply `command` (None: none) to `at`, an engine at frame k that is the caller's to change
        (spent when refused), and compute the block after it, checked (after q_before, the frame
        before k), and for a command the probe past it: the `_Plan`, or why not. `base`: a snapshot of
        `at` already taken (with no command); `left`: frames still to hand out from k (None: no end).
        Reads nothing of the performer's that changes: the background's thread runs it too."""
        old_s = at.gait.period_s
        n = at.block_frames if left is None else max(1, min(at.block_frames, left))
        watch = None
        try:
            if command is not None:
                # the engine's walk-through of the change (Engine.command) is judged as it goes: the
                # block and the probe's span past it, as far as the old period tells (a new one is checked
                # below)
                watch = _Watch(self._judge, q_before, k, at.figure.joint_names, at.block_frames, left)
                span_s = (n + math.ceil(self._probe_s(old_s, old_s) * at.rate_hz)) / at.rate_hz
                if not apply(at, command, watch, span_s):
                    watch = None
                elif (why := watch.flush()) is not None:
                    return why
            if base is None or command is not None:
                at.compute_ahead()          # the snapshot holds the block: a command inside it steps there free
                base = snapshot(at)
            frames = [at.step() for _ in range(n)]
        except _Refused as e:
            return e.why
        except PodaError as e:
            return e
        q = np.array([f.q for f in frames])
        why = self._judge(q_before, q, k, at.figure.joint_names)
        needed = n + math.ceil(self._probe_s(at.gait.period_s, old_s) * at.rate_hz)
        if why is None and command is not None and (watch is None or watch.seen < min(needed, left or needed)):
            why = self._probe(at, frames[-1], k + n, None if left is None else left - n, old_s)
        return why if why is not None else _Plan(at, base, frames, k)

    def _adopt(self, plan: _Plan) -> None:
        self._engine, self._base, self._next_base, self._pending = plan.engine, plan.base, None, plan.frames
        self._k0, self._pos = plan.k, 0

    def _judge(self, q_before: np.ndarray | None, q: np.ndarray, k: int, names: list[str]) -> object | None:
        """Why frames k … of q (T, n), after q_before (n,) (None: the first), may not be sent, or None."""
        bad = ~np.isfinite(q[:, self.driven])
        if bad.any():
            j, i = np.argwhere(bad)[0]
            return f"joint {names[int(np.flatnonzero(self.driven)[i])]} is not finite at frame {k + int(j)}"
        return self.check(q_before, q, k) if self.check is not None else None

    @staticmethod
    def _probe_s(new_s: float, old_s: float) -> float:
        """How long past its block a command is checked (s): PROBE_PERIODS of its period new_s and one
        of the period before it, old_s."""
        return PROBE_PERIODS * new_s + old_s

    def _probe(self, at: Engine, last: Frame, k: int, left: int | None, old_s: float) -> object | None:
        """A command's effect outlasts a block (a new gait or period reaches each leg at its next
        mid-stance, up to an old period later): check PROBE_PERIODS new periods and the old one (old_s,
        s) past the block `at` ends at (frame k, after
        `last`; `left` frames still to come, None: no end) on a copy, keeping none of it."""
        n = int(np.ceil(self._probe_s(at.gait.period_s, old_s) * at.rate_hz))
        if left is not None:
            n = min(n, left)
        probe, q_before = snapshot(at), last.q
        while n > 0:
            try:
                q = np.array([probe.step().q for _ in range(min(n, probe.block_frames))])
            except PodaError as e:
                return e
            why = self._judge(q_before, q, k, probe.figure.joint_names)
            if why is not None:
                return why
            q_before, k, n = q[-1], k + len(q), n - len(q)
        return None

    def _compute_ahead(self, frame: Frame) -> None:
        """In the background: start computing the block after the pending one (the walk's, no command)
        in a thread of its own, so that no block's computation holds the clock thread (a walk-through, a
        posture move's chunk)."""
        k = self._k0 + len(self._pending)
        ahead = self._ahead = _Ahead(k, self._epoch)
        engine, q_last, left = snapshot(self._engine), self._pending[-1].q, self._left(k)

        def work() -> None:
            try:
                ahead.outcome = self._prepare(engine, k, None, None, q_last, left)
            except Exception as e:  # noqa: BLE001 - a bug: the block is computed again in the clock thread
                ahead.outcome = e
            ahead.done.set()
        threading.Thread(target=work, name="poda-block", daemon=True).start()

    def _take_ahead(self, k: int) -> bool:
        """The block computed ahead for frame k, adopted when it is for this walk and passed its checks."""
        ahead, self._ahead = self._ahead, None
        if ahead is None or ahead.k != k or ahead.epoch != self._epoch:
            return False
        if not ahead.done.wait(AHEAD_WAIT_S):
            return False          # not ready: computed here (the stream's signal checks go on after it)
        if isinstance(ahead.outcome, _Plan):
            self._adopt(ahead.outcome)
            return True
        return False

    def _next_block(self) -> bool:
        """Compute and check the block after the pending one (or take the one computed ahead); when
        the walk fails the check, a controlled stop from that block's first frame in its place;
        whether there are frames."""
        k = self.next_index
        if self._take_ahead(k):
            return True
        if self._next_base is None:
            self._engine.compute_ahead()          # the snapshot holds the block (a command inside it steps there free)
        base = self._next_base if self._next_base is not None else snapshot(self._engine)
        why = self._try(self._engine, k, None, base)
        if why is None:
            return True
        self.say(f"the walk cannot go on at frame {k}: {why}; stopping")
        stop = Command.make("stop")
        failed = self._try(snapshot(base), k, stop)
        self._epoch += 1
        if failed is None:
            self._record(k, "performer", stop)
            return True
        self._engine = base
        self.say(f"the stop cannot be made either: {failed}; the frames end before frame {k}")
        return False
