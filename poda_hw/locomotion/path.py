"""The body's path over the ground: a planar cubic spline with an arclength speed profile.

"The desired horizontal path taken by the figure is specified in PODA by the animator with a cubic
spline (Catmull-Rom or B-spline). Given the desired body speed along different parts of the curve,
PODA may calculate the desired positions and velocities along it using a numerical arclength
calculation." (Girard & Maciejewski 1985, *Horizontal Control*.)

Convention: every preset path starts at the world origin heading +x, turning left (counter-clockwise
seen from +z) first, so a figure standing at the origin facing +x starts on it. A path file is moved
rigidly to start there too unless it says `anchor = "none"`.

Speed is a function of arclength: constant, or piecewise linear through (s, v) keys (held constant
before the first and after the last key; closed paths interpolate across the seam). On an open path
the body stops at the end: `speed(s >= length) = 0` and `advance` never passes the end. A profile
whose last key is (length, 0) brings the body to rest smoothly instead.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..compiled import body_kernels as bk
from ..config.bounds import MAX_PATH_M, MAX_SPEED_MPS
from ..errors import PodaError
from .spline import GL_TABLE, KINDS, ArcLength, Spline

STRAIGHT_DEFAULT_M = 1000.0
RADIUS_DEFAULT_M = 1.0
_POINTS_PER_LOOP = 256


class BodyPath:
    """A planar spline path (world x-y, metres) parametrised by arclength s (m).

    `position(s)` (2,) or (m, 2); `tangent(s)` unit (2,) or (m, 2); `heading(s)` rad in (-pi, pi];
    `curvature(s)` 1/m, positive turning left; `speed(s)` m/s. `speed_keys` (k, 2) rows (s_m, v_mps) or
    `speed_mps` a constant; with neither the path has no speed (`has_speed` False) until `with_speed`.
    `backend` ("numba", "numpy", None: numba when available) chooses compiled arclength and frame kernels
    or the NumPy spline code (`kernels`, `body_kernels.kernels`); `with_backend` changes it. `with_speed`
    and `with_backend` share the spline and its arclength table (`arc`, built once: ~5 ms of NumPy);
    `placed` moves it with the curve (`ArcLength.moved`).
    """

    def __init__(self, spline: Spline, speed_mps: float | None = None, speed_keys=None, name: str = "",
                 backend: str | None = None, arc: ArcLength | None = None):
        if spline.dim != 2:
            raise PodaError(f"a body path is planar: control points need 2 coordinates, got {spline.dim}")
        self.spline = spline
        #: the spline's arclength table (`arc`, when given: one already made for this very spline)
        self.arc = arc if arc is not None and arc.spline is spline else ArcLength(spline)
        self.name = name
        self.kernels = bk.kernels(backend)
        self._last = None  # (s, u) of the last scalar lookup
        self._tables: tuple | None = None
        if self.arc.length <= 0.0:
            raise PodaError("body path has zero length")
        if speed_mps is not None and speed_keys is not None:
            raise PodaError("give a constant speed or speed keys, not both")
        if speed_mps is not None and not (math.isfinite(speed_mps) and speed_mps >= 0.0):
            raise PodaError(f"path speed must be a finite number >= 0 m/s, got {speed_mps}")
        self.speed_mps = None if speed_mps is None else float(speed_mps)
        self.speed_keys = None
        if speed_keys is not None:
            keys = np.array(speed_keys, dtype=float)
            if keys.ndim != 2 or keys.shape[1] != 2 or len(keys) == 0 or not np.all(np.isfinite(keys)):
                raise PodaError("speed keys must be rows of (s_m, v_mps)")
            if np.any(np.diff(keys[:, 0]) <= 0):
                raise PodaError("speed keys must have strictly increasing s_m")
            if keys[0, 0] < 0 or keys[-1, 0] > self.length_m * (1 + 1e-12):
                raise PodaError(f"speed keys must lie in [0, {self.length_m:.6g}] m (the path length)")
            if self.closed and keys[-1, 0] >= self.length_m:
                raise PodaError("on a closed path speed keys must lie in [0, length): s = length is s = 0")
            if np.any(keys[:, 1] < 0):
                raise PodaError("speed keys must have v_mps >= 0")
            self.speed_keys = keys

    # --- geometry -------------------------------------------------------------------------------
    @property
    def length_m(self) -> float:
        return self.arc.length

    @property
    def closed(self) -> bool:
        return self.spline.closed

    def wrap(self, s):
        """s modulo the length (closed) or clamped to [0, length] (open)."""
        return self.arc.wrap_s(s)

    def tables(self) -> tuple:
        """The packed arrays `body_kernels` take: (pt, co, ut, st, gl, sx, sv) (see there)."""
        if self._tables is None:
            if self.speed_keys is not None:
                sx, sv = self.speed_keys[:, 0].copy(), self.speed_keys[:, 1].copy()
                if self.closed:                   # np.interp(..., period=length) pads the keys so
                    L = self.length_m
                    sx = sx % L
                    order = np.argsort(sx)
                    sx, sv = sx[order], sv[order]
                    sx = np.concatenate([sx[-1:] - L, sx, sx[:1] + L])
                    sv = np.concatenate([sv[-1:], sv, sv[:1]])
            else:
                sx, sv = np.zeros(1), np.array([self.speed_mps if self.speed_mps is not None else np.nan])
            pt = np.array([1.0 if self.closed else 0.0, self.length_m, self.spline.u_max,
                           self.spline.n_segments, len(sx) if self.has_speed else 0, 1e-13])
            self._tables = (pt, np.ascontiguousarray(self.spline.coeffs, dtype=float), self.arc.u_table,
                            self.arc.s_table, GL_TABLE, sx, sv)
        return self._tables

    def _u(self, s):
        """Spline parameter at s; the last scalar lookup is remembered (a frame asks several times)."""
        if np.ndim(s) == 0:
            s = float(s)
            last = self._last                     # (read once: a path is shared by engines and threads)
            if last is None or last[0] != s:
                last = self._last = (s, self._u_array(np.array([s]))[0])
            return last[1]
        return self._u_array(s)

    def _u_array(self, s):
        if self.kernels.name != "numba":
            return self.arc.u_of_s(s)
        s = np.asarray(s, dtype=float)
        out = np.empty(s.size)
        self.kernels.u_many(*self.tables()[:5], s.reshape(-1), out)
        return out.reshape(s.shape)

    def frames(self, s) -> np.ndarray:
        """(m, 6) for arclengths s (m,): x, y, unit tangent x, y, heading, curvature."""
        s = np.ascontiguousarray(s, dtype=float).reshape(-1)
        out = np.empty((len(s), 6))
        if self.kernels.name == "numba":
            self.kernels.path_eval(*self.tables()[:5], s, out)
        else:
            u = self.arc.u_of_s(s)
            out[:, :2] = self.spline.value(u)
            d1, d2 = self.spline.d1(u), self.spline.d2(u)
            n = np.linalg.norm(d1, axis=-1)
            out[:, 2:4] = d1 / n[:, None]
            out[:, 4] = np.arctan2(out[:, 3], out[:, 2])
            out[:, 5] = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / n ** 3
        return out

    def position(self, s):
        """World x-y position at arclength s: (2,) or (m, 2)."""
        return self.spline.value(self._u(s))

    def tangent(self, s):
        """Unit tangent (direction of travel) at s: (2,) or (m, 2)."""
        d1 = self.spline.d1(self._u(s))
        return d1 / np.linalg.norm(d1, axis=-1, keepdims=True)

    def heading(self, s):
        """Heading of the tangent from +x, rad in (-pi, pi]: scalar or (m,)."""
        t = self.tangent(s)
        return np.arctan2(t[..., 1], t[..., 0])

    def curvature(self, s):
        """Signed curvature (1/m), positive turning left: scalar or (m,)."""
        u = self._u(s)
        d1, d2 = self.spline.d1(u), self.spline.d2(u)
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return cross / np.linalg.norm(d1, axis=-1) ** 3

    # --- speed ----------------------------------------------------------------------------------
    @property
    def has_speed(self) -> bool:
        return self.speed_mps is not None or self.speed_keys is not None

    def placed(self, x_m: float, y_m: float, heading_rad: float) -> BodyPath:
        """The same curve (and speeds) moved rigidly so that it starts (s = 0) at (x_m, y_m), heading
        heading_rad: a path given from the origin heading +x, walked from where the body is."""
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        start = _anchored(self.spline)
        pts = start.points @ np.array([[c, s], [-s, c]]) + [x_m, y_m]
        moved = Spline(pts, start.kind, closed=start.closed)
        return BodyPath(moved, speed_mps=self.speed_mps, speed_keys=self.speed_keys, name=self.name,
                        backend=self.kernels.name, arc=self.arc.moved(moved))

    def with_speed(self, speed_mps: float) -> BodyPath:
        """The same curve at a constant speed (m/s)."""
        return BodyPath(self.spline, speed_mps=speed_mps, name=self.name, backend=self.kernels.name, arc=self.arc)

    def with_backend(self, backend: str | None) -> BodyPath:
        """The same path (and speeds) on the kernels of `backend` ("numba", "numpy", None)."""
        return BodyPath(self.spline, speed_mps=self.speed_mps, speed_keys=self.speed_keys, name=self.name,
                        backend=backend, arc=self.arc)

    def _profile(self, s):
        """The speed profile at s, without the stop at an open end: scalar array or (m,)."""
        if not self.has_speed:
            raise PodaError(f"path '{self.name}' has no speed: give a speed (--speed) or speed keys")
        s_arr = np.asarray(s, dtype=float)
        if self.speed_keys is None:
            return np.full(s_arr.shape, self.speed_mps)
        ks, kv = self.speed_keys[:, 0], self.speed_keys[:, 1]
        if self.closed:
            return np.interp(self.wrap(s_arr), ks, kv, period=self.length_m)
        return np.interp(s_arr, ks, kv)

    def speed(self, s):
        """Commanded body speed (m/s) at arclength s: scalar or (m,). Zero at and past an open end."""
        s_arr = np.asarray(s, dtype=float)
        v = self._profile(s_arr)
        if not self.closed:
            v = np.where(s_arr >= self.length_m, 0.0, v)
        return float(v) if s_arr.ndim == 0 else v

    def advance(self, s, dt_s: float):
        """Arclength after moving for dt_s at the profile speed: RK2 (midpoint) on ds/dt = v(s).

        Closed paths return s unwrapped (keep counting laps; `wrap` it for geometry); open paths stop
        at the end: s' = min(RK2 step, length).
        """
        s = np.asarray(s, dtype=float)
        s_new = s + dt_s * self._profile(s + 0.5 * dt_s * self._profile(s))
        if not self.closed:
            s_new = np.minimum(s_new, self.length_m)
        return float(s_new) if s_new.ndim == 0 else s_new


# --- presets and files ----------------------------------------------------------------------------

def straight(length_m: float = STRAIGHT_DEFAULT_M, speed_mps: float | None = None) -> BodyPath:
    """An open straight line from the origin along +x."""
    return BodyPath(Spline([[0.0, 0.0], [length_m, 0.0]], "catmull_rom"), speed_mps=speed_mps,
                    name=f"straight:{length_m:g}")


def _loop_points(radius_m: float, centre_y: float, turn: float, n: int):
    """B-spline control points (n, 2) whose curve passes through its knots on a circle of radius_m
    centred at (0, centre_y), the first knot at the origin; turn +1 counter-clockwise, -1 clockwise."""
    step = 2.0 * np.pi / n
    rho = radius_m * 6.0 / (4.0 + 2.0 * np.cos(step))  # knot (P0 + 4 P1 + P2) / 6 lands on the circle
    ang = -np.sign(centre_y) * np.pi / 2.0 + turn * step * np.arange(n)
    return np.c_[rho * np.cos(ang), centre_y + rho * np.sin(ang)]


def circle(radius_m: float = RADIUS_DEFAULT_M, speed_mps: float | None = None) -> BodyPath:
    """A closed counter-clockwise circle of radius_m through the origin, centred at (0, radius_m)."""
    pts = _loop_points(radius_m, radius_m, +1.0, _POINTS_PER_LOOP)
    return BodyPath(Spline(pts, "bspline", closed=True), speed_mps=speed_mps, name=f"circle:{radius_m:g}")


def eight(radius_m: float = RADIUS_DEFAULT_M, speed_mps: float | None = None) -> BodyPath:
    """A closed figure-eight: a left (counter-clockwise) loop of radius_m about (0, R), then a right
    (clockwise) loop about (0, -R); it crosses itself at the origin, where the turn changes side."""
    left = _loop_points(radius_m, radius_m, +1.0, _POINTS_PER_LOOP)
    right = _loop_points(radius_m, -radius_m, -1.0, _POINTS_PER_LOOP)
    origin = np.zeros((1, 2))
    # The origin is a control point between the loops, both times: by symmetry the curve passes
    # through it at a knot, crossing at a shallow angle; anchoring turns the first crossing onto +x.
    pts = np.concatenate([origin, left[1:], origin, right[1:]])
    spline = _anchored(Spline(pts, "bspline", closed=True))
    return BodyPath(spline, speed_mps=speed_mps, name=f"eight:{radius_m:g}")


def through(spec: str, text: str) -> BodyPath:
    """The open Catmull-Rom path through the points of `text` (`x,y;x,y;...`, metres: the studio's
    control points), moved to start at the origin heading +x, with speed keys after an `@` when given
    (`...@s,v;s,v`: the speed v m/s at s m along the path, piecewise linear in arclength as a path
    file's [[speed]] keys); PodaError naming `spec`."""
    text, at, speeds = text.partition("@")
    try:
        pts = np.array([[float(v) for v in p.split(",")] for p in text.split(";")], dtype=float)
    except ValueError:
        raise PodaError(f"path '{spec[:80]}': points are x,y pairs of metres separated by ';'") from None
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise PodaError(f"path '{spec[:80]}': at least two points, each x,y (metres)")
    if not np.all(np.isfinite(pts)) or np.any(np.abs(pts) > MAX_PATH_M):
        raise PodaError(f"path '{spec[:80]}': every coordinate a finite number of metres within ±{MAX_PATH_M:g}")
    if np.any(np.all(np.diff(pts, axis=0) == 0, axis=1)):
        raise PodaError(f"path '{spec[:80]}': two consecutive points coincide")
    keys = None
    if at:
        try:
            keys = np.array([[float(v) for v in p.split(",")] for p in speeds.split(";")], dtype=float)
        except ValueError:
            raise PodaError(f"path '{spec[:80]}': speed keys are s,v pairs (m, m/s) separated by ';'") from None
        if keys.ndim != 2 or keys.shape[1] != 2 or np.any(keys[:, 1] > MAX_SPEED_MPS):
            raise PodaError(f"path '{spec[:80]}': speed keys are s,v pairs (m, m/s), each speed at most "
                            f"{MAX_SPEED_MPS:g} m/s")
    try:
        return BodyPath(_anchored(Spline(pts, "catmull_rom")), speed_keys=keys, name=f"points:{len(pts)}")
    except PodaError as e:
        raise PodaError(f"path '{spec[:80]}': {e}") from None


def _positive_metres(spec: str, text: str, default: float) -> float:
    if text == "":
        return default
    try:
        v = float(text)
    except ValueError:
        raise PodaError(f"path '{spec}': '{text}' is not a number of metres") from None
    if not 0 < v <= MAX_PATH_M:
        raise PodaError(f"path '{spec}': the size must be a positive number of metres, at most {MAX_PATH_M:g}; "
                        f"got {text}")
    return v


def parse_path(spec, speed_mps: float | None = None) -> BodyPath:
    """A BodyPath from a CLI spec: `straight`, `straight:L`, `circle:R`, `eight:R` (metres), the points
    a Catmull-Rom path passes through, `points:x,y;x,y;...[@s,v;...]` (metres; speed keys), or a path
    file `FILE.toml`
    (docs/paths.md). `speed_mps`, when given, replaces the path's own speed with a
    constant. A BodyPath passes through (with its speed replaced when speed_mps is given)."""
    if isinstance(spec, BodyPath):
        return spec if speed_mps is None else spec.with_speed(speed_mps)
    if not isinstance(spec, str) or not spec.strip():
        raise PodaError(f"path spec must be a non-empty string, got {spec!r}")
    spec = spec.strip()
    if spec.endswith(".toml"):
        path = load_path_file(spec)
        return path if speed_mps is None else path.with_speed(speed_mps)
    kind, _, arg = spec.partition(":")
    if kind == "points":
        path = through(spec, arg)
        return path if speed_mps is None else path.with_speed(speed_mps)
    presets = {"straight": (straight, STRAIGHT_DEFAULT_M), "circle": (circle, RADIUS_DEFAULT_M),
               "eight": (eight, RADIUS_DEFAULT_M)}
    if kind not in presets:
        raise PodaError(f"unknown path '{spec}': use straight[:L], circle[:R], eight[:R] (metres), "
                        f"points:x,y;x,y;... or FILE.toml")
    make, default = presets[kind]
    shape = _preset(make, _positive_metres(spec, arg.strip(), default), bk.kernels(None).name)
    return shape if speed_mps is None else shape.with_speed(speed_mps)


@functools.lru_cache(maxsize=16)
def _preset(make: Callable[..., BodyPath], size_m: float, backend: str) -> BodyPath:
    """A preset's path of size_m (no speed) on `backend`'s kernels, made once: a path is never changed
    in place, and a live path command names the same few again and again (its arclength table is
    ~5 ms of NumPy)."""
    return make(size_m).with_backend(backend)


def _points(table, key: str):
    """A list of [x, y] pairs from `table[key]`, reported against the key when malformed."""
    table.used.add(key)
    if key not in table.data:
        table.problem(None, f"missing required key '{key}'")
        return None
    raw = table.data[key]
    ok = isinstance(raw, list) and all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                    and abs(x) <= MAX_PATH_M for x in p) for p in raw)
    if not ok:
        table.problem(key, f"must be a list of [x, y] pairs of numbers (metres, within ±{MAX_PATH_M:g})")
        return None
    return np.array(raw, dtype=float).reshape(-1, 2)


