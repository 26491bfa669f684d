"""Cubic splines over control points of any dimension, and their numeric arclength.

PODA draws foot transfer trajectories with a Catmull-Rom (interpolating) spline and body paths with a
Catmull-Rom or B-spline ("PODA may calculate the desired positions and velocities along it using a
numerical arclength calculation", section *Horizontal Control*).

`Spline(points (n, d), kind, closed)` is piecewise cubic in a parameter `u`: segment `i` covers
`u in [i, i + 1]`, so `u` runs over `[0, n_segments]`. Kinds:

- `"catmull_rom"`: uniform Catmull-Rom, passes through every control point, C1.
- `"centripetal"`: Catmull-Rom on centripetal knots (alpha = 1/2; no cusps or self-loops inside a
  segment), passes through every point; C1 in its knot parameter, so in `u` (one unit per segment)
  the tangent keeps its direction across a knot but its length scales (G1). Arclength does not care.
- `"bspline"`: uniform cubic B-spline, approximating, C2.

Open curves have `n - 1` segments from the first point to the last: the missing neighbours at the ends
are reflections (`P[-1] = 2 P[0] - P[1]`), so the B-spline too starts at `P[0]` and ends at `P[-1]` with
zero second derivative there. Closed curves have `n` segments and wrap. Every segment is stored as
polynomial coefficients, so value and derivatives are exact and vectorised over many `u`.

`ArcLength(spline)` tabulates `s(u)` by Gauss-Legendre quadrature and inverts it, `u(s)`, by
interpolation in that table refined with safeguarded Newton steps.
"""

from __future__ import annotations

import copy

import numpy as np

from ..errors import PodaError

KINDS = ("catmull_rom", "centripetal", "bspline")

# 8-point Gauss-Legendre nodes and weights on [0, 1].
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
#: (2, 8) the nodes and weights, for the compiled kernels (poda_hw.compiled.body_kernels)
GL_TABLE = np.ascontiguousarray(np.stack([_GL_X, _GL_W]))


class Spline:
    """A piecewise-cubic curve through (or near) `points` (n, d).

    `value(u)`, `d1(u)`, `d2(u)`: u scalar -> (d,), u (m,) -> (m, d); derivatives are with respect to u.
    Open curves clamp u to [0, n_segments]; closed curves wrap u modulo n_segments.
    """

    def __init__(self, points, kind: str = "catmull_rom", closed: bool = False):
        pts = np.array(points, dtype=float)
        if pts.ndim == 1:
            pts = pts[:, None]
        if pts.ndim != 2 or not np.all(np.isfinite(pts)):
            raise PodaError(f"spline control points must be an (n, d) array of finite numbers, "
                            f"got shape {np.shape(points)}")
        if kind not in KINDS:
            raise PodaError(f"spline kind must be one of {', '.join(KINDS)}; got '{kind}'")
        n_min = 3 if closed else 2
        if len(pts) < n_min:
            raise PodaError(f"a {'closed' if closed else 'open'} spline needs at least {n_min} control "
                            f"points, got {len(pts)}")
        self.points = pts
        self.kind = kind
        self.closed = bool(closed)
        self.dim = pts.shape[1]
        self.n_segments = len(pts) if closed else len(pts) - 1
        # coeffs[i, k] multiplies t**k on segment i, t = u - i in [0, 1]: (n_segments, 4, d)
        self.coeffs = _coefficients(_neighbourhoods(pts, self.closed), kind)

    @property
    def u_max(self) -> float:
        return float(self.n_segments)

    def _locate(self, u):
        """Segment index (m,) and local t (m,) for u (m,)."""
        u = np.asarray(u, dtype=float)
        if self.closed:
            u = np.mod(u, self.n_segments)
        else:
            u = np.clip(u, 0.0, self.n_segments)
        i = np.minimum(np.floor(u).astype(np.intp), self.n_segments - 1)
        return i, u - i

    def _eval(self, u, order: int):
        u_arr = np.asarray(u, dtype=float)
        i, t = self._locate(u_arr.reshape(-1))
        c = self.coeffs[i]  # (m, 4, d)
        t = t[:, None]
        if order == 0:
            out = c[:, 0] + t * (c[:, 1] + t * (c[:, 2] + t * c[:, 3]))
        elif order == 1:
            out = c[:, 1] + t * (2.0 * c[:, 2] + t * 3.0 * c[:, 3])
        else:
            out = 2.0 * c[:, 2] + 6.0 * t * c[:, 3]
        return out[0] if u_arr.ndim == 0 else out.reshape(u_arr.shape + (self.dim,))

    def value(self, u):
        """Point on the curve: (d,) or (m, d)."""
        return self._eval(u, 0)

    def d1(self, u):
        """First derivative d p / d u: (d,) or (m, d)."""
        return self._eval(u, 1)

    def d2(self, u):
        """Second derivative d2 p / d u2: (d,) or (m, d)."""
        return self._eval(u, 2)

    def knots_u(self):
        """Parameter values of the segment ends: (n_segments + 1,)."""
        return np.arange(self.n_segments + 1, dtype=float)


