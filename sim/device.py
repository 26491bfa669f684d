"""What every emulated device on a serial line shares (the servo bus, the Maestro board): its clock, its
counters and captured traffic, its faults, the port vanishing, and its transports.

    dev.now()             # device time (s) since it was made: the wall clock until the first step(), less
                          # the time a pty's serving thread was held up (`looked`)
    dev.step(0.01)        # lock-step: from then on only step() advances time (`_advance()` catches up)
    dev.serial()          # an in-process pyserial-like port; dev.open_pty(): a /dev/pts/N from a thread
    dev.stats, dev.requests(), dev.replies()

A subclass gives `exchange(buffer, data, at, host_baud)` (sim/transport.py's `Link` calls it) and
`_advance()`, and sends each reply through `_outgoing()` (faults, counters, capture).
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import Counter, deque
from typing import Self

from .faults import Faults, FaultSpec
from .transport import InProcessSerial, PtyServer

#: a pty's serving thread looks at its wire at least every 10 ms; a gap longer than this means it was held up
#: (the machine's load, the GIL), and device time does not count the rest of the gap
BLIND_S = 0.03


class SerialDevice(ABC):
    """The host side of an emulated device; `baud` is its in-process port's default.

    Served on a pty, the device keeps a *witnessed* clock: time its serving thread could not run (it did not
    look at the wire for more than `BLIND_S`) is not device time. Hardware is never held up by the host's
    load; an emulator is, and without this a stall of its own thread reads as the host's silence: the bus
    watchdog trips on instructions that were sent on time and waited in the pty. Time the thread watched and
    heard nothing still counts, so a host that stops sending still trips it."""

    baud = 115_200

    def __init__(self, faults: str | FaultSpec | None, capture: int):
        self.lock = threading.RLock()
        self._t0 = time.monotonic()
        self._manual_t: float | None = None
        # (monotonic time a serving thread last looked at the wire or None, blind seconds so far): one tuple,
        # replaced whole, so a reader on another thread never sees one without the other
        self._watch: tuple[float | None, float] = (None, 0.0)
        self.stats: Counter = Counter()
        self.traffic: deque = deque(maxlen=capture)
        self.faults = Faults(faults)
        self._pty: list[PtyServer] = []
        self._vanished = False

    # ---- time --------------------------------------------------------------------------------------

    def now(self) -> float:
        """Device time in seconds since it was made (virtual once `step()` has been called): while a serving
        thread is held up it runs on for `BLIND_S` past its last look, then stands still (continuous and
        non-decreasing across the thread's next look)."""
        if self._manual_t is not None:
            return self._manual_t
        t = time.monotonic()
        looked, blind = self._watch
        if looked is not None:
            t = min(t, looked + BLIND_S)
        return t - blind - self._t0

    def looked(self, t: float | None = None) -> None:
        """A serving thread looks at its wire at monotonic time `t` (default: now); a gap since its last look
        longer than `BLIND_S` was time it could not watch, and its excess stops counting."""
        t = time.monotonic() if t is None else t
        looked, blind = self._watch
        if looked is not None and t - looked > BLIND_S:
            blind += t - looked - BLIND_S
        self._watch = (t if looked is None else max(t, looked), blind)

    def unwatched(self) -> None:
        """No thread serves the wire any more: device time follows the wall clock again (blind time kept)."""
        self._watch = (None, self._watch[1])

    def step(self, dt_s: float) -> None:
        """Advance device time by `dt_s` (lock-step; the wall clock no longer moves anything)."""
        with self.lock:
            if self._manual_t is None:
                self._manual_t = time.monotonic() - self._t0
            self._manual_t += float(dt_s)
            self._advance()

    @abstractmethod
    def _advance(self) -> None:
        """Bring the device's state (motion, timed faults) up to `now()`."""

    # ---- the wire ----------------------------------------------------------------------------------

    @abstractmethod
    def exchange(self, buffer: bytearray, data: bytes, at: float | None = None,
                 host_baud: int | None = None) -> list[tuple[float, bytes]]:
        """Consume what `buffer` holds of the host's bytes (`data` just came, at wall time `at`, from a
        host at `host_baud`); (delay s from `at`, bytes) of every reply, in wire order."""

    def count(self, key: str, n: int = 1) -> None:
        self.stats[key] += n

    @property
    def vanished(self) -> bool:
        if not self._vanished and self.faults.vanished(self.now()):
            self._vanished = True
            self.count("vanished")
        return self._vanished

    def vanish(self) -> None:
        """Close every port now, as if the adapter were unplugged."""
        self._vanished = True
        self.count("vanished")

    def _outgoing(self, data: bytes, source_id: int) -> tuple[bytes, float] | None:
        """A reply from `source_id` through the faults: (bytes, extra delay s), or None if dropped;
        counted and captured."""
        sent, extra, what = self.faults.on_reply(data, source_id)
        if what:
            self.count(what)
        if sent is None:
            return None
        self.traffic.append(("tx", sent))
        self.count("replies")
        self.count("tx_bytes", len(sent))
        return sent, extra

    def requests(self) -> list[bytes]:
        """Packets received, oldest first (up to `capture`)."""
        return [b for d, b in self.traffic if d == "rx"]

    def replies(self) -> list[bytes]:
        """Replies sent, oldest first (up to `capture`)."""
        return [b for d, b in self.traffic if d == "tx"]

    # ---- transports --------------------------------------------------------------------------------

    def serial(self, baudrate: int | None = None) -> InProcessSerial:
        """An in-process pyserial-like port on this device."""
        return InProcessSerial(self, baudrate or self.baud)

    def open_pty(self, priority: int = 0) -> str:
        """Serve the device on a new pseudo-terminal from a thread; returns its path ("/dev/pts/N").
        `priority` > 0: the thread runs real-time (SCHED_FIFO) where permitted, like hardware that
        other processes' load cannot hold up."""
        server = PtyServer(self, priority)
        self._pty.append(server)
        return server.path

    def close(self) -> None:
        """Stop every pty thread and close its fds (idempotent)."""
        for server in self._pty:
            server.close()
        self._pty.clear()
        self.unwatched()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
