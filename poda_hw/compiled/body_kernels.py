"""Compiled loops of the body model: arclength inversion of a path's spline, the kinematic and dynamic
body recursions over a block of frames, per-leg cycle look-ups (support, the vertical superposition)
and pose assembly.

Each kernel is plain Python over scalars and arrays, marked by `backend.jit`. `kernels(backend)` gives
them compiled (`backend.compile_kernels`, on first use, not with `poda_hw`) for "numba" — the default
when `backend.HAVE_NUMBA` — or, for "numpy", the same functions uncompiled over the same NumPy arrays:
the same numbers (to libm rounding), slower. Each body-model object (`BodyPath`, `Schedule`, the body
models) takes its kernels once, from its own `backend` argument, as `LegSolver` does (tests compare the two).

Packed tables (`BodyPath.tables()`):
- `pt` (6,): closed (1/0), length_m, u_max, n_segments, n_speed_keys, Newton tolerance;
- `co` (n_segments, 4, 2) spline coefficients (`Spline.coeffs`); `ut`, `st` (M + 1,) the arclength
  table (u, s); `gl` (2, 8) Gauss-Legendre nodes and weights on [0, 1];
- `sx`, `sv` (K,) speed keys (s_m, v_mps), padded as numpy's periodic `interp` pads them on closed paths.
Cycles (`Schedule.cycles_window`): `cyc` (L, C, 4) each leg's cycles (t_mid, t_lift, t_touch, t_next)
in time order, `cnt` (L,) how many rows of each leg are real.
"""

from __future__ import annotations

import math
import types

from . import backend as _backend
from .backend import jit
from .sharing import Kernels

#: the schedule's tolerance on times (s), here for its kernels and for `locomotion.schedule`: a time
#: within this of a cycle's edge counts as past it (support from t ≥ t_touch − EPS_S)
EPS_S = 1e-9
_py: dict = {}           # kernel name -> its Python function (the registry of `_jit`, filled at import)


def _jit(fn):
    """`backend.jit`, keeping the Python function for the uncompiled back end."""
    _py[fn.__name__] = fn
    return jit(fn)


def kernels(backend: str | None = None) -> Kernels:
    """The kernels of `backend` ("numba", "numpy", or None: numba when available; `backend.use_numba`),
    by name, and `name` the back end's; compiled on first use of numba."""
    if not _backend.use_numba(backend):
        return _PY
    return Kernels(**{n: globals()[n] for n in _py}, name="numba")


# -- spline and arclength ------------------------------------------------------------------------
@_jit
def _seg(nseg, closed, u):
    """Segment index and local parameter of u (Spline._locate)."""
    if closed:
        u = u % nseg
    else:
        u = min(max(u, 0.0), float(nseg))
    i = min(int(math.floor(u)), nseg - 1)
    return i, u - i


@_jit
def _value(co, closed, u):
    i, t = _seg(co.shape[0], closed, u)
    x = co[i, 0, 0] + t * (co[i, 1, 0] + t * (co[i, 2, 0] + t * co[i, 3, 0]))
    y = co[i, 0, 1] + t * (co[i, 1, 1] + t * (co[i, 2, 1] + t * co[i, 3, 1]))
    return x, y


@_jit
def _d1(co, closed, u):
    i, t = _seg(co.shape[0], closed, u)
    x = co[i, 1, 0] + t * (2.0 * co[i, 2, 0] + t * 3.0 * co[i, 3, 0])
    y = co[i, 1, 1] + t * (2.0 * co[i, 2, 1] + t * 3.0 * co[i, 3, 1])
    return x, y


@_jit
def _d2(co, closed, u):
    i, t = _seg(co.shape[0], closed, u)
    return 2.0 * co[i, 2, 0] + 6.0 * t * co[i, 3, 0], 2.0 * co[i, 2, 1] + 6.0 * t * co[i, 3, 1]


@_jit
def _integrate(co, closed, gl, a, b):
    """∫ |dp/du| du over [a, b], inside one segment, by 8-point Gauss-Legendre (ArcLength._integrate)."""
    h = b - a
    i, ta = _seg(co.shape[0], closed, a)
    c1x, c2x, c3x = co[i, 1, 0], 2.0 * co[i, 2, 0], co[i, 3, 0]
    c1y, c2y, c3y = co[i, 1, 1], 2.0 * co[i, 2, 1], co[i, 3, 1]
    r0 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 0], gl[1, 0])
    r1 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 1], gl[1, 1])
    r2 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 2], gl[1, 2])
    r3 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 3], gl[1, 3])
    r4 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 4], gl[1, 4])
    r5 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 5], gl[1, 5])
    r6 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 6], gl[1, 6])
    r7 = _node(c1x, c2x, c3x, c1y, c2y, c3y, ta + h * gl[0, 7], gl[1, 7])
    return (((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))) * h


