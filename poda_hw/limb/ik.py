"""Pseudoinverse inverse kinematics with centre angles (paper eq. 1, 6 and the centre-angle H).

One step solves Δθ = J⁺Δx + (I − J⁺J)z (eq. 6) with z = −½∇H, H = Σ αᵢ(θᵢ − θcᵢ)²: the null-space
term pulls each joint toward its centre angle θc with its gain α ∈ [0, 1] (a gain of 1 would remove
the whole offset in one step were the task not in the way) without moving the end to first order.

Singularities: J⁺ is the damped least-squares inverse Jᵀ(JJᵀ + λ²I)⁻¹ with λ² = (1 − (σ/ε)²)λ_max²
when the smallest singular value σ drops below ε, and λ = 0 otherwise (exactly eq. 6 away from
singularities). ε and λ_max scale with the chain's reach, so a stretched leg asked to go further gets
bounded steps, never a jump.

Joint limits: a step never moves a joint past a limit. A joint whose step would cross its limit is
moved onto the limit and locked (its Jacobian column dropped), and the step is solved again with the
remaining joints, so the task is still met where they can meet it. The caller learns which joints
were locked from `return_info=True` (`IKInfo.locked`) and from the residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kinematics import Chain
from .pseudoinverse import damped_pinv

#: singular-value threshold ε and maximum damping λ_max, as fractions of the chain's reach
DAMPING_EPS = 0.05
DAMPING_MAX = 0.05
#: the largest task step solve_ik takes per iteration: a fraction of the reach, and radians
MAX_STEP = 0.1
MAX_ROTATION_STEP = 0.3


@dataclass(frozen=True)
class IKInfo:
    """What an IK call did: `locked` (n,) joints held at a limit; `iterations`; `damping` λ used."""

    locked: np.ndarray
    iterations: int = 1
    damping: float = 0.0


def _damping(G: np.ndarray, eps: np.ndarray, lam_max: np.ndarray) -> np.ndarray:
    """λ (G,) for Gram matrices G (G, k, k) (J Jᵀ or JᵀJ): 0 where the smallest singular value
    σ ≥ ε (G,), else √(1 − (σ/ε)²)·λ_max."""
    sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(G)[:, 0], 0.0))
    return np.where(sigma >= eps, 0.0, np.sqrt(np.maximum(1.0 - (sigma / eps) ** 2, 0.0)) * lam_max)


def step_batch(J, q, dx, lower, upper, centers, gains, scale, factor):
    """One step of eq. 6 for G chains of n joints at once (see module doc): Jacobians J (G, m, n),
    joints q, limits lower/upper, centre angles and gains (G, n), task steps dx (G, m), reach scale (m)
    and damping factor (G,). Returns dq (G, n), locked (G, n) bool, λ (G,)."""
    Gn, m, n = J.shape
    z = -gains * (q - centers)                      # −½∇H
    eps, lam_max = DAMPING_EPS * scale, DAMPING_MAX * scale * factor
    free = np.ones((Gn, n), dtype=bool)
    dq_locked = np.zeros((Gn, n))
    for _ in range(n + 1):
        Jf = J * free[:, None, :]
        Jft = Jf.swapaxes(1, 2)
        gram = Jf @ Jft if m <= n else Jft @ Jf
        lam = _damping(gram, eps, lam_max)
        Jp = damped_pinv(Jf, lam, gram)             # (G, n, m), zero rows for locked joints
        zf = z * free
        task = (Jp @ (dx - (J @ dq_locked[..., None])[..., 0])[..., None])[..., 0]
        null = zf - (Jp @ (Jf @ zf[..., None]))[..., 0]     # (I − J⁺J) z on the free joints
        dq = dq_locked + task + null
        q_new = q + dq
        crossing = free & ((q_new < lower) | (q_new > upper))
        if not crossing.any():
            break
        dq_locked = np.where(crossing, np.clip(q_new, lower, upper) - q, dq_locked)
        free &= ~crossing
    return np.clip(q + dq, lower, upper) - q, ~free, lam


def ik_step(chain: Chain, q, dx, centers=None, gains=None, *, damping_factor: float = 1.0,
            jacobian=None, return_info: bool = False):
    """One step of eq. 6: dq (n,) for a task step dx — (3,) end position or (6,) position and rotation
    vector — in the chain's parent frame, respecting joint limits (see module doc; `step_batch` for
    one chain). `damping_factor` scales λ_max (solve_ik lowers it as the error vanishes, so
    convergence stays quadratic); `jacobian` may pass chain.jacobian(q) when the caller has it."""
    q = np.asarray(q, dtype=float)
    dx = np.asarray(dx, dtype=float)
    m = dx.shape[0]
    if dx.shape not in ((3,), (6,)):
        raise ValueError(f"dx must have shape (3,) or (6,), got {dx.shape}")
    J = (chain.jacobian(q) if jacobian is None else jacobian)[:m]
    centers = chain.center if centers is None else np.asarray(centers, dtype=float)
    gains = chain.gain if gains is None else np.asarray(gains, dtype=float)
    one = np.array([max(chain.reach(), 1e-9)]), np.array([float(damping_factor)])
    dq, locked, lam = step_batch(J[None], q[None], dx[None], chain.lower[None], chain.upper[None],
                                 centers[None], gains[None], *one)
    if return_info:
        return dq[0], IKInfo(locked=locked[0], damping=float(lam[0]))
    return dq[0]


def axis_angle(R) -> tuple[float, float, float, float]:
    """(x, y, z, angle): the unit axis and the angle (rad, in [0, π]) of a (3, 3) rotation matrix R
    (an array or nested lists), in scalar code (it is on the per-frame path). The axis is the skew part
    of R over 2 sin(angle), or near π (where that vanishes) the square roots of its symmetric diagonal,
    signed by the largest's row; (0, 0, 0) below an angle of 1e-12, where it is undefined."""
    if isinstance(R, np.ndarray):
        R = R.tolist()
    cos = min(max((R[0][0] + R[1][1] + R[2][2] - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(cos)
    if angle > math.pi - 1e-5:
        axis = [math.sqrt(max((R[i][i] + 1.0) / 2.0, 0.0)) for i in range(3)]
        k = max(range(3), key=axis.__getitem__)
        axis = [-a if R[k][i] + R[i][k] < 0.0 else a for i, a in enumerate(axis)]
        n = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
        return axis[0] / n, axis[1] / n, axis[2] / n, angle
    if angle <= 1e-12:
        return 0.0, 0.0, 0.0, angle
    f = 1.0 / (2.0 * math.sin(angle))
    return (R[2][1] - R[1][2]) * f, (R[0][2] - R[2][0]) * f, (R[1][0] - R[0][1]) * f, angle


def rotation_log(R) -> np.ndarray:
    """(3,) rotation vector (axis × angle, rad) of a (3, 3) rotation matrix (`axis_angle`; below 1e-7
    rad half the skew part, its first-order value)."""
    R = np.asarray(R, dtype=float)
    x, y, z, angle = axis_angle(R)
    if angle < 1e-7:
        return 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return angle * np.array([x, y, z])


def task_error(chain: Chain, q, target) -> np.ndarray:
    """Target minus current: (3,) for a (3,) position target, (6,) position and rotation vector for a
    (4, 4) pose target; in the chain's parent frame."""
    T = chain.forward(q)
    target = np.asarray(target, dtype=float)
    if target.shape == (3,):
        return target - T[:3, 3]
    if target.shape == (4, 4):
        return np.concatenate([target[:3, 3] - T[:3, 3], rotation_log(target[:3, :3] @ T[:3, :3].T)])
    raise ValueError(f"target must be a (3,) position or a (4, 4) pose, got shape {target.shape}")


def _descend(chain: Chain, target, q, centers, gains, tol: float, max_iter: int):
    """Iterate ik_step from q; stop at tol, after max_iter, or when progress stalls."""
    max_step = MAX_STEP * max(chain.reach(), 1e-9)
    info = IKInfo(locked=np.zeros(chain.n, dtype=bool))
    e = task_error(chain, q, target)
    best = np.inf
    stalled = it = 0
    while it < max_iter and np.linalg.norm(e) > tol:
        it += 1
        shrink = min(1.0, max_step / max(float(np.linalg.norm(e[:3])), 1e-300),
                     MAX_ROTATION_STEP / max(float(np.linalg.norm(e[3:])), 1e-300))
        # damping fades with the error: bounded steps far away, quadratic convergence close in
        factor = min(1.0, float(np.linalg.norm(e)) / max_step)
        dq, info = ik_step(chain, q, e * shrink, centers, gains, damping_factor=factor, return_info=True)
        q = q + dq
        e = task_error(chain, q, target)
        r = float(np.linalg.norm(e))
        stalled = stalled + 1 if r > 0.999 * best else 0
        best = min(best, r)
        if stalled >= 15:
            break
    return q, float(np.linalg.norm(e)), IKInfo(locked=info.locked, iterations=it, damping=info.damping)


def solve_ik(chain: Chain, target, q0, centers=None, gains=None, tol: float = 1e-6,
             max_iter: int = 100, *, restarts: int = 8, return_info: bool = False):
    """Iterate ik_step toward a (3,) position or (4, 4) pose target in the chain's parent frame.

    Starts from q0; if that descent stalls above tol (a local minimum of the residual: a folded or
    limit-locked configuration), it restarts up to `restarts` times from seeds drawn deterministically
    within the joint limits, each with its own max_iter, and keeps the best. Returns (q, residual):
    the residual is the norm of `task_error` (m; for poses the rotation part is in rad). With
    return_info=True returns (q, residual, IKInfo) — `locked` the joints at a limit at the end.
    """
    q0 = chain.clip(np.asarray(q0, dtype=float))
    best = _descend(chain, target, q0, centers, gains, tol, max_iter)
    if best[1] > tol and restarts > 0:
        rng = np.random.default_rng(0)
        lo = np.where(np.isfinite(chain.lower), chain.lower, q0 - np.pi)
        hi = np.where(np.isfinite(chain.upper), chain.upper, q0 + np.pi)
        for _ in range(restarts):
            trial = _descend(chain, target, rng.uniform(lo, hi), centers, gains, tol, max_iter)
            if trial[1] < best[1]:
                best = trial
            if best[1] <= tol:
                break
    q, residual, info = best
    return (q, residual, info) if return_info else (q, residual)
