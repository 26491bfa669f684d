"""What the engine has planned around its present frame, for a view (the studio's gait diagram and
upcoming footholds): each leg's transfers over the last two and the next gait period, and the
touchdowns it knows ahead with where each foot lands.

    o = engine.outlook()
    o.t_s                 # the engine's time (s): its next frame's
    o.transfers[i]        # (m, 2) leg i's transfers [start, end) s, overlapping [t − 2P, t + P]
    o.landings            # (n, 5) touchdowns known: leg, frame, x, y, z (m, world)

A transfer is [lift-off − ε, touchdown − ε), the schedule's convention (`Schedule.in_support`, ε its
EPS_S). The landings are the touchdowns of the block computed ahead (where each foot was planted, eq. 10) and,
for each leg in transfer at the block's end, its foothold planned at lift-off (eq. 11). A live command
may re-plan the frames not yet shown: the newest outlook says what holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled.body_kernels import EPS_S
from .footholds import FootholdPlanner, LegChange, Planted, Swinging
from .schedule import Schedule


@dataclass(frozen=True)
class Outlook:
    """See the module doc: `t_s`, `period_s` (the longest of the legs' gait periods), `transfers`
    (per leg (m, 2) s), `landings` (n, 5): leg, frame, x, y, z (m)."""

    t_s: float
    period_s: float
    transfers: tuple[np.ndarray, ...]
    landings: np.ndarray


def outlook_of(schedule: Schedule, planner: FootholdPlanner, changes: list[LegChange], index: int,
               dt_s: float) -> Outlook:
    """The outlook at frame `index` (dt_s a frame) of the legs on `schedule` placed by `planner`,
    `changes` the legs' changes made in the block computed ahead (read only: nothing is extended)."""
    L = schedule.n_legs
    period_s = max(schedule.gait_of(i).period_s for i in range(L))
    t = index * dt_s
    lo, hi = t - 2.0 * period_s, t + period_s
    cyc, cnt = schedule.cycles_window(lo, hi)       # the window the engine's blocks keep: no new cycles
    transfers = []
    for i in range(L):
        c = cyc[i, :cnt[i]]
        keep = (c[:, 2] > c[:, 1]) & (c[:, 2] >= lo) & (c[:, 1] <= hi)
        transfers.append(c[keep][:, 1:3] - EPS_S)
    rows = []
    for n, ch in enumerate(changes):
        if isinstance(ch.before, Swinging):          # a touchdown: the leg's state after it is planted
            after = next((c.before for c in changes[n + 1:] if c.leg == ch.leg), planner.states[ch.leg])
            if isinstance(after, Planted):
                rows.append((ch.leg, ch.k, *after.foot_w))
    for i, s in enumerate(planner.states):
        if isinstance(s, Swinging):
            rows.append((i, s.k_touch, *s.foothold_w))
    return Outlook(t, period_s, tuple(transfers), np.array(rows, dtype=float).reshape(-1, 5))
