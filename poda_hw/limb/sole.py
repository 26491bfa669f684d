"""A sole held at an orientation: the foot's orientation task in the null space of its position task.

A leg with a sole (`Chain.sole_m`) stands on a flat foot, not on a point: planted, its sole must lie
flat on the ground, or the figure stands on an edge. The foot's position task (paper eq. 6, J⁺Δx)
takes three of the leg's joints; the end frame's orientation is a second task, solved in the null
space of the first — eq. 6's (I − J⁺J)z with z chosen to cancel the orientation error instead of
descending H (the task-priority form of the same equation; Nakamura, Hanafusa & Yoshikawa 1987):

    Δθ = J⁺Δx + N (J_o N)⁺ (e_o − J_o J⁺Δx),   N = I − J⁺J

J (3, n) the foot position's rows of eq. 3's Jacobian, J_o (3, n) its angular rows, Δx the position
error and e_o the rotation vector from the end frame's orientation to the wanted one (both in the
chain's parent frame). Iterated from the foot solver's angles, each step within the joint limits,
many frames at once. A
six-joint leg (the biped's) has three joints beyond its foot: the orientation takes all three, so
position and orientation are both met exactly; with fewer, the orientation is met as well as the
position allows (least squares in the null space), the position first.
"""

from __future__ import annotations

import numpy as np

from .kinematics import Chain, link_transform

#: iterations of the prioritised step per call (Newton's: quadratic near the solution)
SOLE_ITERATIONS = 4
#: stop once the orientation error (rad) and the position error (m) are both under these
SOLE_TOL_RAD = 1e-9
SOLE_TOL_M = 1e-9
#: singular values under this fraction of the largest count as zero in the step's pseudoinverses (the
#: any-rank pseudoinverse of poda_hw.limb.pseudoinverse, here NumPy's, batched over frames)
RCOND = 1e-6


def prioritised_step(J: np.ndarray, dx: np.ndarray, e_o: np.ndarray) -> np.ndarray:
    """(..., n) Δθ = J_p⁺Δx + N (J_o N)⁺ (e_o − J_o J_p⁺Δx), N = I − J_p⁺J_p, for Jacobians J (..., 6, n)
    (rows 0–2 position, 3–5 orientation), position errors dx (..., 3) m and orientation errors e_o
    (..., 3) rad; batched over the leading axes."""
    Jp, Jo = J[..., :3, :], J[..., 3:, :]
    Jp_pinv = np.linalg.pinv(Jp, rcond=RCOND)
    first = np.einsum("...ij,...j->...i", Jp_pinv, dx)
    N = np.eye(J.shape[-1]) - Jp_pinv @ Jp
    second = np.linalg.pinv(Jo @ N, rcond=RCOND)
    return first + np.einsum("...ij,...jk,...k->...i", N, second, e_o - np.einsum("...ij,...j->...i", Jo, first))


def frames_many(chain: Chain, q: np.ndarray) -> np.ndarray:
    """(m, n + 1, 4, 4) `chain.frames` at joint vectors q (m, n)."""
    a, alpha, d, theta = chain.dh.T
    A = link_transform(a, alpha, d + np.where(chain.prismatic, q, 0.0), theta + np.where(chain.prismatic, 0.0, q))
    F = np.empty((len(q), chain.n + 1, 4, 4))
    F[:, 0] = chain.base
    for i in range(chain.n):
        F[:, i + 1] = F[:, i] @ A[:, i]
    return F


def jacobian_many(chain: Chain, F: np.ndarray) -> np.ndarray:
    """(m, 6, n) `chain.jacobian` from its frames F (m, n + 1, 4, 4)."""
    z, p, pe = F[:, :-1, :3, 2], F[:, :-1, :3, 3], F[:, -1:, :3, 3]
    lin = np.where(chain.prismatic[:, None], z, np.cross(z, pe - p))
    ang = np.where(chain.prismatic[:, None], 0.0, z)
    return np.concatenate([lin, ang], axis=2).swapaxes(1, 2)


def rotation_error(R: np.ndarray) -> np.ndarray:
    """(m, 3) the rotation vectors (rad) of rotations R (m, 3, 3) under π (`ik.rotation_log`, batched:
    the skew part over 2 sin(angle), times the angle; below 1e-7 rad the skew part's half)."""
    skew = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    angle = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    small = angle < 1e-7
    scale = np.where(small, 0.5, angle / (2.0 * np.sin(np.where(small, 1.0, angle))))
    return skew * scale[:, None]


def hold_sole(chain: Chain, q: np.ndarray, target_m: np.ndarray, R_want: np.ndarray,
              iterations: int = SOLE_ITERATIONS) -> tuple[np.ndarray, np.ndarray]:
    """(q (m, n), orientation errors (m,) rad): `chain`'s angles from q (m, n) with its end point at
    target_m (m, 3) and its end frame's orientation R_want (m, 3, 3), both in the parent frame (module
    doc), the joints kept within their limits; m independent problems at once."""
    q = np.array(q, dtype=float)
    target_m = np.asarray(target_m, dtype=float)
    for _ in range(iterations):
        F = frames_many(chain, q)
        dx = target_m - F[:, -1, :3, 3]
        e_o = rotation_error(R_want @ F[:, -1, :3, :3].swapaxes(1, 2))
        if np.abs(e_o).max() < SOLE_TOL_RAD and np.abs(dx).max() < SOLE_TOL_M:
            break
        q = np.clip(q + prioritised_step(jacobian_many(chain, F), dx, e_o), chain.lower, chain.upper)
    F = frames_many(chain, q)
    return q, np.linalg.norm(rotation_error(R_want @ F[:, -1, :3, :3].swapaxes(1, 2)), axis=1)
