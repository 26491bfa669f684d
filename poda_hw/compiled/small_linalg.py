"""Small dense symmetric linear algebra for the compiled IK (k × k, k ≤ 6, in preallocated workspaces):
the Cholesky factor and solve of the damped Gram matrix of eq. 6, its smallest eigenvalue, and a
symmetric matrix's eigenvectors (the sole task's pseudoinverses, `sole_kernels`)."""

from __future__ import annotations

import numpy as np

from .backend import jit

#: the Jacobi solver's sweep cap (it stops as soon as the off-diagonal part is negligible; 12, the legs'
#: solver's before the two were one: with it every frame of tests/test_golden.py is as before)
JACOBI_SWEEPS = 12


@jit(inline=True)
def cholesky(A, k, shift, L):
    """L (k, k) lower with L Lᵀ = A − shift·I for A (k, k); False if that is not positive definite
    (a non-positive pivot is then stored as 0, so a locked joint's empty row solves to 0)."""
    pd = True
    for r in range(k):
        for c in range(r + 1):
            s = A[r, c] - (shift if r == c else 0.0)
            for m in range(c):
                s -= L[r, m] * L[c, m]
            if r == c:
                if s > 0.0:
                    L[r, r] = np.sqrt(s)
                else:
                    L[r, r] = 0.0
                    pd = False
            else:
                L[r, c] = s / L[c, c] if L[c, c] > 0.0 else 0.0
    return pd


@jit(inline=True)
def chol_solve(L, k, b, x):
    """x (k,) = (L Lᵀ)⁻¹ b for the factor L (k, k) of `cholesky` and b (k,)."""
    for r in range(k):
        s = b[r]
        for m in range(r):
            s -= L[r, m] * x[m]
        x[r] = s / L[r, r] if L[r, r] > 0.0 else 0.0
    for r in range(k - 1, -1, -1):
        s = x[r]
        for m in range(r + 1, k):
            s -= L[m, r] * x[m]
        x[r] = s / L[r, r] if L[r, r] > 0.0 else 0.0


@jit(inline=True)
def jacobi(W, k, V, vectors):
    """Diagonalise the symmetric W (k, k) in place by cyclic Jacobi rotations (W ← Pᵀ W P, up to
    JACOBI_SWEEPS sweeps, until the off-diagonal part is negligible): its diagonal then holds the
    eigenvalues; when `vectors`, V (k, k) is set to the eigenvectors (columns, V W Vᵀ the input)."""
    if vectors:
        for r in range(k):
            for c in range(k):
                V[r, c] = 1.0 if r == c else 0.0
    for _ in range(JACOBI_SWEEPS):
        off = 0.0
        diag = 0.0
        for r in range(k):
            diag += W[r, r] * W[r, r]
            for c in range(r + 1, k):
                off += W[r, c] * W[r, c]
        if off <= 1e-34 * diag:
            break
        for r in range(k):
            for c in range(r + 1, k):
                if W[r, c] == 0.0:
                    continue
                th = (W[c, c] - W[r, r]) / (2.0 * W[r, c])
                tt = (1.0 if th >= 0 else -1.0) / (abs(th) + np.sqrt(th * th + 1.0))
                cs = 1.0 / np.sqrt(tt * tt + 1.0)
                sn = tt * cs
                for m in range(k):          # W ← Pᵀ W P, P the rotation in the (r, c) plane
                    wr, wc = W[m, r], W[m, c]
                    W[m, r] = cs * wr - sn * wc
                    W[m, c] = sn * wr + cs * wc
                for m in range(k):
                    wr, wc = W[r, m], W[c, m]
                    W[r, m] = cs * wr - sn * wc
                    W[c, m] = sn * wr + cs * wc
                W[r, c] = 0.0
                W[c, r] = 0.0
                if vectors:
                    for m in range(k):      # V ← V P
                        vr, vc = V[m, r], V[m, c]
                        V[m, r] = cs * vr - sn * vc
                        V[m, c] = sn * vr + cs * vc


@jit
def min_eig(G, k, W):
    """Smallest eigenvalue of the symmetric G (k, k) by `jacobi` in the scratch W (k, k)."""
    for r in range(k):
        for c in range(k):
            W[r, c] = G[r, c]
    jacobi(W, k, W, False)
    e = W[0, 0]
    for r in range(1, k):
        e = min(e, W[r, r])
    return e
