"""Each leg's timeline of support and transfer, which a gait change reshapes leg by leg.

A cycle runs from one mid-stance of a leg to its next: push (to lift-off), fall (the transfer),
restore (from touchdown to the next mid-stance). Built from one Gait, the cycles are exactly eq. 9's
(support while legState_i < supportDuration). `shift(gait, t)` changes gait — phases, period, duty —
as PODA does: "adjusting the related dynamic parameters for each leg's contribution independently at
the beginning of its upward pushing phase". Each leg takes the new gait at its first mid-stance at or
after t; its first new cycle starts from its push, takes the new gait's restore, and its transfer absorbs
the phase shift, so no foot jumps and every leg converges on the new gait's rhythm: its next
mid-stance goes to the new rhythm's slot nearest the natural one that it can reach, its fall stretched
(by at most MAX_SHIFT of a period a cycle) or its push shortened (to MIN_PUSH_OF_SUPPORT of the
support at most) — the fall is never shorter than the longer of the two gaits' transfers (`_change_fall`,
within MAX_SHIFT of a period of the new one): the engine holds the body level while the legs shift
phase and fades the new gait's bounce in once they are in step, and a swing as short as the new
gait's on a body that does not yet bounce with it can turn a joint faster than the gait does
(servo_quadruped's trot at 0.95 s: 5.3 rad/s with its bounce, 6.4 on a level body; compressed to half
its transfer, 13.7). Until then (`stretch`) the legs' regular cycles keep that fall, their pushes
shortened as much, and it fades back to the gait's own transfer with the bounce. The first leg to
switch anchors the new gait's phases.
"""

from __future__ import annotations

import bisect
import copy
from dataclasses import dataclass

import numpy as np

from ..compiled import body_kernels as bk
from ..compiled.body_kernels import EPS_S
from .gait import Gait
from .values import Immutable

#: the most a leg's fall is lengthened per cycle while it shifts phase (of a period)
MAX_SHIFT = 0.25
#: the shortest push (mid-stance to lift-off) of a leg that lifts off sooner to shift phase (of the support)
MIN_PUSH_OF_SUPPORT = 0.25
#: cycles a leg takes at most to fall in step with a new gait (`Schedule.in_step_s` looks no further)
SHIFT_CYCLES = 8


@dataclass(frozen=True)
class Cycle(Immutable):
    """One leg's cycle (s): mid-stance, lift-off, touchdown, next mid-stance (never changed: copies share it)."""

    t_mid: float
    t_lift: float
    t_touch: float
    t_next: float

    @property
    def push_s(self) -> float:
        return self.t_lift - self.t_mid

    @property
    def fall_s(self) -> float:
        return self.t_touch - self.t_lift

    @property
    def restore_s(self) -> float:
        return self.t_next - self.t_touch


def _change_fall(old: Gait, new: Gait) -> float:
    """A leg's shortest fall (s) while it changes from gait `old` to `new`, and until the body's bounce
    has faded in to the new gait's: the longer of the two transfers — on a body not yet bouncing in
    the new rhythm a swing as short as the new gait's can turn a joint faster than the new gait does
    — at most MAX_SHIFT of a new period longer than the new transfer."""
    T = new.transfer_s
    return min(max(old.transfer_s, T), T + MAX_SHIFT * new.period_s)


def _first_mid(gait: Gait, i: int, anchor: float = 0.0) -> float:
    """A mid-stance time of leg i under `gait` whose phases are counted from `anchor` (eq. 9)."""
    return anchor + np.mod(0.5 * gait.duty - gait.phase[i], 1.0) * gait.period_s


