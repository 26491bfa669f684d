"""What a stream last learnt of each servo, for a live panel (the studio's servo panel): the goal sent,
the present position read, the last health read (load, temperature, voltage) and the faults counted.

    telemetry = Telemetry(rig)
    stream = Stream(rig, drivers, options, telemetry=telemetry)   # attaches its fault counts and drivers
    rows = telemetry.rows()                               # from any thread: one `ServoRow` per servo

The stream only assigns references and slices as it goes (`sent`, `present`, `health`, once per frame
or read): nothing is converted, copied or locked in the clock thread; `rows()` does the work in the
reader's thread. A value not read yet (or never: a bus without feedback, a driver that reads no
voltage) is NaN.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..drivers.base import Health
from .rig import Rig


@dataclass(frozen=True)
class ServoRow:
    """One servo as last seen: `bus`, `id`, the `joint` it drives, `model`; `goal_deg` and
    `present_deg` its joint angle (deg) commanded and read; `load` raw in `load_unit` (the model's);
    `temperature_c`, `voltage_v`; `faults` counted this run; `feedback` False: its bus reads nothing
    back (hobby PWM servos)."""

    bus: str
    id: int
    joint: str
    model: str
    goal_deg: float
    present_deg: float
    load: float
    load_unit: str
    temperature_c: float
    voltage_v: float
    faults: int
    feedback: bool


class Telemetry:
    """The latest of each servo of `rig` a stream learnt (the module doc); `feedback` (n_buses,) whether
    each bus's driver reads anything back (all True until a stream attaches its drivers)."""

    def __init__(self, rig: Rig):
        self.rig = rig
        self.feedback = [True] * len(rig.buses)
        S = rig.n_servos
        ends = np.cumsum(rig.bus_sizes).tolist()
        self._slices = [slice(e - n, e) for e, n in zip(ends, rig.bus_sizes)]
        self._goal: np.ndarray | None = None
        self._present = np.full(S, -1, dtype=np.int64)
        self._health: list[Health | None] = [None] * len(rig.buses)
        self._counts: Counter = Counter()

    # -- the stream's side: references and slices only ------------------------------------------
    def attach(self, counts: Counter, feedback: list[bool]) -> None:
        """A stream starts: count faults from `counts` ((bus, servo id, kind) → n: its `FaultLog.counts`),
        its drivers' `feedback` (n_buses,)."""
        self._counts, self.feedback = counts, list(feedback)

    def sent(self, goal_ticks: np.ndarray) -> None:
        """The goals (S,) ticks just sent (kept by reference: the stream makes a new array each frame)."""
        self._goal = goal_ticks

    def present(self, bus: int, ticks: np.ndarray) -> None:
        """Bus `bus`'s present positions (n_b,) ticks just read."""
        self._present[self._slices[bus]] = ticks

    def health(self, bus: int, health: Health) -> None:
        """Bus `bus`'s health just read."""
        self._health[bus] = health

    # -- the reader's side ------------------------------------------------------------------------
    def rows(self) -> list[ServoRow]:
        """One `ServoRow` per servo, in the rig's servo order."""
        rig = self.rig
        goal = self._goal
        goal_deg = (np.degrees(rig.servo_rad(goal)) if goal is not None
                    else np.full(rig.n_servos, np.nan))
        present = self._present.copy()
        present_deg = np.where(present >= 0, np.degrees(rig.servo_rad(present)), np.nan)
        counts = _copied(self._counts)
        faults: Counter = Counter()
        for (bus, sid, _kind), n in counts.items():
            faults[(bus, sid)] += n
        out = []
        k = 0
        for b, bus in enumerate(rig.buses):
            h = self._health[b]
            for i, s in enumerate(bus.servos):
                m = s.model
                out.append(ServoRow(
                    bus.name, s.id, s.joint, m.name, float(goal_deg[k]), float(present_deg[k]),
                    float(h.load_raw[i]) if h is not None else math.nan, m.load_unit,
                    float(h.temperature_c[i]) if h is not None else math.nan,
                    float(h.voltage_v[i]) if h is not None and h.voltage_v is not None else math.nan,
                    faults[(bus.name, s.id)] + faults[(bus.name, -1)], self.feedback[b]))
                k += 1
        return out


def _copied(counts: Counter) -> dict:
    """A copy of `counts`, which the stream's thread may be adding to meanwhile."""
    for _ in range(10):
        try:
            return dict(counts)
        except RuntimeError:      # changed size during the copy: try again
            continue
    return {}
