"""Real-time scheduling of the stream's threads (Linux SCHED_FIFO, where permitted)."""

from __future__ import annotations

import os

#: what `realtime` hands back to `restore_scheduling`: the (policy, param) before it changed them
Scheduling = tuple[int, os.sched_param]


def realtime(priority: int) -> Scheduling | None:
    """Put the calling thread under SCHED_FIFO at `priority` (> 0; Linux, where permitted); returns the
    (policy, param) to hand to `restore_scheduling`, or None when nothing changed."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return None
    try:
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        return None
    return before


def restore_scheduling(before: Scheduling | None) -> None:
    if before is not None:
        os.sched_setscheduler(0, *before)