def _neighbourhoods(pts, closed: bool):
    """(n_segments, 4, d): the four control points P[i-1..i+2] of each segment."""
    n = len(pts)
    if closed:
        idx = (np.arange(n)[:, None] + np.arange(-1, 3)[None, :]) % n
        return pts[idx]
    ext = np.concatenate([2.0 * pts[:1] - pts[1:2], pts, 2.0 * pts[-1:] - pts[-2:-1]])
    idx = np.arange(n - 1)[:, None] + np.arange(4)[None, :]
    return ext[idx]


def _hermite(p0, p1, m0, m1):
    """Cubic coefficients (m, 4, d) from end points and end derivatives on t in [0, 1]."""
    return np.stack([p0, m0, -3.0 * p0 - 2.0 * m0 + 3.0 * p1 - m1, 2.0 * p0 + m0 - 2.0 * p1 + m1], axis=1)


def _coefficients(nb, kind: str):
    p0, p1, p2, p3 = nb[:, 0], nb[:, 1], nb[:, 2], nb[:, 3]
    if kind == "bspline":
        return np.stack([(p0 + 4.0 * p1 + p2) / 6.0, (p2 - p0) / 2.0, (p0 - 2.0 * p1 + p2) / 2.0,
                         (-p0 + 3.0 * p1 - 3.0 * p2 + p3) / 6.0], axis=1)
    if kind == "catmull_rom":
        return _hermite(p1, p2, 0.5 * (p2 - p0), 0.5 * (p3 - p1))
    # centripetal: knot spacing |P[k+1] - P[k]| ** 0.5; tangents of the non-uniform Catmull-Rom
    # (Barry-Goldman) at the segment ends, scaled to the unit segment parameter.
    d01, d12, d23 = (np.linalg.norm(b - a, axis=1) ** 0.5 for a, b in ((p0, p1), (p1, p2), (p2, p3)))
    if np.any(np.array([d01, d12, d23]) == 0.0):
        raise PodaError("centripetal spline: two consecutive control points coincide")
    a, b, c = d01[:, None], d12[:, None], d23[:, None]
    m1 = ((p1 - p0) / a - (p2 - p0) / (a + b) + (p2 - p1) / b) * b
    m2 = ((p2 - p1) / b - (p3 - p1) / (b + c) + (p3 - p2) / c) * b
    return _hermite(p1, p2, m1, m2)


