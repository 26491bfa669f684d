"""One bus's thread in the stream, and the typed messages it passes.

The clock thread hands a worker a `Job` (a frame's goal for this bus, and whether to read feedback and
health); the worker writes the goal, reads what was asked, retrying transient faults within the job's
budget, and leaves what it learnt in `results` as `WorkerResult`s: `Failed` (every failed transaction;
`final` when it failed for good), `Present`, `HealthRead`, `BusOk` (every transaction of the job
succeeded) or `Crashed` (the driver raised something other than a BusFault: the stream must stop).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import TypeVar

import numpy as np

from ..drivers.base import BusFault, Driver, Health
from .faults import TRANSIENT
from .scheduling import realtime

T = TypeVar("T")


@dataclass(frozen=True)
class Job:
    """One slot's work for one bus."""

    slot: int
    row: int  # recording row, -1 for soft start / stop
    frame: int  # the engine frame's index, -1 for soft start / stop
    t_s: float  # the frame's time (s), -1 for soft start / stop
    goal: np.ndarray  # (n_b,) int64 ticks
    read: bool  # read the present positions after the write
    health: bool  # read health after that
    budget_end: float  # perf_counter time by which retries must stop


@dataclass(frozen=True)
class Failed:
    """A transaction of `job` failed with `fault`; `final`: no retry is left (or the fault is serious)."""

    job: Job
    fault: BusFault
    final: bool


@dataclass(frozen=True)
class Present:
    """The present positions (n_b,) int64 ticks read after `job`'s write."""

    job: Job
    ticks: np.ndarray


@dataclass(frozen=True)
class HealthRead:
    job: Job
    health: Health


@dataclass(frozen=True)
class BusOk:
    """Every transaction of `job` succeeded."""

    job: Job


@dataclass(frozen=True)
class Crashed:
    """The driver raised `error` (not a BusFault) during `job` (None: between jobs)."""

    job: Job | None
    error: Exception


WorkerResult = Failed | Present | HealthRead | BusOk | Crashed


class BusWorker:
    """One bus's thread: write the goal, then read feedback (and health), retrying within the budget.
    Everything it learns goes to `results` (a deque the clock thread drains). Each transaction holds
    `lock` (the bus's: the stream's E-STOP takes it to turn torque off from another thread) and is
    not begun once `cut` is set (an E-STOP: nothing more goes to the bus; the job ends as written,
    with nothing read)."""

    def __init__(self, name: str, driver: Driver, retries: int, priority: int = 0,
                 lock: threading.Lock | None = None, cut: threading.Event | None = None):
        self.name, self.driver, self.retries = name, driver, int(retries)
        self.priority = int(priority)
        self.lock = lock or threading.Lock()
        self.cut = cut or threading.Event()
        self.results: collections.deque[WorkerResult] = collections.deque()
        self._go = threading.Event()
        self._written = threading.Event()
        self._job: Job | None = None
        self.sent_at = 0.0
        self.thread = threading.Thread(target=self._loop, name=f"bus {name}", daemon=True)

    def submit(self, job: Job | None) -> None:
        """Start `job`; None ends the thread."""
        self._written.clear()
        self._job = job
        self._go.set()

    def wait_written(self, timeout_s: float) -> bool:
        return self._written.wait(timeout_s)

    def _attempt(self, job: Job, fn: Callable[[], T]) -> T | None:
        """`fn()`, retried on transient faults within the job's budget (each failure in `results`);
        None when it failed for good or the bus was cut (E-STOP) before it."""
        for attempt in range(self.retries + 1):
            try:
                with self.lock:
                    if self.cut.is_set():
                        return None
                    return fn()
            except BusFault as f:
                final = (f.kind not in TRANSIENT or attempt == self.retries
                         or time.perf_counter() > job.budget_end)
                self.results.append(Failed(job, f, final))
                if final:
                    return None
        return None

    def _write(self, goal: np.ndarray) -> bool:
        self.driver.write_goal(goal)
        return True

    def _loop(self) -> None:
        realtime(self.priority)
        try:
            while True:
                self._go.wait()
                self._go.clear()
                job = self._job
                if job is None:
                    return
                wrote = self._attempt(job, partial(self._write, job.goal))
                self.sent_at = time.perf_counter()
                self._written.set()
                if wrote is None:
                    continue
                ok = True
                if job.read:
                    present = self._attempt(job, self.driver.read_present)
                    ok = present is not None
                    if present is not None:
                        self.results.append(Present(job, present))
                if job.health and ok:
                    health = self._attempt(job, self.driver.read_health)
                    ok = health is not None
                    if health is not None:
                        self.results.append(HealthRead(job, health))
                if ok:
                    self.results.append(BusOk(job))
        except Exception as e:  # a driver bug must stop the stream, not hang it
            self.results.append(Crashed(self._job, e))
            self._written.set()
