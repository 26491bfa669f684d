"""Frames computed ahead in a thread of their own: a scripted run (a show, a performance re-run) whose
frames cost more than a slot now and then — a posture's move, ~3 ms a frame on servo_quadruped — must
not hold the stream's clock thread (and trip a bus watchdog) while it computes them.

    for frame in ahead(run_script(engine, script, frames), limit=64): ...

At most `limit` frames wait; the producer stops when the consumer does (the generator closed) and an
exception it meets is raised in the consumer, at the frame it happened.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

#: how long the producer waits for room at a time before it looks whether the consumer has gone (s)
_POLL_S = 0.05
_END = object()


def ahead(items: Iterable[T], limit: int = 64) -> Iterator[T]:
    """`items`, computed in a thread of their own at most `limit` ahead of the consumer."""
    box: queue.Queue = queue.Queue(maxsize=max(1, int(limit)))
    gone = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                while not gone.is_set():
                    try:
                        box.put((item, None), timeout=_POLL_S)
                        break
                    except queue.Full:
                        continue
                if gone.is_set():
                    return
            box.put((_END, None))
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, raised there
            box.put((_END, e))

    thread = threading.Thread(target=produce, name="poda-ahead", daemon=True)
    thread.start()
    try:
        while True:
            item, error = box.get()
            if item is _END:
                if error is not None:
                    raise error
                return
            yield item
    finally:
        gone.set()
