"""Forward kinematics (eq. 1) and the Jacobian (eq. 3) of one serial chain, compiled: the body the leg
kernels and the connector kernels both call.

Tables: jt (≥ n, 8) per joint a, d, θ, cos α, sin α, lower, upper, prismatic (1/0) — the DH row
(a, α, d, θ) of `kinematics.link_transform` with α's cosine and sine precomputed; base (4, 4) the
chain's base in its parent frame. Outputs go to preallocated arrays (no allocation inside).
"""

from __future__ import annotations

import numpy as np

from .backend import jit


@jit(inline=True)
def _turn(r0, r1, r2, ct, st, ca, sa):
    """One row of R·A's rotation, A's columns n = (cθ, sθ, 0), o = (−cα sθ, cα cθ, sα),
    a = (sα sθ, −sα cθ, cα): the row's (n, o, a) from the row (r0, r1, r2) of R."""
    return r0 * ct + r1 * st, (r1 * ct - r0 * st) * ca + r2 * sa, (r0 * st - r1 * ct) * sa + r2 * ca


@jit(inline=True)
def forward(n, q, jt, base, z, p):
    """Joint axes z (n, 3) and origins p (n + 1, 3) in the parent frame at joints q (n,), p[n] the end
    (eq. 1); returns the end's rotation as its rows (r00, r01, r02, r10, …, r22). The running frame is
    kept in scalars (registers)."""
    r00, r01, r02, px = base[0, 0], base[0, 1], base[0, 2], base[0, 3]
    r10, r11, r12, py = base[1, 0], base[1, 1], base[1, 2], base[1, 3]
    r20, r21, r22, pz = base[2, 0], base[2, 1], base[2, 2], base[2, 3]
    for i in range(n):
        a, d, theta, ca, sa = jt[i, 0], jt[i, 1], jt[i, 2], jt[i, 3], jt[i, 4]
        if jt[i, 7] != 0.0:
            d += q[i]
        else:
            theta += q[i]
        z[i, 0], z[i, 1], z[i, 2] = r02, r12, r22
        p[i, 0], p[i, 1], p[i, 2] = px, py, pz
        ct, st = np.cos(theta), np.sin(theta)
        # R·A, p ← p + R (a cθ, a sθ, d)
        n0, o0, a0 = _turn(r00, r01, r02, ct, st, ca, sa)
        n1, o1, a1 = _turn(r10, r11, r12, ct, st, ca, sa)
        n2, o2, a2 = _turn(r20, r21, r22, ct, st, ca, sa)
        px += n0 * a + r02 * d
        py += n1 * a + r12 * d
        pz += n2 * a + r22 * d
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = n0, o0, a0, n1, o1, a1, n2, o2, a2
    p[n, 0], p[n, 1], p[n, 2] = px, py, pz
    return r00, r01, r02, r10, r11, r12, r20, r21, r22


@jit(inline=True)
def jacobian(n, jt, z, p, J):
    """J (n, m) from `forward`'s z and p: row i the end's linear velocity (columns 0–2) and, for m = 6,
    angular velocity (3–5) per unit rate of joint i (eq. 3)."""
    angular = J.shape[1] >= 6
    for i in range(n):
        if jt[i, 7] != 0.0:
            J[i, 0], J[i, 1], J[i, 2] = z[i, 0], z[i, 1], z[i, 2]
            if angular:
                J[i, 3], J[i, 4], J[i, 5] = 0.0, 0.0, 0.0
        else:
            dx, dy, dz = p[n, 0] - p[i, 0], p[n, 1] - p[i, 1], p[n, 2] - p[i, 2]
            J[i, 0] = z[i, 1] * dz - z[i, 2] * dy
            J[i, 1] = z[i, 2] * dx - z[i, 0] * dz
            J[i, 2] = z[i, 0] * dy - z[i, 1] * dx
            if angular:
                J[i, 3], J[i, 4], J[i, 5] = z[i, 0], z[i, 1], z[i, 2]
