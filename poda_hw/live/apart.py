"""The live frame source in a process of its own (poda_hw.live.ahead says why): a `Performer` run in a
forked child, iterated from the parent as it would be in-process.

    with Apart(performer, stop_when=lambda: signals.requested is not None) as frames:
        for frame in frames: ...

Each `next()` hands the child the inbox's arrivals (an e-stop is raised at once, here) and whether the
controlled stop is asked, and takes a frame the child computed meanwhile: the child is AHEAD_S of
frames ahead (by default; `ahead_s`), so a stall of the child (a command's or the controlled stop's
preparation holding its GIL) up to that long costs the stream no slot, and a command reaches the
performer that much later than in-process (one frame ahead tripped the 100 ms bus watchdog in most
controlled stops by hand). Where no servo follows (no rig: no bus, no watchdog) a stall costs only a
display frame, and the caller asks for the least (`ahead_s=0`: two frames requested).
The child's say lines, the commands it recorded and its counters come back with each frame. Nothing
grows with the run.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection

from ..bridge.scheduling import realtime
from ..bridge.stream import SWITCH_INTERVAL_S
from ..locomotion.engine import EngineState, Frame
from ..locomotion.outlook import Outlook
from .ahead import crossing, end, fork, receive
from .inbox import Arrival
from .performer import EStop, Performer

#: how far ahead (s of frames) the child computes for a rig: requests outstanding, at least 2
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


def _perform(performer: Performer, conn: Connection, priority: int) -> None:
    """The child's loop: per request (arrivals, the controlled stop asked), the next frame; under
    SCHED_FIFO at `priority` (> 0, where permitted; its threads inherit it)."""
    realtime(priority)
    told = _Told()
    recorder = performer.recorder
    performer.inbox, performer.say = told, told.say      # type: ignore[assignment]
    performer.recorder = told if recorder is not None else None
    asked = [False]
    performer.stop_when = lambda: asked[0]
    sys.setswitchinterval(SWITCH_INTERVAL_S)   # the loop answering the parent waits at most this for the GIL
    if performer.background:
        performer.learn_finale_cost()     # before the first frame: the stream is not started yet
    while True:
        arrivals, asked[0] = conn.recv()
        told.arrivals.extend(arrivals)
        try:
            frame: Frame = next(performer)
        except StopIteration:
            reply: tuple = ("end", None)
        except BaseException as e:  # noqa: BLE001 - an e-stop, or a bug: raised in the parent
            reply = ("error", crossing(e))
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
    process would be); `ahead_s`: how far ahead the child computes (s of frames, at least two frames).
    `applied`, `refused`, `state()` and `outlook()` (the engine's, at the end of the block computed
    ahead) as the child last said. Use it in a `with` (or call `close()`): the child ends there."""

    def __init__(self, performer: Performer, stop_when: Callable[[], bool] | None = None,
                 interrupted: Callable[[], bool] = lambda: False, priority: int = 0, ahead_s: float = AHEAD_S):
        self.inbox, self.recorder, self.say = performer.inbox, performer.recorder, performer.say
        self.stop_when, self.interrupted = stop_when, interrupted
        self.applied, self.refused = performer.applied, performer.refused
        self._state = performer.engine.state()
        self._outlook = performer.engine.outlook()
        self._process, self._conn = fork(lambda conn: _perform(performer, conn, priority))
        self._asked = False
        self._depth = max(2, math.ceil(ahead_s * performer.engine.rate_hz))
        self._outstanding = 0
        self._ended = False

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

    def __iter__(self) -> Iterator[Frame]:
        return self

    def _request(self) -> None:
        """Hand the child the arrivals (an e-stop raised here) and ask for its next frame."""
        arrivals = self.inbox.take()
        for a in arrivals:
            if a.command.kind == "estop":
                raise EStop(a.source)
        self._asked = self._asked or (self.stop_when is not None and self.stop_when())
        self._conn.send((arrivals, self._asked))
        self._outstanding += 1

    def __next__(self) -> Frame:
        if self._ended:
            raise StopIteration
        while self._outstanding < self._depth:
            self._request()
        reply = receive(self._process, self._conn, self.interrupted)
        if reply is None:
            self._ended = True
            raise StopIteration
        self._outstanding -= 1
        kind, value, events, self._state, self._outlook, self.applied, self.refused = reply
        for event in events:
            if event[0] == "say":
                self.say(event[1])
            elif self.recorder is not None:
                self.recorder.add_command(*event[1:])
        if kind != "frame":
            self._ended = True
            if kind == "error":
                raise value
            raise StopIteration
        self._request()              # a frame more, computed while this one is sent
        return value