@_jit
def _node(c1x, c2x, c3x, c1y, c2y, c3y, t, w):
    """w |dp/du| at local parameter t of a segment (first-derivative coefficients c1, 2 c2, c3)."""
    dx = c1x + t * (c2x + t * 3.0 * c3x)
    dy = c1y + t * (c2y + t * 3.0 * c3y)
    return math.sqrt(dx * dx + dy * dy) * w


@_jit
def _right(xs, n, x):
    """bisect_right over xs[:n]: how many are <= x."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if x < xs[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@_jit
def u_of_s(pt, co, ut, st, gl, s):
    """Spline parameter at arclength s (ArcLength.u_of_s: table bracket, safeguarded Newton)."""
    closed = pt[0] != 0.0
    length = pt[1]
    s = s % length if closed else min(max(s, 0.0), length)
    m = st.shape[0]
    j = min(max(_right(st, m, s) - 1, 0), m - 2)
    lo, hi = ut[j], ut[j + 1]
    ds = st[j + 1] - st[j]
    frac = (s - st[j]) / ds if ds > 0 else 0.0
    u = lo + frac * (hi - lo)
    utol = pt[5] * max(1.0, pt[2])
    for _ in range(60):
        f = st[j] + _integrate(co, closed, gl, ut[j], u) - s
        if f < 0:
            lo = u
        if f > 0:
            hi = u
        dx, dy = _d1(co, closed, u)
        v = math.sqrt(dx * dx + dy * dy)
        u_new = u - (f / v if v > 0 else math.inf)
        if not (u_new > lo and u_new < hi):
            u_new = 0.5 * (lo + hi)
        done = abs(u_new - u) <= utol
        if f != 0:
            u = u_new
        if done or f == 0:
            break
    return u


@_jit
def _interp(xs, fs, x):
    """np.interp(x, xs, fs) for one x."""
    n = xs.shape[0]
    if n == 1 or x < xs[0]:
        return fs[0]
    if x >= xs[n - 1]:
        return fs[n - 1]
    j = _right(xs, n, x) - 1
    slope = (fs[j + 1] - fs[j]) / (xs[j + 1] - xs[j])
    return slope * (x - xs[j]) + fs[j]


@_jit
def profile(pt, sx, sv, s):
    """BodyPath._profile: the speed profile at s, without the stop at an open end."""
    if pt[0] != 0.0:
        return _interp(sx, sv, s % pt[1])
    return _interp(sx, sv, s)


@_jit
def speed(pt, sx, sv, s):
    """BodyPath.speed: zero at and past an open end."""
    if pt[0] == 0.0 and s >= pt[1]:
        return 0.0
    return profile(pt, sx, sv, s)


@_jit
def path_eval(pt, co, ut, st, gl, s, out):
    """For arclengths s (m,): out (m, 6) x, y, unit tangent x, y, heading, curvature."""
    closed = pt[0] != 0.0
    for j in range(s.shape[0]):
        u = u_of_s(pt, co, ut, st, gl, s[j])
        x, y = _value(co, closed, u)
        dx, dy = _d1(co, closed, u)
        ex, ey = _d2(co, closed, u)
        n = math.sqrt(dx * dx + dy * dy)
        tx, ty = dx / n, dy / n
        out[j, 0], out[j, 1], out[j, 2], out[j, 3] = x, y, tx, ty
        out[j, 4] = math.atan2(ty, tx)
        out[j, 5] = (dx * ey - dy * ex) / n ** 3


@_jit
def u_many(pt, co, ut, st, gl, s, out):
    """u_of_s for s (m,) into out (m,)."""
    for j in range(s.shape[0]):
        out[j] = u_of_s(pt, co, ut, st, gl, s[j])


# -- kinematic body ------------------------------------------------------------------------------
@_jit
def kin_advance(pt, sx, sv, s0, dt, out):
    """out (n,): arclengths after 1..n steps of BodyPath.advance (RK2 midpoint) from s0."""
    s = s0
    for j in range(out.shape[0]):
        s_new = s + dt * profile(pt, sx, sv, s + 0.5 * dt * profile(pt, sx, sv, s))
        if pt[0] == 0.0:
            s_new = min(s_new, pt[1])
        s = s_new
        out[j] = s


@_jit
def planar_poses(x, y, z, yaw, pitch, out):
    """out (n, 4, 4): rotation yaw about z then pitch about the rotated y, translation (x, y, z) (n,)."""
    for j in range(out.shape[0]):
        _pose(x[j], y[j], z[j], yaw[j], pitch[j], out[j])


@_jit
def _pose(x, y, z, yaw, pitch, o):
    c, s = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    o[0, 0], o[0, 1], o[0, 2], o[0, 3] = c * cp, -s, c * sp, x
    o[1, 0], o[1, 1], o[1, 2], o[1, 3] = s * cp, c, s * sp, y
    o[2, 0], o[2, 1], o[2, 2], o[2, 3] = -sp, 0.0, cp, z
    o[3, 0], o[3, 1], o[3, 2], o[3, 3] = 0.0, 0.0, 0.0, 1.0


@_jit
def body_poses(p, yaw, heights, height, rear, out):
    """out (n, 4, 4): root poses at p (n, 2), yaw (n,), section heights (n, S) above `height`. With
    two sections (S > 1) the body pitches so that the rear section, rear = (length m, sign) behind
    (sign +1) or ahead (−1) of the root, sits at its height: pitch = sign · asin(Δz / length),
    Δz clipped to ±length/2."""
    for j in range(out.shape[0]):
        pitch = 0.0
        if heights.shape[1] > 1:
            q = (heights[j, 1] - heights[j, 0]) / max(rear[0], 1e-9)
            pitch = math.asin(min(max(q, -0.5), 0.5)) * rear[1]
        _pose(p[j, 0], p[j, 1], height + heights[j, 0], yaw[j], pitch, out[j])


# -- cycles --------------------------------------------------------------------------------------
@_jit
def _find(cyc, cnt, i, t):
    """Row of leg i's cycle containing t (Schedule.cycle_at)."""
    lo, hi = 0, cnt[i]
    x = t + EPS_S
    while lo < hi:
        mid = (lo + hi) // 2
        if x < cyc[i, mid, 0]:
            hi = mid
        else:
            lo = mid + 1
    return max(lo - 1, 0)


