"""The inbox: where every input leaves its commands for the frame loop, from any thread.

Inputs `put` valid commands and `reject` what they could not turn into one (a malformed OSC message,
an unmapped key): rejections are counted by source and the latest few kept with their reason, and
never reach the engine. The frame loop `take`s what arrived, in order, once per frame.

An `estop` does not wait for the frame loop: `on_estop(source)`, when set (by the stream running:
`Stream.estop`, torque off at once), is called by `put` in the putting thread before the command is
left for the loop (which ends the run on it as well).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from .commands import Command

#: the latest rejections kept (the counts cover all)
MAX_REJECTED = 100
#: the most commands waiting; past it the oldest are dropped (and counted): a flood cannot grow memory
MAX_WAITING = 1000


@dataclass(frozen=True)
class Arrival:
    """A command as it arrived: `command`, `source` ("osc", "keyboard", "gamepad", "show", "api"),
    `at_s` (time.perf_counter when it arrived)."""

    command: Command
    source: str
    at_s: float


class Inbox:
    """Commands from inputs to the frame loop (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._waiting: collections.deque[Arrival] = collections.deque()
        self.rejected: collections.deque[tuple[str, str]] = collections.deque(maxlen=MAX_REJECTED)
        self.rejected_counts: collections.Counter[str] = collections.Counter()
        self.dropped = 0
        self.received = 0
        #: called with the source of each `estop` put, in the putting thread (None: nothing is)
        self.on_estop: Callable[[str], object] | None = None

    def put(self, command: Command, source: str) -> None:
        on_estop = self.on_estop
        if command.kind == "estop" and on_estop is not None:
            on_estop(source)
        with self._lock:
            if len(self._waiting) >= MAX_WAITING:
                self._waiting.popleft()
                self.dropped += 1
            self._waiting.append(Arrival(command, source, time.perf_counter()))
            self.received += 1

    def reject(self, source: str, why: str) -> None:
        """Something from `source` that is not a valid command: counted and kept (the latest), never applied."""
        with self._lock:
            self.rejected_counts[source] += 1
            self.rejected.append((source, why))

    def take(self) -> list[Arrival]:
        """Everything that arrived since the last take, oldest first."""
        with self._lock:
            out = list(self._waiting)
            self._waiting.clear()
        return out
