"""What every live input shares: one reader thread waiting on its file descriptor (a tty, an evdev
device, a UDP socket) and on a wake-up pipe, so `close()` ends it at once; commands go to the inbox,
and what cannot become one is rejected there (counted) and logged, at most one log line a second.

    inp.start()          # the reader thread
    inp.help_lines()     # what the user can do, one line each, for the screen
    inp.close()          # idempotent, never raises; joins the thread and releases the descriptor
    with inp: ...        # start, then close on any exit

A subclass gives `fd`, `source`, and `_ready()` (the fd can be read), optionally `_timeout_s()` (how
long the thread may wait before `_tick()` is due, None: no tick) and `_release()` (undo what it set up,
called once from `close()`). An exception in the thread ends the input: it is logged and rejected
with its reason, and the input's `lost()` puts a `stop` — a puppet never walks on with its input gone.
"""

from __future__ import annotations

import abc
import logging
import os
import select
import threading
import time
from typing import Any

from ...errors import PodaError
from ..commands import Command
from ..inbox import Inbox

log = logging.getLogger("poda_hw.live.inputs")

#: rejections are logged at most this often (s); the inbox counts every one
LOG_INTERVAL_S = 1.0
#: how long close() waits for the reader thread (s): it wakes at once, so this is only a bound
JOIN_TIMEOUT_S = 2.0


class Input(abc.ABC):
    """A live input's reader thread (see the module docstring)."""

    source = "input"

    def __init__(self, inbox: Inbox, fd: int) -> None:
        self.inbox = inbox
        self.fd = fd
        self._wake_r, self._wake_w = os.pipe()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._close_lock = threading.Lock()
        self._logged_at_s = -LOG_INTERVAL_S
        self._unlogged = 0

    # -- the thread ----------------------------------------------------------------------------------

    def start(self) -> None:
        if self._closed:
            raise PodaError(f"{self.source} input: started after close")
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name=f"poda-{self.source}", daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        poll = select.poll()                         # (not select(): no limit on the descriptor's number)
        poll.register(self.fd, select.POLLIN)
        poll.register(self._wake_r, select.POLLIN)
        try:
            while True:
                timeout = self._timeout_s()
                events = dict(poll.poll(None if timeout is None else 1000.0 * timeout))
                if self._wake_r in events:
                    return
                if events.get(self.fd, 0) & select.POLLNVAL or (self.fd in events and not self._ready()):
                    self.lost(f"{self.source} input closed")
                    return
                self._tick(time.monotonic())
        except Exception as e:       # the thread must not die silently: say why, stop the puppet
            self.lost(f"{self.source} input failed: {type(e).__name__}: {e}")

    def lost(self, why: str) -> None:
        """The input is gone (`why`): rejected with its reason, logged, and a controlled stop put."""
        self.inbox.reject(self.source, why)
        log.warning("%s; the puppet is stopped", why)
        self.put(Command.make("stop"))

    @abc.abstractmethod
    def _ready(self) -> bool:
        """Read what the fd has; False at its end (the device or terminal is gone)."""

    def _timeout_s(self) -> float | None:
        return None

    def _tick(self, now_s: float) -> None:  # noqa: B027 (an input without timeouts needs none)
        """Called after every wake-up (data or timeout), with time.monotonic()."""

    def _release(self) -> None:  # noqa: B027 (an input may set nothing up)
        """Undo what the input set up (a tty mode, an open device, a socket)."""

    # -- commands ------------------------------------------------------------------------------------

    def put(self, command: Command) -> None:
        self.inbox.put(command, self.source)

    def make(self, kind: str, *args: Any) -> None:
        """Put the command `kind args`, or reject it (Command.make's one line) when it is not valid."""
        try:
            command = Command.make(kind, *args)
        except PodaError as e:
            self.reject(str(e))
            return
        self.put(command)

    def reject(self, why: str) -> None:
        """Count `why` in the inbox; log it unless a line was logged less than LOG_INTERVAL_S ago."""
        self.inbox.reject(self.source, why)
        now = time.monotonic()
        if now - self._logged_at_s < LOG_INTERVAL_S:
            self._unlogged += 1
            return
        more = f" ({self._unlogged} more since the last)" if self._unlogged else ""
        log.warning("%s input: rejected: %s%s", self.source, why, more)
        self._logged_at_s, self._unlogged = now, 0

    # -- the end -------------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the thread and release everything; idempotent, never raises."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        try:
            os.write(self._wake_w, b"x")
            if self._thread is not None and self._thread is not threading.current_thread():
                self._thread.join(JOIN_TIMEOUT_S)
        except Exception as e:
            log.warning("%s input: while closing: %s", self.source, e)
        try:
            self._release()
        except Exception as e:
            log.warning("%s input: while releasing: %s", self.source, e)
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    @abc.abstractmethod
    def help_lines(self) -> list[str]:
        """What the user can do with this input, one short line each."""

    def __enter__(self) -> Input:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