def load_path_file(file) -> BodyPath:
    """A BodyPath from a TOML path file (schema in docs/paths.md); errors name file, line and key."""
    from ..config.schema import Source

    src = Source.load(Path(file))
    root = src.root()
    kind = root.text("kind", "catmull_rom", choices=KINDS)
    closed = root.flag("closed", False)
    anchor = root.text("anchor", "start", choices=("start", "none"))
    pts = _points(root, "points")
    speed_const = root.num("speed_mps", None, lo=0.0, hi=MAX_SPEED_MPS)
    rows = []  # (index, s_m or None, from_end_m or None, v_mps)
    if "speed" in root:
        for i, row in enumerate(root.tables("speed")):
            if ("s_m" in row) == ("from_end_m" in row):
                row.problem(None, "give exactly one of s_m (from the start) or from_end_m (before the end)")
            s_m, s_end = row.num("s_m", None, lo=0.0), row.num("from_end_m", None, lo=0.0)
            rows.append((i, s_m, s_end, row.num("v_mps", lo=0.0, hi=MAX_SPEED_MPS)))
            row.done()
    root.done()
    if pts is not None:
        n_min = 3 if closed else 2
        if len(pts) < n_min:
            root.problem("points", f"a {'closed' if closed else 'open'} path needs at least {n_min} points, "
                                   f"got {len(pts)}")
        elif np.any(np.all(np.diff(pts, axis=0) == 0, axis=1)):
            root.problem("points", "two consecutive points coincide")
    if speed_const is not None and rows:
        root.problem("speed", "give speed_mps or [[speed]] keys, not both")
    src.raise_if_any()
    assert kind is not None and closed is not None          # (raise_if_any raised on a problem)
    try:
        spline = Spline(pts, kind, closed=closed)
        if anchor == "start":
            spline = _anchored(spline)
        length = ArcLength(spline).length
    except PodaError as e:
        src.problem(("points",), str(e))
        src.raise_if_any()
    keys: list[tuple[float, float | None]] | None = None
    if rows:
        keys = []
        for i, s_m, s_end, v in rows:
            where = ("speed", i, "s_m" if s_m is not None else "from_end_m")
            s_key = s_m if s_m is not None else length - (s_end or 0.0)
            if s_key < 0 or s_key > length or (closed and s_key >= length):
                src.problem(where, f"outside the path, whose length is {length:.6g} m")
            elif keys and s_key <= keys[-1][0]:
                src.problem(where, f"key at s = {s_key:.6g} m is not after the previous key "
                                   f"(s = {keys[-1][0]:.6g} m)")
            keys.append((s_key, v))
    src.raise_if_any()
    return BodyPath(spline, speed_mps=speed_const, speed_keys=keys, name=str(file))


def _anchored(spline: Spline) -> Spline:
    """The same curve moved rigidly so that it starts at the origin heading +x."""
    p0, d0 = spline.value(0.0), spline.d1(0.0)
    if not np.linalg.norm(d0) > 0:
        raise PodaError("the path has no direction at its start")
    c, s = d0 / np.linalg.norm(d0)
    rot = np.array([[c, s], [-s, c]])  # rotates the start direction onto +x
    return Spline((spline.points - p0) @ rot.T, spline.kind, closed=spline.closed)
