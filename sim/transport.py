"""Transports for the emulated bus: a pseudo-terminal the unmodified SDKs open, and an in-process port.

Both carry bytes between a host and `SerialDevice.exchange`, which returns each status packet with the
time it is due on the wire. `PtyServer` serves a `/dev/pts/N` from a thread (the emulator keeps its own
slave fd open so the master never reads EIO while the host reopens the tty on `setBaudRate`).
`InProcessSerial` is a pyserial-like object for fast tests; `sdk_port(bus, sdk)` wraps it in an SDK's
own, unmodified `PortHandler` (only `setupPort` is replaced: the transport is mocked, not the logic).
Each `Link` tells the bus the host's baud with every chunk it receives (`tty_baud` of the pty slave, or
the in-process port's `baudrate`): a servo hears only a host at its own baud.
"""

from __future__ import annotations

import errno
import fcntl
import heapq
import itertools
import os
import select
import struct
import termios
import threading
import time
import tty
from collections.abc import Callable
from typing import TYPE_CHECKING

try:
    from serial import SerialException
except ImportError:  # pyserial comes with the SDK extras; the emulator itself does not need it
    class SerialException(OSError):
        pass

if TYPE_CHECKING:
    from .device import SerialDevice

_STALE_S = 0.05  # a partial packet older than this is discarded (the servos' inter-byte timeout)
#: a status is written to the pty this long before its wire time: the hop through the kernel's tty
#: layer to the host's read takes about as long (~15-20 µs; a pty round trip measures ~35 µs)
PTY_LEAD_S = 20e-6


#: termios speed constant (B57600, ...) → bits per second
_SPEEDS = {getattr(termios, n): int(n[1:]) for n in dir(termios) if n[:1] == "B" and n[1:].isdigit()}
_BOTHER = 0o010000  # Linux: the speed is in termios2's c_ispeed (pyserial's custom bauds, e.g. 4.5 Mbps)
_TCGETS2 = 0x802C542A  # Linux ioctl: struct termios2 (44 bytes; c_ispeed at byte 36)


def tty_baud(fd: int) -> int | None:
    """The input speed (bits/s) the tty behind `fd` is set to, as the host last set it (pyserial's
    setBaudRate sets the slave's termios, which the pty's two sides share); None where unreadable."""
    try:
        attrs = termios.tcgetattr(fd)
        if attrs[2] & termios.CBAUD == _BOTHER:
            return struct.unpack_from("I", fcntl.ioctl(fd, _TCGETS2, bytes(44)), 36)[0]
    except (termios.error, OSError):
        return None
    return _SPEEDS.get(attrs[4])


class Link:
    """One host connection: its receive buffer and its schedule of replies (wall-clock due times).
    `baud()` is the host's baud at the moment bytes arrive (None: unknown, every servo hears them)."""

    def __init__(self, bus: SerialDevice, baud: Callable[[], int | None] = lambda: None):
        self.bus = bus
        self.baud = baud
        self.buffer = bytearray()
        self._last_rx = 0.0
        self._pending: list[tuple[float, int, bytes]] = []  # (due, order, bytes) heap
        self._order = itertools.count()

    def receive(self, data: bytes) -> None:
        now = time.monotonic()
        if self.buffer and now - self._last_rx > _STALE_S:
            self.buffer.clear()
        self._last_rx = now
        self.buffer += data
        for delay_s, reply in self.bus.exchange(self.buffer, data, now, host_baud=self.baud()):
            heapq.heappush(self._pending, (now + delay_s, next(self._order), reply))

    def due(self, now: float | None = None) -> bytes:
        """Every reply whose time has come, in order."""
        now = time.monotonic() if now is None else now
        out = bytearray()
        while self._pending and self._pending[0][0] <= now:
            out += heapq.heappop(self._pending)[2]
        return bytes(out)

    def next_due(self) -> float | None:
        return self._pending[0][0] if self._pending else None


