"""SIGINT and SIGTERM during a stream: a flag the stream loop polls, an exception outside it.

`Signals()` is a context manager that installs handlers for SIGINT and SIGTERM (main thread only) and
restores the previous ones on exit. While `looping` is True (the stream's clock loop, which checks
`signum` every frame), a signal only sets `signum`: the loop then stops between frames, so the
recording holds every frame sent. Otherwise (opening the bus, pre-flight, shutting down) the handler
raises `Interrupted`, which unwinds to the `finally` that turns torque off.

Exit status: 128 + signal number — 130 for SIGINT, 143 for SIGTERM.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

#: what `signal.signal` takes and gives back
Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_code(signum: int) -> int:
    return 128 + int(signum)


class Interrupted(BaseException):
    """A signal arrived outside the stream loop (BaseException: no `except Exception` swallows it)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal.Signals(signum).name)


class Signals:
    def __init__(self) -> None:
        self.signum: int | None = None
        self.looping = False
        self._previous: dict[int, Handler] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        first = self.signum is None
        self.signum = self.signum or signum
        if not self.looping and first:
            raise Interrupted(signum)

    def __enter__(self) -> Signals:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous.clear()
