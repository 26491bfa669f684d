"""The live frame source in a process of its own (poda_hw.live.ahead says why): a `Performer` run in a
forked child, iterated from the parent as it would be in-process.

    with Apart(performer, stop_when=lambda: signals.requested is not None) as frames:
        for frame in frames: ...

Each `next()` hands the child the inbox's arrivals (an e-stop is raised at once, here), whether the
controlled stop is asked and the first frame not yet sent, and takes a frame the child computed
meanwhile: the child is AHEAD_S of frames ahead, so a stall of the child (a command's or the
controlled stop's preparation holding its GIL) up to that long costs the stream no slot (one frame
ahead tripped the 100 ms bus watchdog in most controlled stops by hand).

A command (and the controlled stop) is prepared by the child's performer for a frame counted from
the first frame the parent has not sent (`Performer.unsent`), not from the child's, AHEAD_S further:
its frames replace those computed ahead from there. The child offers them (`Performer.offer`: the
frame k they start at, the frames); the parent, before its next frame, takes them when it has not
sent frame k yet — the frames it holds from k on are dropped — and answers; the child waits for the
answer and goes on from the command's frames, or, refused, from its own (prepared again further
ahead). Frames from the pipe are the child's in order: what came before the offer is the old walk's.
The child's say lines, the commands it recorded and its counters come back with the frames. Nothing
grows with the run.
"""

from __future__ import annotations

import collections
import math
import sys
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection

from ..bridge.scheduling import realtime
from ..bridge.stream import SWITCH_INTERVAL_S
from ..locomotion.engine import Engine, EngineState, Frame
from ..locomotion.outlook import Outlook
from .ahead import crossing, end, fork, receive
from .inbox import Arrival
from .performer import EStop, Performer

#: how far ahead (s of frames) the child computes: requests outstanding, at least 2
AHEAD_S = 0.2


class _Told:
    """The child's stand-in for the performer's inbox and recorder: the arrivals the parent handed over,
    the commands recorded and the lines said, kept until the next reply."""

    def __init__(self) -> None:
        self.arrivals: list[Arrival] = []
        self.events: list[tuple] = []

    def take(self) -> list[Arrival]:
        out, self.arrivals = self.arrivals, []
        return out

    def add_command(self, k: int, source: str, command_json: str) -> None:
        self.events.append(("command", k, source, command_json))

    def say(self, line: str) -> None:
        self.events.append(("say", line))


def _perform(performer: Performer, conn: Connection, priority: int, depth: int) -> None:
    """The child's loop: frames up to `depth` past the first the parent has not sent, each with the
    arrivals and the controlled stop the parent said before it; commands' frames offered (the module
    doc); under SCHED_FIFO at `priority` (> 0, where permitted; its threads inherit it)."""
    realtime(priority)
    told = _Told()
    recorder = performer.recorder
    performer.inbox, performer.say = told, told.say      # type: ignore[assignment]
    performer.recorder = told if recorder is not None else None
    asked = [False]
    performer.stop_when = lambda: asked[0]
    performer.unsent = performer.next_index

    def hear(message: tuple) -> None:
        _, arrivals, asked[0], unsent = message
        told.arrivals.extend(arrivals)
        performer.unsent = max(performer.unsent or 0, unsent)

    def offer(k: int, frames: list[Frame], engine: Engine) -> bool:
        conn.send(("offer", k, frames, engine.state(), engine.outlook()))
        while (message := conn.recv())[0] != "answer":
            hear(message)
        return bool(message[1])

    if performer.background:
        performer.offer = offer
    sys.setswitchinterval(SWITCH_INTERVAL_S)   # the loop answering the parent waits at most this for the GIL
    if performer.background:
        performer.learn_finale_cost()     # before the first frame: the stream is not started yet
    ended = False
    while True:
        while ended or conn.poll(0) or performer.next_index >= (performer.unsent or 0) + depth:
            hear(conn.recv())
        try:
            frame: Frame = next(performer)
        except StopIteration:
            reply: tuple = ("end", None)
            ended = True
        except BaseException as e:  # noqa: BLE001 - an e-stop, or a bug: raised in the parent
            reply = ("error", crossing(e))
            ended = True
        else:
            reply = ("frame", frame)
        events, told.events = told.events, []
        conn.send((*reply, events, performer.engine.state(), performer.engine.outlook(), performer.applied,
                   performer.refused))


