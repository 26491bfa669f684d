"""Steps: key leg positions joined by a Catmull-Rom transfer trajectory, adapted to each foothold.

"A step is specified in PODA by the desired trajectory of the feet and the center angles and gains on
the joints ... The curve which defines the foot trajectory is defined by a Catmull-Rom (interpolating)
spline ... a key position records the position of the foot (as a control point in the spline) and the
center angles and gains that are associated with that position." (paper, *Leg Support and Transfer
Trajectories*.)

A `Step` holds the generic curve through the key positions (relative to the leg's reference position,
in its section's axes). It is tabulated against *progress* λ ∈ [0, 1], the fraction of the way from the
first key to the last along the horizontal chord, as a height h(λ) above the chord and a sideways
offset l(λ) from it; centre angles and gains are interpolated in λ between the keys.

`Step.adapt` carries the generic step to an actual transfer "so that the height in the world and the
proportional distance moved next to the body are preserved" (paper, after eq. 11): the foot moves
from its lift-off point A to the foothold B (both horizontal, in the section frame at lift-off and at
touchdown), its horizontal progress follows a cubic Hermite curve whose end tangents are the planted
foot's velocity relative to the body (so the foot leaves and lands with zero velocity in the world),
and its world height is h(λ).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..limb.ik import solve_ik
from ..limb.kinematics import Chain
from .gaitwalk import DEFAULT_LIFT
from .spline import ArcLength, Spline
from .values import Immutable

_SAMPLES = 257


@dataclass(frozen=True)
class KeyPosition:
    """A key leg position: `foot_m` (3,) relative to the reference foot position, in the leg's
    section axes; optional centre angles (n,) rad/m and gains (n,) that go with it."""

    foot_m: np.ndarray
    centers: np.ndarray | None = None
    gains: np.ndarray | None = None


def pose_key(chain: Chain, foot_in_parent, q0, centers=None, gains=None) -> tuple[KeyPosition, np.ndarray]:
    """The animator's way of setting a key (paper): move the foot with IK to `foot_in_parent` (3,),
    from q0, under the given centre angles and gains; returns the key (relative to the reference)
    and the joint angles reached."""
    q, residual = solve_ik(chain, np.asarray(foot_in_parent, dtype=float), q0, centers, gains)
    foot = chain.position(q)
    key = KeyPosition(foot - chain.reference_in_parent,
                      None if centers is None else np.asarray(centers, dtype=float),
                      None if gains is None else np.asarray(gains, dtype=float))
    return key, q


def default_keys(stroke_m: float, height_m: float, lift: float = DEFAULT_LIFT,
                 land: float = DEFAULT_LIFT) -> list[KeyPosition]:
    """Five keys: lift-off behind, rising, apex over the reference, falling, touchdown ahead. The
    rising key stands `lift` of the stroke after lift-off, the falling one `land` of it before
    touchdown (poda_hw.locomotion.gaitwalk: the default 0.2 puts them at ∓0.6 half-strokes)."""
    half = 0.5 * stroke_m
    pts = [[-half, 0, 0], [-(1 - 2 * lift) * half, 0, 0.7 * height_m], [0, 0, height_m],
           [(1 - 2 * land) * half, 0, 0.7 * height_m], [half, 0, 0]]
    return [KeyPosition(np.array(p, dtype=float)) for p in pts]


#: the tables of the step shapes made in this process, by their key foot positions' bytes (K × 3 float64):
#: every leg of a figure on the default step, and every engine made again with the same stroke and step
#: height (a studio change, a refit, `Engine(figure)` in live work), shares one. Emptied when this full.
_TABLES: dict[bytes, tuple] = {}
TABLES_CACHE_SIZE = 256


def _tables(pts: np.ndarray) -> tuple[Spline, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A step's geometry from its key foot positions pts (K, 3): the Catmull-Rom curve, its arclength
    (m), and tabulated against progress λ (S,): λ, the height above the chord h(λ) and the sideways
    offset l(λ) (S,), and the keys' λ (K,) — read-only arrays, shared by the steps with the same keys
    (`_TABLES`)."""
    key = pts.tobytes()
    if key in _TABLES:
        return _TABLES[key]
    curve = Spline(pts, "catmull_rom")
    arclength_m = float(ArcLength(curve).length)
    u = np.linspace(0.0, curve.u_max, _SAMPLES)
    xyz = curve.value(u)                                    # (S, 3)
    chord = pts[-1, :2] - pts[0, :2]
    length = float(np.linalg.norm(chord))
    c_hat = chord / length if length > 1e-12 else np.array([1.0, 0.0])
    perp = np.array([-c_hat[1], c_hat[0]])
    rel = xyz[:, :2] - pts[0, :2]
    lam = (rel @ c_hat) / length if length > 1e-12 else u / curve.u_max
    lam = np.maximum.accumulate(np.clip(lam, 0.0, 1.0))     # progress never runs backwards
    base_z = pts[0, 2] + lam * (pts[-1, 2] - pts[0, 2])
    height = xyz[:, 2] - base_z                             # (S,) above the chord
    lateral = rel @ perp                                    # (S,) left of the chord
    key_lam = np.interp(curve.knots_u(), u, lam)
    for a in (curve.points, curve.coeffs, lam, height, lateral, key_lam):
        a.setflags(write=False)
    if len(_TABLES) >= TABLES_CACHE_SIZE:
        _TABLES.clear()
    _TABLES[key] = tables = (curve, arclength_m, lam, height, lateral, key_lam)
    return tables