class ArcLength:
    """Arclength of a `Spline`: `s(u)`, its inverse `u_of_s(s)`, and `length`.

    The table holds `s` at `per_segment` sub-intervals of every segment, each integrated with 8-point
    Gauss-Legendre quadrature of |dp/du|; `s(u)` adds the partial sub-interval by the same rule, so on
    smooth segments it is accurate to ~1e-12 relative. `u_of_s` starts from linear interpolation in the
    table and polishes with Newton steps on s(u) - s kept inside the table bracket (bisection where a
    step would leave it or the speed vanishes). Closed curves wrap s modulo the length; open curves
    clamp it to [0, length].
    """

    def __init__(self, spline: Spline, per_segment: int = 16):
        self.spline = spline
        self.closed = spline.closed
        self.u_table = np.linspace(0.0, spline.u_max, spline.n_segments * per_segment + 1)
        a, b = self.u_table[:-1], self.u_table[1:]
        pieces = self._integrate(a, b)
        self.s_table = np.concatenate([[0.0], np.cumsum(pieces)])
        self.length = float(self.s_table[-1])

    def moved(self, spline: Spline) -> ArcLength:
        """The table of `spline`, a rigid motion of this one (the same parametrisation and |dp/du|: the
        same table, to rounding), without integrating again."""
        new = copy.copy(self)
        new.spline = spline
        return new

    def _speed(self, u):
        return np.linalg.norm(self.spline.d1(u), axis=-1)

    def _integrate(self, a, b):
        """Integral of |dp/du| over [a, b] for arrays a, b (m,), each inside one sub-interval."""
        h = (b - a)[:, None]
        # Table sub-intervals never straddle a segment end, so the integrand is smooth on each.
        x = a[:, None] + h * _GL_X[None, :]
        return (self._speed(x) * _GL_W[None, :]).sum(axis=1) * h[:, 0]

    def _wrap_u(self, u):
        u = np.asarray(u, dtype=float)
        return np.mod(u, self.spline.u_max) if self.closed else np.clip(u, 0.0, self.spline.u_max)

    def s(self, u):
        """Arclength from u = 0 to u (within one lap for closed curves): scalar or (m,)."""
        u_arr = self._wrap_u(u)
        flat = u_arr.reshape(-1)
        j = np.clip(np.searchsorted(self.u_table, flat, side="right") - 1, 0, len(self.u_table) - 2)
        out = self.s_table[j] + self._integrate(self.u_table[j], flat)
        return float(out[0]) if u_arr.ndim == 0 else out.reshape(u_arr.shape)

    def wrap_s(self, s):
        """s modulo the length (closed) or clamped to [0, length] (open)."""
        s = np.asarray(s, dtype=float)
        return np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)

    def u_of_s(self, s, tol: float = 1e-13, max_iter: int = 60):
        """Parameter u at arclength s: scalar or (m,)."""
        s_arr = self.wrap_s(s)
        flat = s_arr.reshape(-1)
        j = np.clip(np.searchsorted(self.s_table, flat, side="right") - 1, 0, len(self.s_table) - 2)
        lo, hi = self.u_table[j].copy(), self.u_table[j + 1].copy()
        s_lo, s_hi = self.s_table[j], self.s_table[j + 1]
        ds = s_hi - s_lo
        frac = np.divide(flat - s_lo, ds, out=np.zeros_like(flat), where=ds > 0)
        u = lo + frac * (hi - lo)
        for _ in range(max_iter):
            f = self.s_table[j] + self._integrate(self.u_table[j], u) - flat
            lo = np.where(f < 0, u, lo)
            hi = np.where(f > 0, u, hi)
            v = self._speed(u)
            step = np.divide(f, v, out=np.full_like(f, np.inf), where=v > 0)
            u_new = u - step
            bad = ~((u_new > lo) & (u_new < hi))
            u_new = np.where(bad, 0.5 * (lo + hi), u_new)
            done = np.abs(u_new - u) <= tol * max(1.0, self.spline.u_max)
            u = np.where(f == 0, u, u_new)
            if np.all(done | (f == 0)):
                break
        return float(u[0]) if s_arr.ndim == 0 else u.reshape(s_arr.shape)