@_jit
def support(cyc, cnt, times, sup, push):
    """sup (n, L) on the ground at each time (Schedule.in_support); push (n, L) before lift-off."""
    for j in range(times.shape[0]):
        t = times[j]
        for i in range(cyc.shape[0]):
            r = _find(cyc, cnt, i, t)
            sup[j, i] = t < cyc[i, r, 1] - EPS_S or t >= cyc[i, r, 2] - EPS_S
            push[j, i] = t < cyc[i, r, 1]


@_jit
def _z_cycle(c, t, gs):
    """A leg's vertical contribution at t in cycle c (eq. 12–13, locomotion.dynamics "Vertical"): from
    rest at mid-stance it pushes with a1 for T1, falls with −gs for Tf and restores with a2 for T2,
    back at rest and at its height at the next mid-stance."""
    T1, Tf, T2 = c[1] - c[0], c[2] - c[1], c[3] - c[2]
    a1 = gs * Tf * (Tf + T2) / max(T1 * (T1 + 2 * Tf + T2), 1e-12)
    a2 = (gs * Tf - a1 * T1) / max(T2, 1e-12)
    tau = t - c[0]
    if tau < T1:
        return 0.5 * a1 * tau * tau
    z1, v1 = 0.5 * a1 * T1 * T1, a1 * T1
    if tau < T1 + Tf:
        u = tau - T1
        return z1 + v1 * u - 0.5 * gs * u * u
    z2, v2 = z1 + v1 * Tf - 0.5 * gs * Tf * Tf, v1 - gs * Tf
    w = tau - T1 - Tf
    return z2 + v2 * w + 0.5 * a2 * w * w


@_jit
def vertical(cyc, cnt, times, share_g, mean, section, out):
    """out (n, S): each section's superposition of its legs' contributions (each less its mean)."""
    for j in range(times.shape[0]):
        t = times[j]
        out[j, :] = 0.0
        for i in range(cyc.shape[0]):
            r = _find(cyc, cnt, i, t)
            out[j, section[i]] += _z_cycle(cyc[i, r], t, share_g[i]) - mean[i]