class Step:
    """The generic transfer trajectory of one leg (see module doc).

    `keys` at least 2 KeyPositions; `centers`, `gains` (n,) the leg's own, used where a key gives none.
    The curve and its tables are shared by every step with its keys at the same foot positions.
    """

    curve: Spline
    arclength_m: float
    _lam: np.ndarray
    _height: np.ndarray
    _lateral: np.ndarray
    _key_lam: np.ndarray

    def __init__(self, keys: list[KeyPosition], centers, gains):
        if len(keys) < 2:
            raise ValueError("a step needs at least two key positions")
        self.keys = list(keys)
        pts = np.array([k.foot_m for k in keys], dtype=float)
        self.curve, self.arclength_m, self._lam, self._height, self._lateral, self._key_lam = _tables(pts)
        n = len(centers)
        self._key_centers = np.array([centers if k.centers is None else k.centers for k in keys]).reshape(-1, n)
        self._key_gains = np.array([gains if k.gains is None else k.gains for k in keys]).reshape(-1, n)
        #: no key gives its own centre angles or gains: they are the leg's own all through the step
        self.keys_set_centers = any(k.centers is not None or k.gains is not None for k in keys)

    @property
    def height_m(self) -> float:
        return float(self._height.max())

    def shape(self, lam) -> tuple[np.ndarray, np.ndarray]:
        """(height above the chord, sideways offset) at progress λ (scalar or (m,))."""
        lam = np.clip(lam, 0.0, 1.0)
        return np.interp(lam, self._lam, self._height), np.interp(lam, self._lam, self._lateral)

    def centers_gains(self, lam) -> tuple[np.ndarray, np.ndarray]:
        """Centre angles and gains interpolated (linearly) between the keys at progress λ: (n,) for a
        scalar λ, (m, n) for λ (m,)."""
        lam = np.clip(lam, 0.0, 1.0)
        x = self._key_lam
        i = np.clip(np.searchsorted(x, lam, side="right") - 1, 0, len(x) - 2)
        dx = x[i + 1] - x[i]
        w = np.divide(lam - x[i], dx, out=np.zeros_like(lam, dtype=float), where=dx > 0)[..., None]
        w = np.clip(w, 0.0, 1.0)
        c, g = self._key_centers, self._key_gains
        return c[i] + w * (c[i + 1] - c[i]), g[i] + w * (g[i + 1] - g[i])

    def adapt(self, A, B, V0, V1, duration_s: float) -> Transfer:
        """The actual transfer from A to B (2,) in the section frame, with the planted foot's velocity
        relative to the section V0 at lift-off and V1 at touchdown (2,) m/s.

        The Hermite tangents are the planted foot's displacement over the transfer, capped at the
        chord's length: at duty factors near or above 0.5 the foot leaves and lands at rest in the
        world; in fast runs (long transfers) the cap keeps the foot from swinging far behind or
        ahead of the stroke (it overshoots the chord by at most ~4 % of its length). Scalar code (a
        lift-off at a time)."""
        a0, a1, b0, b1 = float(A[0]), float(A[1]), float(B[0]), float(B[1])
        cap = math.sqrt((b0 - a0) * (b0 - a0) + (b1 - a1) * (b1 - a1))

        def tangent(V) -> np.ndarray:
            m0, m1 = float(V[0]) * duration_s, float(V[1]) * duration_s
            n = math.sqrt(m0 * m0 + m1 * m1)
            return np.array([m0, m1] if n <= cap else [m0 * (cap / n), m1 * (cap / n)])
        return Transfer(self, np.array([a0, a1]), np.array([b0, b1]), tangent(V0), tangent(V1))


