"""Safety between the engine and the servos: limits, slew cap, soft start and stop, pre-flight.

Everything works on the rig's servo vector: the servos of every bus concatenated in bus order
(`rig.buses[b].servos` order within a bus), S servos in all; `split()` cuts an (S,) array into the
per-bus arrays a `Driver` takes.

- Limits: each servo's goal stays inside the tighter of the rig's and the figure's joint limits, mapped
  to ticks (rounded inwards) and intersected with the position limits written to the servo. A command
  beyond them is clamped and reported (joint, frame, amount in rad); it is never sent.
- Slew cap: per frame a goal moves at most `floor(max_speed_rad_s · ticks_per_rad / rate_hz)` ticks
  (at least 1) from the previous goal sent, with each servo's max speed from the rig.
- Soft start and stop: `ramp()` moves linearly from one tick vector to another over n frames, through
  the same limits and slew cap.
- Pre-flight: `preflight()` checks a planned run's per-frame moves against the slew cap (the servo's
  speed) and names the joint and time of the first violation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .rig import Rig


@dataclass(frozen=True)
class Clamp:
    """A command beyond a joint limit: frame index, figure joint index and name, excess (rad, > 0)."""

    frame: int
    joint: int
    name: str
    amount_rad: float


@dataclass(frozen=True)
class SpeedViolation:
    """The first frame where a planned run moves a joint faster than its servo can."""

    frame: int
    t_s: float
    joint: str
    speed_rad_s: float
    limit_rad_s: float

    def __str__(self) -> str:
        return (f"joint {self.joint} needs {self.speed_rad_s:.2f} rad/s at t = {self.t_s:.3f} s "
                f"(frame {self.frame}); its servo's limit is {self.limit_rad_s:.2f} rad/s")


class Safety:
    """Limits and slew cap for `rig` at `rate_hz`; keeps the last goal sent (`last`, (S,) int64).

    Arrays: `joint` (S,) figure joint index per servo, `zero` (S,) ticks at 0 rad, `scale` (S,)
    ticks per rad with sign, `lo`/`hi` (S,) int64 tick limits, `cap` (S,) int64 ticks per frame,
    `lo_rad`/`hi_rad` (S,) the joint limits in rad.
    """

    def __init__(self, rig: Rig, rate_hz: float):
        self.rig = rig
        self.rate_hz = float(rate_hz)
        fig = rig.figure
        by_key = {(j.bus, j.id): j for j in rig.joints}
        servos = [(b, s) for b, bus in enumerate(rig.buses) for s in bus.servos]
        js = [by_key[(b, s.id)] for b, s in servos]
        self.sizes = [len(bus.servos) for bus in rig.buses]
        self.joint = np.array([j.index for j in js], dtype=np.int64)
        self.names = [j.name for j in js]
        self.zero = np.array([j.model.centre_ticks + j.zero_offset_ticks for j in js], dtype=float)
        self.scale = np.array([j.sign * j.model.ticks_per_rad for j in js])
        self.lo_rad = np.maximum(rig.lower_rad[self.joint], fig.lower[self.joint])
        self.hi_rad = np.minimum(rig.upper_rad[self.joint], fig.upper[self.joint])
        a, b = self.zero + self.scale * self.lo_rad, self.zero + self.scale * self.hi_rad
        lo = np.ceil(np.minimum(a, b) - 1e-9).astype(np.int64)
        hi = np.floor(np.maximum(a, b) + 1e-9).astype(np.int64)
        self.lo = np.maximum(lo, [s.min_ticks for _, s in servos])
        self.hi = np.minimum(hi, [s.max_ticks for _, s in servos])
        speed = np.array([min(j.max_speed_rad_s, rig.max_speed_rad_s[j.index]) for j in js])
        self.cap = np.maximum(1, np.floor(speed * np.abs(self.scale) / self.rate_hz)).astype(np.int64)
        self.last: np.ndarray | None = None
        self.clamps: list[Clamp] = []
        self.slewed = np.zeros(len(js), dtype=bool)  # this frame's slew-limited servos
        self.slew_counts = np.zeros(len(js), dtype=np.int64)

    @property
    def n_servos(self) -> int:
        return len(self.joint)

    def split(self, ticks: np.ndarray) -> list[np.ndarray]:
        """(S,) → per bus (n_b,) arrays (views)."""
        return np.split(ticks, np.cumsum(self.sizes)[:-1])

    def join(self, per_bus) -> np.ndarray:
        """Per-bus arrays → (S,)."""
        return np.concatenate([np.asarray(t, dtype=np.int64) for t in per_bus]) if per_bus else np.zeros(0, np.int64)

    def raw_ticks(self, q: np.ndarray) -> np.ndarray:
        """Joint angles q (n_joints,) rad → (S,) float ticks, no limits."""
        return self.zero + self.scale * np.asarray(q, dtype=float)[self.joint]

    def to_radians(self, ticks: np.ndarray) -> np.ndarray:
        """(S,) ticks → (S,) rad."""
        return (np.asarray(ticks, dtype=float) - self.zero) / self.scale

    def start(self, present: np.ndarray) -> None:
        """Begin from the present positions (S,) ticks read off the bus (clipped into the limits)."""
        self.last = np.clip(np.asarray(present, dtype=np.int64), self.lo, self.hi)

    def limit(self, target: np.ndarray) -> np.ndarray:
        """(S,) target ticks → (S,) int64 goal: inside [lo, hi] and within `cap` of `last`; updates
        `last`, `slewed` and `slew_counts`."""
        goal = np.clip(np.rint(target), self.lo, self.hi).astype(np.int64)
        if self.last is not None:
            step = np.clip(goal - self.last, -self.cap, self.cap)
            self.slewed = step != goal - self.last
            self.slew_counts += self.slewed
            goal = self.last + step
        self.last = goal
        return goal

    def command(self, q: np.ndarray, frame: int) -> np.ndarray:
        """Frame `frame`'s joint angles q (n_joints,) rad → (S,) int64 goal ticks. Angles beyond the
        limits are clamped and recorded in `clamps`; a non-finite angle holds the last goal."""
        qs = np.asarray(q, dtype=float)[self.joint]
        bad = ~np.isfinite(qs)
        excess = np.where(qs < self.lo_rad, self.lo_rad - qs, np.where(qs > self.hi_rad, qs - self.hi_rad, 0.0))
        for i in np.flatnonzero(excess > 0):
            self.clamps.append(Clamp(frame, int(self.joint[i]), self.names[i], float(excess[i])))
        target = self.zero + self.scale * np.where(bad, 0.0, qs)
        if bad.any():
            hold = self.last if self.last is not None else np.rint(self.zero)
            target = np.where(bad, hold, target)
            for i in np.flatnonzero(bad):
                self.clamps.append(Clamp(frame, int(self.joint[i]), self.names[i], math.inf))
        return self.limit(target)

    def ramp(self, target: np.ndarray, n_frames: int) -> list[np.ndarray]:
        """Goals (each (S,) int64) moving linearly from `last` to `target` (S,) ticks over `n_frames`
        frames, each through `limit`, then on at the slew cap until the target is reached."""
        if self.last is None:
            raise ValueError("ramp() needs a starting point: call start() first")
        start = self.last.astype(float)
        target = np.clip(np.rint(np.asarray(target, dtype=float)), self.lo, self.hi)
        out = [self.limit(start + (target - start) * (k / n_frames)) for k in range(1, max(n_frames, 0) + 1)]
        while not np.array_equal(self.last, target):
            out.append(self.limit(target))
        return out


def preflight(safety: Safety, q: np.ndarray) -> SpeedViolation | None:
    """The first frame of a planned run q (T, n_joints) rad whose move exceeds a servo's slew cap
    (its max speed), or None. Angles are taken after the limits clamp them."""
    if len(q) < 2:
        return None
    qs = np.clip(np.asarray(q, dtype=float)[:, safety.joint], safety.lo_rad, safety.hi_rad)
    ticks = np.clip(np.rint(safety.zero + safety.scale * qs), safety.lo, safety.hi)
    over = np.abs(np.diff(ticks, axis=0)) > safety.cap
    if not over.any():
        return None
    k, i = np.argwhere(over)[0]
    speed = abs(qs[k + 1, i] - qs[k, i]) * safety.rate_hz
    limit = safety.cap[i] / abs(safety.scale[i]) * safety.rate_hz
    return SpeedViolation(int(k + 1), (k + 1) / safety.rate_hz, safety.names[i], float(speed), float(limit))
