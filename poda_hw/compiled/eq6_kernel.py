"""One step of eq. 6 with centre angles — Δθ = J⁺Δx + (I − J⁺J)z, z = −½∇H — compiled: the body the
leg kernels (3-D foot task) and the connector kernels (6-D pose task) both call, step for step the rules
of `ik.ik_step`: damped least squares λ² = (1 − (σ/ε)²)λ_max² below the smallest singular value ε,
joints that would cross a limit locked there and the step solved again, the final step clipped.

Tables and workspaces (no allocation inside): jt (≥ n, 8) per joint a, d, θ, cos α, sin α, lower,
upper, prismatic (only the limits are read here); J (≥ n, m) the Jacobian's rows per joint (eq. 3);
q, cen, gain, dq, free, dql, zf, x, y (≥ n,), dx and v (≥ m,); G, W, Lw (≥ k, ≥ k), k = min(m, n).
"""

from __future__ import annotations

import numpy as np

from ..limb.ik import DAMPING_EPS, DAMPING_MAX
from .backend import jit
from .small_linalg import chol_solve, cholesky, min_eig


@jit(inline=True)
def _damping(G, k, eps, lam_max, W, Lw):
    """λ for the Gram matrix G (k, k) — 0 when its smallest singular value σ ≥ ε, which G − ε²I positive
    definite shows, else √(1 − (σ/ε)²)·λ_max — and Lw (k, k) the Cholesky factor of G + λ²I."""
    lam = 0.0
    if not cholesky(G, k, eps * eps, Lw):
        sigma = np.sqrt(max(min_eig(G, k, W), 0.0))
        lam = 0.0 if sigma >= eps else np.sqrt(1.0 - (sigma / eps) ** 2) * lam_max
    cholesky(G, k, -lam * lam, Lw)
    return lam


@jit(inline=True)
def ik_step(n, m, jt, J, q, dx, cen, gain, use_gains, scale, factor, dq, free, dql, zf, v, x, y, G, W, Lw):
    """dq (n,) for the task dx (m,) from q (n,), within the limits; free (n,) False where a joint was
    locked; gains (the null-space pull to cen) only when use_gains. scale the chain's reach (m), factor
    the damping's (ik_step's damping_factor). J⁺ = Jfᵀ(Jf Jfᵀ + λ²I)⁻¹ (n ≥ m) or (JfᵀJf + λ²I)⁻¹Jfᵀ.
    Returns λ."""
    eps = DAMPING_EPS * scale
    lam_max = DAMPING_MAX * scale * factor
    for i in range(n):
        free[i] = True
        dql[i] = 0.0
    wide = n >= m
    lam = 0.0
    for _ in range(n + 1):
        for i in range(n):                 # z = −½∇H on the free joints
            zf[i] = -(gain[i] if use_gains else 0.0) * (q[i] - cen[i]) if free[i] else 0.0
        # G = Jf Jfᵀ (m × m) or Jfᵀ Jf (n × n); each branch passes its own size on (a constant m inlined)
        if wide:
            for r in range(m):
                for c in range(r + 1):
                    s = 0.0
                    for i in range(n):
                        if free[i]:
                            s += J[i, r] * J[i, c]
                    G[r, c] = s
                    G[c, r] = s
            lam = _damping(G, m, eps, lam_max, W, Lw)
        else:
            for r in range(n):
                for c in range(r + 1):
                    s = 0.0
                    if free[r] and free[c]:
                        for i in range(m):
                            s += J[r, i] * J[c, i]
                    G[r, c] = s
                    G[c, r] = s
            lam = _damping(G, n, eps, lam_max, W, Lw)
        for r in range(m):                 # v = (dx − J dq_locked) − Jf z
            s = dx[r]
            for i in range(n):
                s -= J[i, r] * (dql[i] + zf[i])
            v[r] = s
        if wide:                           # dq = dq_locked + z + Jfᵀ (G + λ²I)⁻¹ v
            chol_solve(Lw, m, v, x)
            for i in range(n):
                dq[i] = dql[i] + zf[i]
                if free[i]:
                    s = 0.0
                    for r in range(m):
                        s += J[i, r] * x[r]
                    dq[i] += s
        else:                              # dq = dq_locked + z + (G + λ²I)⁻¹ Jfᵀ v
            for i in range(n):
                s = 0.0
                if free[i]:
                    for r in range(m):
                        s += J[i, r] * v[r]
                y[i] = s
            chol_solve(Lw, n, y, x)
            for i in range(n):
                dq[i] = dql[i] + zf[i] + x[i]
        crossed = False                    # lock every free joint dq takes past a limit, at that limit
        for i in range(n):
            qn = q[i] + dq[i]
            lo, hi = jt[i, 5], jt[i, 6]
            if free[i] and (qn < lo or qn > hi):
                dql[i] = min(max(qn, lo), hi) - q[i]
                free[i] = False
                crossed = True
        if not crossed:
            break
    for i in range(n):
        dq[i] = min(max(q[i] + dq[i], jt[i, 5]), jt[i, 6]) - q[i]
    return lam