# -- dynamic body: horizontal (eq. 14–15) and yaw ------------------------------------------------
@_jit
def translate(pt, co, ut, st, gl, sx, sv, state, sup, push, f_max, prm, out_p, out_v, out_s, out_h):
    """The horizontal recursion (eq. 14–15, locomotion.dynamics "Horizontal") over frames with support
    sup and push (n, L).

    state (6,) px, py, vx, vy, s, heading at the first frame, advanced in place; prm (4,) dt, mass,
    path gain, surge fraction. Out: each frame's state before its step, p, v (n, 2), s, heading (n,).
    """
    closed = pt[0] != 0.0
    length = pt[1]
    dt, mass, gain, surge_f = prm[0], prm[1], prm[2], prm[3]
    px, py, vx, vy, s, hd = state[0], state[1], state[2], state[3], state[4], state[5]
    L = f_max.shape[0]
    # an open path's end: the desired speed no more than the body can brake from (half the legs'
    # force limit) in what is left, so that it stops there instead of overshooting and creeping
    a_brake = 0.0
    for i in range(L):
        a_brake += 0.5 * f_max[i] / mass
    for j in range(sup.shape[0]):
        out_p[j, 0], out_p[j, 1], out_v[j, 0], out_v[j, 1], out_s[j], out_h[j] = px, py, vx, vy, s, hd
        u = u_of_s(pt, co, ut, st, gl, s)
        X, Y = _value(co, closed, u)
        dx, dy = _d1(co, closed, u)
        n = math.sqrt(dx * dx + dy * dy)
        tx, ty = dx / n, dy / n
        sp = speed(pt, sx, sv, s)
        if not closed:
            sp = min(sp, math.sqrt(2.0 * a_brake * max(length - s, 0.0)))
        ax = (sp * tx + gain * (X - px) - vx) / dt
        ay = (sp * ty + gain * (Y - py) - vy) / dt
        f_sum = 0.0
        any_sup = False
        for i in range(L):
            if sup[j, i]:
                f_sum += f_max[i]
                any_sup = True
        a_cap = f_sum / mass                                           # eq. 14
        n = math.sqrt(ax * ax + ay * ay)
        if n > 1e-12:                                                  # eq. 15
            k = min(n, a_cap) / n
            ax, ay = ax * k, ay * k
        else:
            ax, ay = 0.0, 0.0
        if any_sup:
            vn = math.sqrt(vx * vx + vy * vy)
            if vn > 1e-6:
                hd = math.atan2(vy, vx)
            signed = 0.0
            for i in range(L):
                if sup[j, i]:
                    signed += f_max[i] if push[j, i] else -f_max[i]
            pace = min(1.0, vn / sp) if sp > 1e-9 else 0.0            # standing (an open path's end): none
            surge = pace * surge_f * signed / mass
            ax += surge * math.cos(hd)
            ay += surge * math.sin(hd)
            n = math.sqrt(ax * ax + ay * ay)
            if n > a_cap:
                ax, ay = ax * (a_cap / n), ay * (a_cap / n)
        else:
            ax, ay = 0.0, 0.0
        px, py = px + vx * dt + 0.5 * ax * dt * dt, py + vy * dt + 0.5 * ay * dt * dt
        vx, vy = vx + ax * dt, vy + ay * dt
        s_new = s + (vx * tx + vy * ty) * dt
        s = s_new if closed else min(max(s_new, 0.0), length)
    state[0], state[1], state[2], state[3], state[4], state[5] = px, py, vx, vy, s, hd


@_jit
def _area(c, a, b, alpha):
    """∫ over [a, b] of a leg's yaw acceleration in cycle c: alpha while it pushes, none while it falls,
    −alpha · push / restore while it restores (the σ̈ profile, locomotion.dynamics "Rotation")."""
    push = max(0.0, min(b, c[1]) - max(a, c[0]))
    restore = max(0.0, min(b, c[3]) - max(a, c[2]))
    return alpha * (push - restore * (c[1] - c[0]) / max(c[3] - c[2], 1e-12))