class Schedule:
    """Per-leg cycles, generated lazily forward and backward in time from `gait`."""

    def __init__(self, gait: Gait, anchor: float = 0.0, backend: str | None = None):
        self.gait0 = gait
        self.kernels = bk.kernels(backend)               # "numba", "numpy" or None (body_kernels.kernels)
        self.n_legs = gait.n_legs
        L = self.n_legs
        self._cycles: list[list[Cycle]] = [[] for _ in range(L)]
        self._starts: list[list[float]] = [[] for _ in range(L)]
        self._gait = [gait] * L                      # the gait each leg extends with
        self._pending: list[tuple[Gait, float, float] | None] = [None] * L   # (gait, from, anchor)
        self._anchor: list[float | None] = [None] * L            # the new rhythm a leg converges on
        self._min_fall = [0.0] * L                   # a converging leg's shortest fall (s)
        self._stretch: tuple[float, float] | None = None         # (t_in, t_end) `stretch`
        self._hold_from = [np.inf] * L               # from this mid-stance on a leg stays in support (`hold`)
        self._version = 0                            # bumped when cycles are replaced or dropped
        # the last cycles_window: (version, t_lo, t_hi, cyc, cnt)
        self._window: tuple[int, float, float, np.ndarray, np.ndarray] | None = None
        self._forgot = -np.inf                       # the time of the last forget_before that dropped
        for i in range(L):
            self._append(i, self._regular(gait, _first_mid(gait, i, anchor)))

    def __deepcopy__(self, memo: dict) -> Schedule:
        """A copy whose per-leg lists are its own: their items (cycles, times, gaits, a pending change's
        (gait, time, anchor)) are never changed once made, nor is the kept window's arrays — shared."""
        new = copy.copy(self)
        memo[id(self)] = new
        new._cycles, new._starts = [list(c) for c in self._cycles], [list(s) for s in self._starts]
        new._gait, new._pending, new._anchor = list(self._gait), list(self._pending), list(self._anchor)
        new._min_fall, new._hold_from = list(self._min_fall), list(self._hold_from)
        return new

    # -- construction ------------------------------------------------------------------------
    @staticmethod
    def _regular(gait: Gait, t_mid: float) -> Cycle:
        half = 0.5 * gait.support_s
        return Cycle(t_mid, t_mid + half, t_mid + half + gait.transfer_s, t_mid + gait.period_s)

    def _append(self, i: int, c: Cycle) -> None:
        self._cycles[i].append(c)
        self._starts[i].append(c.t_mid)

    def _extend_forward(self, i: int, t: float) -> None:
        cyc = self._cycles[i]
        while cyc[-1].t_next <= t:
            last = cyc[-1]
            t_s = last.t_next
            if t_s >= self._hold_from[i] - EPS_S:     # held (a stop): support only, in the leg's rhythm
                half = 0.5 * self._gait[i].period_s
                self._append(i, Cycle(t_s, t_s + half, t_s + half, t_s + 2 * half))
                continue
            pend = self._pending[i]
            first = pend is not None and t_s >= pend[1] - EPS_S
            if first and pend is not None:
                self._min_fall[i] = _change_fall(self._gait[i], pend[0])
                self._gait[i], self._anchor[i], self._pending[i] = pend[0], pend[2], None
            g = self._gait[i]
            anchor = self._anchor[i]
            if anchor is None:                   # (a leg switching gait has just taken its anchor)
                self._append(i, self._stretched(i, self._regular(g, t_s)))
                continue
            # converging on the new gait's rhythm: the push at most shortened (to MIN_PUSH_OF_SUPPORT),
            # the fall at least `_min_fall` and at most MAX_SHIFT of a period longer, the restore the
            # gait's; the next mid-stance on the slot nearest the natural one among those it can reach
            # (else as near as it can, to converge on the next cycle)
            push0 = last.restore_s if first else 0.5 * g.support_s
            restore = 0.5 * g.support_s
            fall_lo = max(g.transfer_s, self._min_fall[i])
            fall_hi = fall_lo + MAX_SHIFT * g.period_s
            push_lo = min(push0, MIN_PUSH_OF_SUPPORT * g.support_s)
            lo, hi = t_s + push_lo + fall_lo + restore, t_s + push0 + fall_hi + restore
            P, m = g.period_s, _first_mid(g, i, anchor)
            target = m + np.round((t_s + push0 + g.transfer_s + restore - m) / P) * P
            if target < lo - 1e-9:
                target += np.ceil((lo - target) / P - 1e-9) * P
            t_next = min(target, hi)
            fall = float(np.clip(t_next - restore - t_s - push0, fall_lo, fall_hi))
            push = t_next - restore - fall - t_s
            if abs(t_next - target) < 1e-7:
                self._anchor[i] = None                               # in step with the new gait
                t_next = target
            self._append(i, Cycle(t_s, t_s + push, t_next - restore, t_next))

    def _stretched(self, i: int, c: Cycle) -> Cycle:
        """Regular cycle c of leg i, its fall stretched (`stretch`) and its push shortened as much (the
        mid-stances stay in the rhythm): the fall `_min_fall` until t_in, then back to the gait's
        transfer, smoothstep, by t_end."""
        if self._stretch is None or c.t_mid >= self._stretch[1]:
            return c
        t_in, t_end = self._stretch
        x = min(max((c.t_lift - t_in) / max(t_end - t_in, EPS_S), 0.0), 1.0)
        extra = (self._min_fall[i] - c.fall_s) * (1.0 - x * x * (3.0 - 2.0 * x))
        if extra <= 0.0:
            return c
        return Cycle(c.t_mid, c.t_lift - extra, c.t_touch, c.t_next)

    def stretch(self, t_in: float, t_end: float) -> None:
        """After a `shift`: until t_in (the legs in step, the body level) every leg's regular cycles fall
        for its change's `_min_fall`, and from t_in to t_end (while the body's bounce fades in to
        the new gait's) that stretch fades out. Cycles already made stay as they are."""
        self._stretch = (float(t_in), float(t_end))
        self._version += 1

    def _extend_backward(self, i: int, t: float) -> None:
        while self._cycles[i][0].t_mid > t:
            first = self._cycles[i][0]
            c = self._regular(self.gait0, first.t_mid - self.gait0.period_s)
            self._cycles[i].insert(0, c)
            self._starts[i].insert(0, c.t_mid)

    def cycle_at(self, i: int, t: float) -> Cycle:
        """The cycle of leg i that contains time t (its t_mid ≤ t < t_next)."""
        self._extend_forward(i, t)
        self._extend_backward(i, t)
        j = bisect.bisect_right(self._starts[i], t + EPS_S) - 1
        return self._cycles[i][max(j, 0)]

    def cycles_window(self, t_lo: float, t_hi: float) -> tuple[np.ndarray, np.ndarray]:
        """Every leg's cycles as arrays for the compiled kernels (poda_hw.compiled.body_kernels): cyc (L, C, 4)
        rows (t_mid, t_lift, t_touch, t_next) in time order, covering every time in [t_lo, t_hi] as
        `cycle_at` does, and cnt (L,) the real rows per leg. The arrays are kept, reaching two periods
        before t_lo (as far as cycles are stored) and four beyond t_hi: later windows inside them cost
        nothing until a gait shift replaces cycles."""
        w = self._window
        if w is not None and w[0] == self._version and w[1] <= t_lo and t_hi <= w[2]:
            return w[3], w[4]
        period = max(g.period_s for g in self._gait)
        t_end = t_hi + 4.0 * period
        rows, w_lo = [], -np.inf
        for i in range(self.n_legs):
            self._extend_forward(i, t_end + 1e-6)
            self._extend_backward(i, t_lo)
            st = self._starts[i]
            a = max(bisect.bisect_right(st, t_lo - 2.0 * period + EPS_S) - 1, 0)
            b = max(bisect.bisect_right(st, t_end + EPS_S) - 1, 0)
            rows.append([(c.t_mid, c.t_lift, c.t_touch, c.t_next) for c in self._cycles[i][a:b + 1]])
            w_lo = max(w_lo, st[a] - EPS_S)          # earlier cycles may be made later (backwards)
        cnt = np.array([len(r) for r in rows], dtype=np.int64)
        cyc = np.zeros((self.n_legs, int(cnt.max()), 4))
        for i, r in enumerate(rows):
            cyc[i, :len(r)] = r
        self._window = (self._version, min(w_lo, t_lo), t_end, cyc, cnt)
        return cyc, cnt

    # -- queries -----------------------------------------------------------------------------
    def in_support(self, t: float) -> np.ndarray:
        """(n_legs,) bool: on the ground at time t (support before lift-off and from touchdown on)."""
        return self.support_block(np.array([float(t)]))[0]

    def support_block(self, times, push_out=None) -> np.ndarray:
        """(n, n_legs) bool: `in_support` at each of `times` (n,); push_out (n, n_legs) bool, when given,
        receives whether each leg is before its lift-off (pushing, in support)."""
        times = np.ascontiguousarray(times, dtype=float).reshape(-1)
        out = np.empty((len(times), self.n_legs), dtype=bool)
        if len(times) == 0:
            return out
        push = push_out if push_out is not None else np.empty_like(out)
        cyc, cnt = self.cycles_window(float(times.min()), float(times.max()))
        self.kernels.support(cyc, cnt, times, out, push)
        return out

    def leg_support(self, i: int, times) -> np.ndarray:
        """(m,) bool: leg i's support at each of `times`."""
        return self.support_block(times)[:, i]

    def gait_of(self, i: int) -> Gait:
        """The gait leg i is extending with (the newest it has taken)."""
        return self._gait[i]

    def shift(self, gait: Gait, t_from: float) -> float:
        """Change to `gait`: each leg switches at its first mid-stance at or after t_from (the cycles
        before that stay as they were). Returns the anchor of the new rhythm (Schedule(gait, anchor)
        is the timeline the legs converge on)."""
        if gait.n_legs != self.n_legs:
            raise ValueError(f"gait has {gait.n_legs} legs, the schedule {self.n_legs}")
        starts = []
        for i in range(self.n_legs):
            c = self.cycle_at(i, t_from)
            t_s = c.t_mid if c.t_mid >= t_from - EPS_S else c.t_next
            self._extend_backward(i, t_s - 2 * self._gait[i].period_s)
            # forget cycles generated from the switch on: they will be made again, in the new gait
            k = bisect.bisect_left(self._starts[i], t_s - EPS_S)
            del self._cycles[i][k:], self._starts[i][k:]
            starts.append(t_s)
        self._version += 1
        # the first leg to switch keeps its natural next mid-stance: it anchors the new rhythm
        j = int(np.argmin(starts))
        c = self.cycle_at(j, starts[j] - EPS_S)
        natural = starts[j] + c.restore_s + gait.transfer_s + 0.5 * gait.support_s
        anchor = natural - np.mod(0.5 * gait.duty - gait.phase[j], 1.0) * gait.period_s
        for i in range(self.n_legs):
            self._pending[i] = (gait, starts[i], anchor)
        return float(anchor)

    def in_step_s(self) -> float:
        """When the last leg falls in step with the newest gait `shift` gave (s): the mid-stance from
        which it walks that gait's regular cycles (its first mid-stance after the shift at the latest
        plus SHIFT_CYCLES cycles; a leg held by a stop is not waited for)."""
        t = -np.inf
        for i in range(self.n_legs):
            for _ in range(SHIFT_CYCLES + 2):
                if self._pending[i] is None and self._anchor[i] is None:
                    break
                self._extend_forward(i, self._cycles[i][-1].t_next + EPS_S)
            t = max(t, self._cycles[i][-1].t_next if self._anchor[i] is None else self._cycles[i][-1].t_mid)
        return float(t)

    def hold(self, t_stop: float, t_rest: float) -> np.ndarray:
        """A stop: each leg finishes the first step that lifts off after t_stop and whose next
        mid-stance — where eq. 11 places its foothold — is at or after t_rest (the body at rest from
        then on), and from that mid-stance stays in support: held cycles keep the leg's rhythm with no
        transfer (lift-off = touchdown, push and restore half a period each, so the yaw's commits
        still return to rest). Returns (n_legs,) each leg's last touchdown time (s)."""
        touch = np.empty(self.n_legs)
        for i in range(self.n_legs):
            c = self.cycle_at(i, t_stop)
            while not (c.t_lift > t_stop + EPS_S and c.t_next >= t_rest - EPS_S):
                c = self.cycle_at(i, c.t_next)
            self._drop_from(i, c.t_next)
            self._hold_from[i] = c.t_next
            touch[i] = c.t_touch
        self._version += 1
        return touch

    def resume(self, t: float) -> None:
        """End a hold at t: each leg walks again in its rhythm — a held leg lifts off at the lift-off
        of its regular cycle containing t when that is still ahead, else at its next one; a leg still
        finishing its last step walks on after it. Nothing before t changes."""
        for i in range(self.n_legs):
            self._hold_from[i] = np.inf
            c = self.cycle_at(i, t)
            self._drop_from(i, c.t_next)
            if c.t_lift == c.t_touch:                                   # held
                regular = self._regular(self._gait[i], c.t_mid)
                if regular.t_lift > t + EPS_S:
                    self._cycles[i][-1] = regular
        self._version += 1

    def _drop_from(self, i: int, t: float) -> None:
        """Forget leg i's cycles starting at or after t (made again on demand)."""
        k = bisect.bisect_left(self._starts[i], t - EPS_S)
        del self._cycles[i][k:], self._starts[i][k:]

    def forget_before(self, t: float) -> None:
        """Drop cycles that ended before t (memory stays flat over long runs; a kept `cycles_window`
        still holds its copies). Done once a period at most: calls in between return at once."""
        if t < self._forgot + min(g.period_s for g in self._gait):
            return
        self._forgot = t
        for i in range(self.n_legs):
            # cycle k ends where cycle k + 1 starts: those whose next start is before t go, not the last
            k = min(max(bisect.bisect_left(self._starts[i], t) - 1, 0), len(self._cycles[i]) - 1)
            if k:
                del self._cycles[i][:k], self._starts[i][:k]
