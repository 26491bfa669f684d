"""Frames computed ahead in a process of their own, so that no computation shares the stream's
interpreter lock: a stream's clock and bus threads (and the emulated servos behind `--port emulated`)
must get the lock within a fraction of a slot, and a thread computing frames beside them (a show's
posture move, solved ahead in chunks of 64 frames since session 12; a live command walked through; the controlled stop's
frames) held them past the 100 ms bus watchdog now and then (measured: docs/live.md#computed-apart). A
forked child holds a copy of everything the parent had, so only its results cross the pipe.

    for frame in ahead(run_script(engine, script, frames), limit=64): ...

`items` are iterated in the child at most `limit` ahead of the consumer; an exception it meets is
raised in the consumer, at the item it happened; the child ends when the consumer does (the generator
closed, or the parent gone: its pipe ends). The child ignores SIGINT, SIGTERM and SIGHUP (a terminal's
Ctrl-C reaches the whole process group: the parent decides) and never runs the parent's exit handlers
(torque off is the parent's). poda_hw.live.apart runs the live frame source so.
"""

from __future__ import annotations

import collections
import gc
import multiprocessing
import pickle
import signal
import sys
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any, TypeVar

from ..errors import PodaError

T = TypeVar("T")

#: how long the parent waits for the child at a time before it looks whether the child is alive and the
#: run interrupted (s)
POLL_S = 0.05
#: frames computed ahead at most, by default: a scripted run's command (a posture's checks and move: 2-15 ms
#: of CPU alone since session 12, more on a loaded machine; a walk-through tens of ms) is absorbed by the
#: frames already made (~1 kB each)
LIMIT = 1000


def fork(target: Callable[[Connection], None]) -> tuple[BaseProcess, Connection]:
    """`target(conn)` in a forked child (daemonic: it dies with the parent); the parent's end of the pipe."""
    mine, theirs = multiprocessing.get_context("fork").Pipe()

    def child() -> None:
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN)
        mine.close()
        try:
            target(theirs)
        except (EOFError, BrokenPipeError, ConnectionResetError, KeyboardInterrupt):
            pass
        finally:
            sys.stdout.flush()
    process = multiprocessing.get_context("fork").Process(target=child, name="poda-frames", daemon=True)
    gc.freeze()            # the child's collections never walk the heap it was born with (nor copy its pages)
    try:
        process.start()
    finally:
        gc.unfreeze()
    theirs.close()
    return process, mine


def receive(process: BaseProcess, conn: Connection, interrupted: Callable[[], bool] = lambda: False) -> Any:
    """The child's next message; None when `interrupted()` turned true while waiting; PodaError when the
    child ended without one."""
    while not conn.poll(POLL_S):
        if interrupted():
            return None
        if not process.is_alive() and not conn.poll(0):
            raise PodaError(f"the frames' process ended (exit {process.exitcode}) without a frame")
    try:
        return conn.recv()
    except EOFError:
        raise PodaError(f"the frames' process ended (exit {process.exitcode}) without a frame") from None


def end(process: BaseProcess, conn: Connection) -> None:
    """Close the pipe (the child ends on it) and wait a moment for the child; kill it if it lingers."""
    conn.close()
    process.join(0.5)
    if process.is_alive():
        process.kill()
        process.join(0.5)


def crossing(e: BaseException) -> BaseException:
    """`e` as it can cross the pipe (an exception that does not pickle: a PodaError saying what it was)."""
    try:
        pickle.loads(pickle.dumps(e))
        return e
    except Exception:  # noqa: BLE001 - any pickling failure
        return PodaError(f"{type(e).__name__}: {e}")


def ahead(items: Iterable[T], limit: int = LIMIT) -> Iterator[T]:
    """`items`, computed in a child process (started now) at most `limit` ahead of the consumer (see the
    module doc). The consumer counts what it took in shared memory; the pipe only carries the items
    (two ways of it would deadlock when both ends' buffers fill)."""
    limit = max(1, int(limit))
    taken = multiprocessing.get_context("fork").RawValue("q", 0)

    def produce(conn: Connection) -> None:
        sent = 0
        try:
            for item in items:
                while sent - taken.value >= limit:
                    if conn.poll(POLL_S):
                        conn.recv()        # the consumer's end closed: EOFError ends the child
                conn.send(("item", item))
                sent += 1
            conn.send(("end", None))
        except (EOFError, BrokenPipeError, ConnectionResetError):
            raise
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, raised there
            conn.send(("end", crossing(e)))
        conn.recv()                        # until the consumer closes its end

    process, conn = fork(produce)
    return _consume(process, conn, taken)


def _consume(process: BaseProcess, conn: Connection, taken) -> Iterator:
    """The consumer's side: each time, everything the child sent so far is taken off the pipe (so its
    buffer never limits how far ahead the child gets), then the oldest is handed on."""
    got: collections.deque = collections.deque()
    try:
        while True:
            while not got or conn.poll(0):
                got.append(receive(process, conn))
            kind, value = got.popleft()
            if kind == "end":
                if value is not None:
                    raise value
                return
            taken.value += 1
            yield value
    finally:
        end(process, conn)
