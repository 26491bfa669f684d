"""The pseudoinverse J⁺ (paper eq. 4–5) in the three forms the paper discusses.

- `pinv_full_rank(A)`: eq. 5, (AᵀA)⁻¹Aᵀ for tall or Aᵀ(AAᵀ)⁻¹ for wide full-rank matrices, by Gaussian
  elimination with partial pivoting (`numpy.linalg.solve`) — no explicit inverse.
- `pinv_greville(A)`: Greville's recursion [paper ref. 4], right at any rank, column by column.
- `pinv(A)`: right at any shape and rank, by the singular value decomposition (the geometric reading
  of [7]); this is the reference the others are tested against.
- `damped_pinv(A, lam)`: Aᵀ(AAᵀ + λ²I)⁻¹, the damped least-squares inverse used near singularities (eq. 6
  in `ik.step_batch`), of one matrix or a stack.
"""

from __future__ import annotations

import numpy as np


def pinv(A, rcond: float | None = None) -> np.ndarray:
    """A⁺ (n, m) of any (m, n) matrix, any rank: V Σ⁺ Uᵀ with singular values below tolerance dropped."""
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return np.zeros(A.shape[::-1])
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    cutoff = (max(A.shape) * np.finfo(float).eps if rcond is None else rcond) * s[0]
    s_inv = np.where(s > cutoff, 1.0 / np.where(s > cutoff, s, 1.0), 0.0)
    return (Vt.T * s_inv) @ U.T


def pinv_full_rank(A) -> np.ndarray:
    """Eq. 5 for a full-rank (m, n) matrix by a linear solve; raises LinAlgError if rank-deficient."""
    A = np.asarray(A, dtype=float)
    m, n = A.shape
    if m <= n:   # r = m < n (or square): Aᵀ (A Aᵀ)⁻¹ = (solve(A Aᵀ, A))ᵀ
        return np.linalg.solve(A @ A.T, A).T
    return np.linalg.solve(A.T @ A, A.T)   # m > n = r: (AᵀA)⁻¹ Aᵀ


def pinv_greville(A, tol: float | None = None) -> np.ndarray:
    """Greville's recursion (1960): build A⁺ one column at a time; right at any rank."""
    A = np.asarray(A, dtype=float)
    m, n = A.shape
    tol = 1e-10 * max(1.0, np.abs(A).max(initial=0.0)) if tol is None else tol
    a = A[:, :1]
    X = a.T / (a.T @ a).item() if np.linalg.norm(a) > tol else np.zeros((1, m))
    for k in range(1, n):
        a = A[:, k:k + 1]
        d = X @ a                               # (k, 1)
        c = a - A[:, :k] @ d                    # (m, 1) component outside the span so far
        if np.linalg.norm(c) > tol:
            b = c.T / (c.T @ c).item()
        else:
            b = (d.T @ X) / (1.0 + (d.T @ d).item())
        X = np.vstack([X - d @ b, b])
    return X


def damped_pinv(A, lam, gram=None) -> np.ndarray:
    """Aᵀ(AAᵀ + λ²I)⁻¹ (..., n, m) of A (..., m, n) by a solve, λ a scalar or (...,) one per matrix of a
    stack; for tall A the equal (AᵀA + λ²I)⁻¹Aᵀ. `gram` may pass AAᵀ (wide) or AᵀA (tall) when the
    caller has it. Equals pinv(A) at λ = 0 for full rank."""
    A = np.asarray(A, dtype=float)
    m, n = A.shape[-2:]
    At = A.swapaxes(-1, -2)
    if gram is None:
        gram = A @ At if m <= n else At @ A
    damped = gram + np.multiply(lam, lam)[..., None, None] * np.eye(min(m, n))
    return np.linalg.solve(damped, A).swapaxes(-1, -2) if m <= n else np.linalg.solve(damped, At)