@_jit
def _desired(vel, vbase, k, ys, ref):
    """Desired yaw at frame k unwrapped near the angle ref (rad); ys[2] the last desired yaw. It holds when
    the velocity's heading is more than 90° from ref: a commit's present desired yaw is judged against the
    yaw (a body moving against its facing), the one a period ahead against the present one (a body about
    to reverse) — not against the yaw, which a turn of ωP a period lagging λ behind would put over 90° at
    ωP + λ, dropping the turn's feed-forward (docs/performance.md, "A turning walk's steady state")."""
    i = k - vbase
    if k >= 0:
        if i < 0 or i >= vel.shape[0]:
            raise IndexError("body velocity asked outside the computed frames")
        vx, vy = vel[i, 0], vel[i, 1]
    else:
        vx, vy = 0.0, 0.0
    if math.sqrt(vx * vx + vy * vy) >= 1e-4:
        d = math.atan2(vy, vx)
        # a body moving against its facing (braking, settling at an open path's end) steps back
        # without turning round: the desired yaw holds
        if abs((d - ref + math.pi) % (2 * math.pi) - math.pi) <= 0.5 * math.pi:
            ys[2] = d
    return ref + ((ys[2] - ref + math.pi) % (2 * math.pi) - math.pi)


@_jit
def _round(x):
    """Python's round(x) (half to even) as an int."""
    r = math.floor(x + 0.5)
    if r - x == 0.5 and r % 2 != 0:
        r -= 1
    return int(r)


@_jit
def _commit(cyc, i, r, vel, vbase, dt, ys, alpha, committed):
    """Leg i at its mid-stance commits its 1/L share of the turn: alpha[i] the σ̈ of the paper's rotation
    equation (locomotion.dynamics "Rotation")."""
    c = cyc[i, r]
    L = cyc.shape[0]
    committed[i] = c[0]
    now = _desired(vel, vbase, _round(c[0] / dt), ys, ys[0])
    nxt = _desired(vel, vbase, _round(c[3] / dt), ys, now)
    push, fall, restore = c[1] - c[0], c[2] - c[1], c[3] - c[2]
    alpha[i] = ((nxt - now) + (now - ys[0])) / L / max(push * (0.5 * push + fall + 0.5 * restore), 1e-12)


@_jit
def yaw(cyc, cnt, vel, vbase, j0, dt, ys, alpha, committed, out_yaw, out_omega, out_alpha, out_comm, out_last):
    """The yaw recursion over frames j0 .. j0 + n - 1 (DynamicBody's yaw; locomotion.dynamics "Rotation").

    vel (m, 2) the body's velocity at frames vbase ..; ys (3,) yaw, omega, last desired yaw, alpha and
    committed (L,) each leg's push acceleration and last commit: all advanced in place. Out (n,) and
    (n, L): each frame's state after its commits, before its step.
    """
    L = cyc.shape[0]
    for jj in range(out_yaw.shape[0]):
        j = j0 + jj
        t0, t1 = j * dt, (j + 1) * dt
        impulse = 0.0
        for i in range(L):
            r = _find(cyc, cnt, i, t0)
            if cyc[i, r, 0] > committed[i] + 1e-9:
                _commit(cyc, i, r, vel, vbase, dt, ys, alpha, committed)
            t_next = cyc[i, r, 3]
            if t1 > t_next + 1e-9:
                impulse += _area(cyc[i, r], t0, t_next, alpha[i])
                r2 = _find(cyc, cnt, i, t_next)
                _commit(cyc, i, r2, vel, vbase, dt, ys, alpha, committed)
                impulse += _area(cyc[i, r2], t_next, t1, alpha[i])
            else:
                impulse += _area(cyc[i, r], t0, t1, alpha[i])
        out_yaw[jj], out_omega[jj], out_last[jj] = ys[0], ys[1], ys[2]
        for i in range(L):              # (not out_alpha[jj, :] = alpha: see leg_kernels._track)
            out_alpha[jj, i] = alpha[i]
            out_comm[jj, i] = committed[i]
        omega_next = ys[1] + impulse
        ys[0] += 0.5 * (ys[1] + omega_next) * dt
        ys[1] = omega_next


# the uncompiled back end: copies of the kernels that call each other uncompiled, whatever numba did
_py_globals = dict(globals())
_PY = Kernels(**{n: types.FunctionType(f.__code__, _py_globals, n, f.__defaults__)
                               for n, f in _py.items()}, name="numpy")
_py_globals.update({n: getattr(_PY, n) for n in _py})
