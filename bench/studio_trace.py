"""Where a studio command's latency goes (bench/studio.py): timestamps (time.time(), s) of each step of a
command's path, from the parent and from the frame source's child alike, appended to one file.

    trace = Trace(path); trace.install()     # before the studio starts (its child forks from here)
    ...; trace.uninstall()
    steps = breakdown(trace.read(), t_press)   # {step: s after the press} for the press at t_press

The steps: `arrival` (the inbox's put, parent), `queued` (the child took it with a request),
`submitted` (its background preparation started, for frame k; `tries`), `prepared` (done), `adopted`
(recorded as taking effect before frame k), `computed` (frame k computed by the child), `handed`
(frame k taken by the parent from the child, at its slot); and `ahead_wait` (the child waited over 50 ms
for the block computed ahead in its thread: k, s, whether it came). The view's drawing of k is bench/studio.py's.
Each event one line written with O_APPEND on a descriptor the child inherits: whole lines, in order.
"""

from __future__ import annotations

import os
import time


class Trace:
    """Patches the inbox, the performer and Apart to write their events to `path` (see the module doc)."""

    def __init__(self, path: str):
        self.path = path
        self._fd = -1
        self._saved: list[tuple[type, str, object]] = []

    def _write(self, *fields: object) -> None:
        os.write(self._fd, (" ".join(str(f) for f in (time.time(), *fields)) + "\n").encode())

    def _patch(self, cls: type, name: str, make) -> None:
        old = getattr(cls, name)
        self._saved.append((cls, name, old))
        setattr(cls, name, make(old))

    def install(self) -> None:
        from poda_hw.live.apart import Apart
        from poda_hw.live.inbox import Inbox
        from poda_hw.live.performer import Performer
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_TRUNC, 0o644)
        w = self._write

        def put(old):
            def f(inbox, command, source):
                if source == "studio":
                    w("arrival", command.kind)
                return old(inbox, command, source)
            return f

        def queue(old):
            def f(p, arrival):
                if arrival.source == "studio":
                    w("queued", p.next_index)
                return old(p, arrival)
            return f

        def submit(old):
            def f(p, arrival, tries, finale=False):
                old(p, arrival, tries, finale)
                if arrival.source == "studio":
                    w("submitted", p._job.k, tries, p.next_index, f"{p._cost_s:.4f}")
            return f

        def prepare_job(old):
            def f(p, job, base, k0, left):
                old(p, job, base, k0, left)
                if job.arrival.source == "studio":
                    w("prepared", job.k, f"{job.cost_s:.4f}")
            return f

        def record(old):
            def f(p, k, source, command):
                if source == "studio":
                    w("adopted", k)
                return old(p, k, source, command)
            return f

        def frame_step(step: str):
            def make(old):
                def f(source):
                    frame = old(source)
                    w(step, frame.index)
                    return frame
                return f
            return make

        def take_ahead(old):
            def f(p, k):
                t0 = time.perf_counter()
                took = old(p, k)
                if time.perf_counter() - t0 > 0.05:
                    w("ahead_wait", k, f"{time.perf_counter() - t0:.3f}", took)
                return took
            return f

        self._patch(Inbox, "put", put)
        self._patch(Performer, "_take_ahead", take_ahead)
        self._patch(Performer, "_queue", queue)
        self._patch(Performer, "_submit", submit)
        self._patch(Performer, "_prepare_job", prepare_job)
        self._patch(Performer, "_record", record)
        self._patch(Performer, "__next__", frame_step("computed"))
        self._patch(Apart, "__next__", frame_step("handed"))

    def uninstall(self) -> None:
        for cls, name, old in reversed(self._saved):
            setattr(cls, name, old)
        self._saved.clear()
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def read(self) -> list[tuple[float, str, list[str]]]:
        """The events: (time.time(), step, its fields)."""
        out = []
        with open(self.path) as fh:
            for line in fh:
                t, step, *rest = line.split()
                out.append((float(t), step, rest))
        return out


def breakdown(events: list[tuple[float, str, list[str]]], t_press: float) -> dict[str, float]:
    """The steps of the first studio command after `t_press`: each step's time after the press (s), the
    frame k it was adopted before, the preparation's tries and cost (s), the child's lead over the parent
    at its queueing (frames); steps not seen are left out."""
    after = [e for e in events if e[0] >= t_press]
    out: dict[str, float] = {}

    def first(step: str, pred=lambda rest: True):
        return next((e for e in after if e[1] == step and pred(e[2])), None)

    for step in ("arrival", "queued"):
        e = first(step)
        if e is not None:
            out[step] = e[0] - t_press
    adopted = first("adopted")
    if adopted is None:
        return out
    k = int(adopted[2][0])
    subs = [e for e in after if e[1] == "submitted" and e[0] <= adopted[0]]
    if subs:
        out["submitted"] = subs[0][0] - t_press
        out["tries"] = float(subs[-1][2][1])
    prep = [e for e in after if e[1] == "prepared" and e[0] <= adopted[0] and int(e[2][0]) == k]
    if prep:
        out["prepared"] = prep[-1][0] - t_press
        out["cost_s"] = float(prep[-1][2][1])
    out["adopted"] = adopted[0] - t_press
    out["k"] = float(k)
    for step in ("computed", "handed"):
        e = first(step, lambda rest: int(rest[0]) >= k)
        if e is not None:
            out[step] = e[0] - t_press
    queued = first("queued")
    handed_before = [e for e in events if e[1] == "handed" and queued is not None and e[0] <= queued[0]]
    if queued is not None and handed_before:
        out["child_ahead_frames"] = float(int(queued[2][0]) - int(handed_before[-1][2][0]) - 1)
    return out
