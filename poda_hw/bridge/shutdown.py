"""Signals during a stream: SIGINT, SIGTERM, SIGHUP and SIGQUIT, and the shield that keeps them out of
the shutdown.

`Signals()` is a context manager that installs one handler for all four (main thread only) and restores
the previous handlers on exit. Until the stream starts, the first signal raises `Interrupted`, which
unwinds opening, identifying, configuring or the pre-flight to the shutdown. Once the stream starts
(`deferred`, set by `Stream.run` and never cleared) a signal only sets `signum`: the stream polls it in
every wait (at least every 100 ms) and stops between frames, so the recording holds every frame sent.
With `Signals(requests=(SIGINT,))` (`poda drive`) the first SIGINT once the stream runs is a request
instead (`requested`): the frame source brings the puppet to a controlled stop and ends; a second
SIGINT, or SIGTERM, SIGHUP, SIGQUIT, stops the stream at once as above.

`shielded()` surrounds the shutdown (stopping the workers, torque off, saving the recording): inside it
a signal is recorded and never raised, so a second or third signal cannot cut the torque-off writes
short; when the block ends the recorded signals go to the handlers it replaced (a `Signals` notes them,
a default action takes effect then — after torque off).

Exit status: 128 + signal number — 129 SIGHUP, 130 SIGINT, 131 SIGQUIT, 143 SIGTERM.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

#: what `signal.signal` takes and gives back
Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


def exit_code(signum: int) -> int:
    return 128 + int(signum)


def signal_name(signum: int) -> str:
    return signal.Signals(signum).name


class Interrupted(BaseException):
    """A signal arrived before the stream started (BaseException: no `except Exception` swallows it)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal_name(signum))


class Signals:
    """`signum`: the first signal received that stops the stream (None: none yet); `received`: every
    one, in order; `requested`: with `requests` (e.g. (SIGINT,)), the first of those received once the
    stream runs — a request (a controlled stop, `poda drive`) the frame source acts on, not a stop: a
    second one, or any other signal, sets `signum`."""

    def __init__(self, requests: tuple[int, ...] = ()) -> None:
        self.signum: int | None = None
        self.requested: int | None = None
        self.requests = frozenset(int(s) for s in requests)
        self.received: list[int] = []
        self.deferred = False
        self._previous: dict[int, Handler] = {}

    def note(self, signum: int) -> bool:
        """Record `signum`; True if it is the first that stops the stream."""
        self.received.append(int(signum))
        if self.signum is not None:
            return False
        if self.deferred and self.requested is None and int(signum) in self.requests:
            self.requested = int(signum)
            return False
        self.signum = int(signum)
        return True

    @property
    def exit_signal(self) -> int | None:
        """The signal the exit status reports: the one that stopped the stream, else the request."""
        return self.signum if self.signum is not None else self.requested

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.note(signum) and not self.deferred:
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


def _deliver(handler: Handler, signum: int) -> None:
    """Hand a signal recorded under the shield to the handler the shield replaced."""
    owner = getattr(handler, "__self__", None)
    if isinstance(owner, Signals):
        owner.note(signum)
    elif handler == signal.SIG_DFL:
        signal.raise_signal(signum)
    elif callable(handler):
        handler(signum, None)


@contextmanager
def shielded() -> Iterator[list[int]]:
    """Signals in the block are recorded (the list yielded), never raised; see the module doc. Only the
    main thread runs Python signal handlers, so elsewhere nothing needs replacing."""
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return
    previous: dict[int, Handler] = {int(s): signal.signal(s, lambda signum, frame: got.append(signum))
                                    for s in SIGNALS}
    try:
        yield got
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        for signum in got:
            _deliver(previous[signum], signum)