class Apart:
    """`performer` run in a child process (see the module doc), iterated as it would be: frames, the
    commands recorded to its recorder and its lines said, here. `stop_when()` (polled before each frame)
    asks the controlled stop; `interrupted()` (polled while waiting for the child) ends the frames at once;
    `priority` > 0: the child and its threads under SCHED_FIFO at it (a stream's --realtime less one:
    below the stream's own threads, above the machine's other load, as a compute thread of the stream's
    process would be).
    `applied`, `refused`, `state()` and `outlook()` (the engine's, at the end of the block computed
    ahead) as the child last said. Use it in a `with` (or call `close()`): the child ends there."""

    def __init__(self, performer: Performer, stop_when: Callable[[], bool] | None = None,
                 interrupted: Callable[[], bool] = lambda: False, priority: int = 0):
        self.inbox, self.recorder, self.say = performer.inbox, performer.recorder, performer.say
        self.stop_when, self.interrupted = stop_when, interrupted
        self.applied, self.refused = performer.applied, performer.refused
        self._state = performer.engine.state()
        self._outlook = performer.engine.outlook()
        depth = max(2, math.ceil(AHEAD_S * performer.engine.rate_hz))
        self._process, self._conn = fork(lambda conn: _perform(performer, conn, priority, depth))
        self._asked = False
        self._next = performer.next_index     # the first frame not handed out yet
        #: what the child sent, in order: ("frame" | "end" | "error", the frame or exception, the
        #: engine's state and outlook, applied, refused)
        self._held: collections.deque[tuple] = collections.deque()
        self._ended = False
        #: frames the child sent that a command's frames replaced (dropped unsent)
        self.dropped = 0

    def __enter__(self) -> Apart:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """End the child (idempotent)."""
        if not self._conn.closed:
            end(self._process, self._conn)

    def state(self) -> EngineState:
        return self._state

    def outlook(self) -> Outlook:
        """The engine's plan around the block computed ahead (`locomotion.outlook`), as the child last said."""
        return self._outlook

    def newest(self) -> Frame | None:
        """The newest frame the child computed that is not handed out yet (None: none held): up to AHEAD_S
        ahead of the one being sent, so a view drawing it shows a command's effect that much sooner (a
        command's frames, once taken, replace those held from their first)."""
        return next((h[1] for h in reversed(self._held) if h[0] == "frame"), None)

    def __iter__(self) -> Iterator[Frame]:
        return self

    def _tell(self) -> None:
        """Hand the child the arrivals (an e-stop raised here), whether the controlled stop is asked and
        the first frame not sent yet (its frames reach that far ahead of it)."""
        arrivals = self.inbox.take()
        for a in arrivals:
            if a.command.kind == "estop":
                raise EStop(a.source)
        self._asked = self._asked or (self.stop_when is not None and self.stop_when())
        self._conn.send(("go", arrivals, self._asked, self._next))

    def _take(self, wait: bool) -> bool:
        """Take what the child sent (waiting for one message when `wait`): frames held in order (their
        say lines and commands passed on now), offers answered; False when interrupted meanwhile."""
        while wait or self._conn.poll(0):
            message = receive(self._process, self._conn, self.interrupted)
            if message is None:
                return False
            wait = False
            if message[0] == "offer":
                _, k, frames, state, outlook = message
                taken = k >= self._next
                if taken:              # the command's frames from k in place of the old walk's
                    kept = [h for h in self._held if h[0] == "frame" and h[1].index < k]
                    self.dropped += len(self._held) - len(kept)
                    self._held = collections.deque(kept + [("frame", f, state, outlook, None, None) for f in frames])
                self._conn.send(("answer", taken))
                continue
            kind, value, events, state, outlook, applied, refused = message
            for event in events:
                if event[0] == "say":
                    self.say(event[1])
                elif self.recorder is not None:
                    self.recorder.add_command(*event[1:])
            self._held.append((kind, value, state, outlook, applied, refused))
        return True

    def __next__(self) -> Frame:
        if self._ended:
            raise StopIteration
        self._tell()
        while not self._held:
            if not self._take(wait=True):
                self._ended = True
                raise StopIteration
        self._take(wait=False)
        kind, value, self._state, self._outlook, applied, refused = self._held.popleft()
        if applied is not None:
            self.applied, self.refused = applied, refused
        if kind != "frame":
            self._ended = True
            if kind == "error":
                raise value
            raise StopIteration
        self._next = value.index + 1
        return value