class InProcessSerial:
    """A pyserial-like port wired straight to the bus (no thread, no fd); `wait_readable` stands in
    for select() on a real port's fd."""

    def __init__(self, bus: SerialDevice, baudrate: int = 1_000_000, port: str = "emulated"):
        self._bus = bus
        self._link = Link(bus, lambda: self.baudrate)
        self._rx = bytearray()
        self.baudrate = baudrate
        self.port = self.name = port
        self.timeout = 0
        self.is_open = True

    def _check(self, termios_call: bool = False) -> None:
        """Fail as pyserial does on an unplugged adapter: termios calls raise termios.error(EIO),
        reads and writes SerialException."""
        if not self.is_open:
            raise SerialException("Attempting to use a port that is not open")
        if self._bus.vanished:
            if termios_call:
                # as pyserial on an unplugged USB adapter (pyserial#417): not an OSError subclass
                raise termios.error(errno.EIO, "Input/output error (emulated port vanished)")
            raise SerialException(f"read/write failed: [Errno {errno.EIO}] Input/output error (emulated port vanished)")

    def _collect(self) -> None:
        self._rx += self._link.due()

    def write(self, data) -> int:
        self._check()
        data = bytes(data)
        self._link.receive(data)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        self._check()
        self._collect()
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    @property
    def in_waiting(self) -> int:
        self._check()
        self._collect()
        return len(self._rx)

    def wait_readable(self, timeout_s: float) -> bool:
        """Sleep until the next reply is due or `timeout_s` has passed, as select() waits on a real
        port; True when there are bytes to read."""
        self._check()
        self._collect()
        if not self._rx:
            now = time.monotonic()
            due = self._link.next_due()
            wake = now + timeout_s if due is None else min(due, now + timeout_s)
            if wake > now:
                time.sleep(wake - now)
            self._collect()
        return bool(self._rx)

    def reset_input_buffer(self) -> None:
        self._check(termios_call=True)
        self._collect()
        self._rx.clear()

    def reset_output_buffer(self) -> None:
        self._check(termios_call=True)

    def flush(self) -> None:
        self._check(termios_call=True)

    def close(self) -> None:
        self.is_open = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def sdk_port(bus: SerialDevice, sdk, name: str = "emulated"):
    """`sdk.PortHandler` (dynamixel_sdk or scservo_sdk, unmodified) whose serial port is `bus.serial()`."""

    class EmulatedPortHandler(sdk.PortHandler):
        def setupPort(self, cflag_baud):
            if self.is_open:
                self.closePort()
            self.ser = bus.serial(self.baudrate)
            self.is_open = True
            self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
            return True

    return EmulatedPortHandler(name)


def _fine_timers(priority: int = 0) -> None:
    """Ask Linux for 1 µs timer slack on this thread (default 50 µs), so a reply is written at its
    wire time rather than up to 50 µs after it, and with `priority` > 0 for real-time scheduling
    (SCHED_FIFO) so that other processes' load does not delay it, as it would not delay servos on a
    wire. Quietly neither where not available or not permitted."""
    try:
        import ctypes
        ctypes.CDLL(None).prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, ns
    except (OSError, AttributeError):
        pass
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: this thread
        except (OSError, AttributeError):
            pass


class PtyServer:
    """Serve the bus on a pseudo-terminal from a daemon thread; `path` is the slave the host opens.

    Each status is written when it is due (`Link`: its last byte's time on the wire): the thread waits
    in select() for the next request or the next due time, whichever comes first. `priority` > 0 runs
    the thread under SCHED_FIFO at that priority where permitted (`_fine_timers`)."""

    def __init__(self, bus: SerialDevice, priority: int = 0):
        self._bus = bus
        self._priority = int(priority)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._link = Link(bus, lambda: tty_baud(self._slave) if self._slave is not None else None)
        self._wake_r, self._wake_w = os.pipe()
        self._stop = False
        self._thread = threading.Thread(target=self._serve, name=f"emulated-bus {self.path}", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        _fine_timers(self._priority)
        self._bus.looked()
        pending = bytearray()  # due bytes the pty did not take yet (a partial write)
        while not self._stop:
            if self._bus.vanished:  # close the port mid-stream: the host's next read fails with EIO
                os.close(self._master)
                os.close(self._slave)
                self._master = self._slave = None
                return
            due = self._link.next_due()
            timeout = 0.01 if due is None else max(0.0, min(0.01, due - PTY_LEAD_S - time.monotonic()))
            if pending:
                timeout = min(timeout, 0.0005)
            ready, _, _ = select.select([self._master, self._wake_r], [], [], timeout)
            self._bus.looked()
            if self._master in ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    data = b""
                if data:
                    self._link.receive(data)
            pending += self._link.due(time.monotonic() + PTY_LEAD_S)
            if pending:
                try:
                    del pending[:os.write(self._master, pending)]
                except BlockingIOError:  # the host never reads: its buffer is full, the reply is lost
                    self._bus.count("overflow")
                    pending.clear()

    def close(self) -> None:
        """Stop the thread, then close the pty and the wake-up pipe (idempotent)."""
        if self._wake_w is None:
            return
        self._stop = True
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = self._wake_r = self._wake_w = None