@dataclass(frozen=True)
class Transfer(Immutable):
    """One leg's transfer in flight: `at(φ)` for φ ∈ [0, 1] gives the horizontal foot position (2,) in
    the section frame, the world height (m) and the progress λ. Read-only, its step too: copies share it."""

    step: Step
    A: np.ndarray
    B: np.ndarray
    M0: np.ndarray
    M1: np.ndarray

    def __post_init__(self) -> None:
        for a in (self.A, self.B, self.M0, self.M1):
            a.setflags(write=False)

    def at(self, phi: float) -> tuple[np.ndarray, float, float]:
        H, height, lam = transfers_at([self], [np.array([phi], dtype=float)])
        return H[0], float(height[0]), float(lam[0])

    def end(self) -> tuple[np.ndarray, float]:
        """`at(1)` without λ: the foot at touchdown, B and the step's end height and sideways offset."""
        x, y, height = self.landing()
        return np.array([x, y]), height

    def landing(self) -> tuple[float, float, float]:
        """`end` as floats: the foot at touchdown (x, y) in the section frame and its height (m)."""
        b0, b1 = float(self.B[0]), float(self.B[1])
        c0, c1 = b0 - float(self.A[0]), b1 - float(self.A[1])
        c2 = c0 * c0 + c1 * c1
        height = float(self.step._height[-1])
        if c2 <= 1e-18:
            return b0, b1, height
        n, lateral = math.sqrt(c2), float(self.step._lateral[-1])
        return b0 - lateral * (c1 / n), b1 + lateral * (c0 / n), height


def transfers_at(transfers: list[Transfer], phis: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`Transfer.at` for many transfers at once: transfers[g] at its phases phis[g] (m_g,); returns
    H (m, 2), height (m,), λ (m,) for all the phases in order (m = Σ m_g). The horizontal progress is
    the cubic Hermite from A to B with tangents M0, M1; λ its projection on the chord; the height and
    sideways offset the step's h(λ), l(λ) (each transfer's own step: tables side by side, 2 apart)."""
    counts = [len(p) for p in phis]
    g = np.repeat(np.arange(len(transfers)), counts)                                # (m,)
    p = np.clip(np.concatenate(phis), 0.0, 1.0)[:, None]
    A = np.array([t.A for t in transfers])[g]
    B = np.array([t.B for t in transfers])[g]
    M0 = np.array([t.M0 for t in transfers])[g]
    M1 = np.array([t.M1 for t in transfers])[g]
    p2 = p * p
    p3 = p2 * p
    H = (2 * p3 - 3 * p2 + 1) * A + (p3 - 2 * p2 + p) * M0 + (-2 * p3 + 3 * p2) * B + (p3 - p2) * M1
    chord = B - A
    c2 = np.einsum("mi,mi->m", chord, chord)
    along = c2 > 1e-18
    lam = np.where(along, np.einsum("mi,mi->m", H - A, chord) / np.where(along, c2, 1.0), p[:, 0])
    lam_c = np.clip(lam, 0.0, 1.0)
    lo = np.array([t.step._lam[0] for t in transfers])[g]
    hi = np.array([t.step._lam[-1] for t in transfers])[g]
    x = 2.0 * g + np.clip(lam_c, lo, hi)
    xp = np.concatenate([2.0 * k + t.step._lam for k, t in enumerate(transfers)])
    height = np.interp(x, xp, np.concatenate([t.step._height for t in transfers]))
    lateral = np.interp(x, xp, np.concatenate([t.step._lateral for t in transfers]))
    c = chord / np.sqrt(np.where(along, c2, 1.0))[:, None]
    H = H + np.where(along, lateral, 0.0)[:, None] * np.stack([-c[:, 1], c[:, 0]], axis=1)
    return H, height, lam_c
