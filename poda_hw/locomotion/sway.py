"""Body sway: the body moved horizontally so that its centre of mass rides over the feet that carry it.

PODA's body dynamics (paper eq. 12–15) move the body's centre of mass vertically and along the path
but never toward the feet that support it: on a pace (a lateral pair in support) the centre of mass
stays on the body's axis, 75 mm beside the support line of the servo quadruped, and the body rolls
toward the lifted pair. This goes beyond the paper (its "postural balance" is left for future work,
its conclusion): an offset d(t) (2,) in the root section's horizontal axes is added to the body's
pose after the footholds are planned, so that the feet stay exactly where the walk puts them in the
world (eq. 10 for the planted ones, the transfers as planned) and only the body moves over them.

The offset puts the zero-moment point of the figure, modelled as a cart on a table (a point mass at
the centre of mass height h: ZMP = c − (h/g) c̈, Kajita et al. 2003), on the centroid of the
supporting feet — each at its reference position, where eq. 11 places it at mid-stance —
scaled by a gain G:

    e(t) = mean of the supporting legs' reference positions − the figure's centre of mass  (2,)
    d(t) = G · ∫ e(t + τ) exp(−|τ|/T) / (2T) dτ,   T = √(h/g)

the bounded solution of d − T² d̈ = G e (the cart-table equation with the ZMP on the centroid). The
kernel is two-sided: the body starts to sway toward the next support T before it begins, as an
animator anticipates. It is truncated at ±min(3T, a gait period) and normalised. A flight phase
(no foot down) asks for no sway (e = 0). The centre of mass is the whole figure's: every section's
box and every chain's links at their centre angles, the sections where the connectors' bend puts
them (`bend.ConnectorBend`: the PODA animal's rear section inside a turn). G = 0 is the motion
without sway exactly.
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import UnreachableError
from ..figure.model import Figure
from .bend import ConnectorBend
from .plan import UNREACHABLE_M
from .schedule import Schedule

if TYPE_CHECKING:
    from .engine import Engine

#: the kernel reaches at most this many time constants either side (exp(−3) = 5 % of its peak)
KERNEL_TIME_CONSTANTS = 3.0


def section_masses(figure: Figure) -> dict[str, tuple[float, np.ndarray]]:
    """{section: (mass kg, centre of mass (3,) in the section's frame)}: the section's box and the
    links of every chain mounted on it (legs, a neck, a connector) at their centre angles, each link's
    mass at the middle of its joint origins (as the MuJoCo model places it, `sim/mjcf.py`)."""
    out = {}
    for s in figure.sections:
        m, mc = float(s.mass_kg), np.zeros(3)
        for c in figure.chains:
            if c.parent != s.name:
                continue
            F = c.frames(c.center)[:, :3, 3]                 # (n + 1, 3) joint origins, base first
            mid = 0.5 * (F[:-1] + F[1:])
            m += float(c.link_mass_kg.sum())
            mc += c.link_mass_kg @ mid
        out[s.name] = (m, mc / m if m > 0 else np.zeros(3))
    return out


class Sway:
    """The sway of `figure` walking on `schedule`, its sections placed by `bend`, at `dt_s` a frame,
    standing with its root at `height_m`: `offsets(k0, n)` (n, 2) in the root's horizontal axes.
    `masses`: the figure's `section_masses`, when the caller has them."""

    def __init__(self, figure: Figure, schedule: Schedule, bend: ConnectorBend, dt_s: float, height_m: float,
                 gain: float, gravity_mps2: float = 9.81, masses: dict[str, tuple[float, np.ndarray]] | None = None):
        self.figure, self.schedule, self.bend, self.dt = figure, schedule, bend, float(dt_s)
        #: (first frame, gain) in frame order: a live gait change takes its gait's gain from its frame,
        #: and the kernel smooths the change (`set_gain`)
        self.gains: list[tuple[float, float]] = [(-math.inf, float(gain))]
        self.legs = figure.legs
        self.masses = section_masses(figure) if masses is None else masses
        self.total_kg = sum(m for m, _ in self.masses.values())
        com = self._com(0, 1)[0] if self.total_kg > 0 else np.zeros(3)
        #: the cart-table model's time constant T = √(h/g) (s), h the centre of mass's height
        self.time_constant_s = math.sqrt(max(height_m + float(com[2]), 1e-3) / max(gravity_mps2, 1e-6))

    def _poses(self, k0: int, n: int) -> dict[str, np.ndarray]:
        """{section: (n, 4, 4)} each section in the root's frame at frames k0 … (the bend's)."""
        bent = self.bend.offsets(k0, n)
        return {s: bent[s] if s in bent else np.broadcast_to(self.bend.section_in_root[s], (n, 4, 4))
                for s in self.masses}

    def _com(self, k0: int, n: int, poses: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """(n, 3) the figure's centre of mass in the root's frame at frames k0 …"""
        poses = self._poses(k0, n) if poses is None else poses
        acc = np.zeros((n, 3))
        for s, (m, c) in self.masses.items():
            P = poses[s]
            acc += m * (P[:, :3, :3] @ c + P[:, :3, 3])
        return acc / self.total_kg

    def error(self, k0: int, n: int) -> np.ndarray:
        """(n, 2) e: the supporting feet's centroid (at their references) less the centre of mass,
        horizontal, in the root's frame, at frames k0 … (0 where no foot is down)."""
        poses = self._poses(k0, n)
        com = self._com(k0, n, poses)
        feet = np.stack([poses[c.parent][:, :3, :3] @ c.reference_in_parent + poses[c.parent][:, :3, 3]
                         for c in self.legs], axis=1)                              # (n, L, 3)
        support = self.schedule.support_block((k0 + np.arange(n)) * self.dt).astype(float)   # (n, L)
        count = support.sum(axis=1)
        centroid = np.einsum("nl,nlj->nj", support, feet[..., :2]) / np.maximum(count, 1.0)[:, None]
        return np.where(count[:, None] > 0, centroid - com[:, :2], 0.0)

    def kernel(self) -> np.ndarray:
        """(2J + 1,) the cart-table kernel exp(−|τ|/T) sampled at frames −J … J, normalised."""
        T = self.time_constant_s
        reach_s = min(KERNEL_TIME_CONSTANTS * T, max(self.schedule.gait0.period_s, self.dt))
        J = int(math.ceil(reach_s / self.dt))
        w = np.exp(-np.abs(np.arange(-J, J + 1)) * self.dt / T)
        return w / w.sum()

    def settle_s(self) -> float:
        """How long (s) the sway goes on moving the body after the supports stop changing (the
        kernel's half width: it looks that far ahead and behind); 0 when the sway is off."""
        return (len(self.kernel()) - 1) // 2 * self.dt if any(g for _, g in self.gains) else 0.0

    def set_gain(self, k: int, gain: float) -> None:
        """The gain G for a change at frame k (a live gait change: that gait's): G · e from frame
        k + J on, J the kernel's half width, so the sway already shown (frames before k, which looked
        J frames ahead) is unchanged and the new gain fades in from frame k."""
        k_from = float(k + (len(self.kernel()) - 1) // 2)
        self.gains = [g for g in self.gains if g[0] < k_from] + [(k_from, float(gain))]

    def _gain_rows(self, k0: int, n: int) -> np.ndarray:
        """(n,) the gain at frames k0 …"""
        ks = k0 + np.arange(n)
        out = np.empty(n)
        for k_from, g in self.gains:
            out[ks >= k_from] = g
        return out

    def offsets(self, k0: int, n: int) -> np.ndarray:
        """(n, 2) the sway d at frames k0 … k0 + n − 1 (m, the root's horizontal axes): the kernel over
        G · e (a gain changed live fades in over the kernel's width)."""
        w = self.kernel()
        J = (len(w) - 1) // 2
        gain = self._gain_rows(k0 - J, n + 2 * J)
        if not gain.any():
            return np.zeros((n, 2))
        e = gain[:, None] * self.error(k0 - J, n + 2 * J)
        return np.stack([np.convolve(e[:, a], w, mode="valid") for a in range(2)], axis=1)

    def apply(self, body: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(n, 4, 4) the body poses (n, 4, 4) moved by the sway d (n, 2) in their own horizontal axes
        (a fresh array)."""
        out = body.copy()
        out[:, :3, 3] += np.einsum("nij,nj->ni", body[:, :3, :2], d)
        return out


def check_reach(engine: Engine) -> None:
    """Refuse (UnreachableError, naming the leg, the gain and how far) a sway that carries a foot out of
    its leg's reach, before the first frame: a copy of the engine computes the frames of 1.25 gait
    periods (the sway is periodic with the gait) and every frame's IK residual must stay within
    UNREACHABLE_M. The copy computes them as one block (the same frames, to rounding: a block's fixed
    cost paid once) without holding the soles level (their task is in the null space of the feet's
    positions, after the block's IK: within a block it changes no residual) — ~4 ms of the biped's
    set-up. Nothing to do when the sway is off."""
    if not any(g for _, g in engine.sway.gains):
        return
    trial = copy.deepcopy(engine)
    trial.soles.active = False
    block = trial._compute_block(trial.index, int(math.ceil(1.25 * engine.gait.period_s * engine.rate_hz)))
    bad = np.flatnonzero(block.residual.max(axis=1) > UNREACHABLE_M)
    if len(bad):
        j = int(bad[0])
        i, k = int(np.argmax(block.residual[j])), block.k0 + j
        d = trial.sway.offsets(k, 1)[0]
        raise UnreachableError(
            f"leg {engine.legs[i].name}: {block.residual[j, i] * 1000:.1f} mm out of reach at {k * engine.dt:.2f} s "
            f"with the body swayed {np.hypot(*d) * 1000:.0f} mm (sway gain {trial.sway.gains[-1][1]:g} for gait "
            f"{engine.gait.name}, the figure's [sway]): lower the gain")
