"""Chains that are neither legs nor connectors (the PODA animal's neck) pointing their ends at a world
point: `Engine.look_at`.

The task is two-dimensional: the target's direction seen from the chain's end, n = Rᵀ(x − p)/|x − p|,
should lie along the end's pointing axis a (the end frame's axis that at the centre angles points most
along the chain, from its base to its end); the error e = (n·u, n·v), u and v the end frame's other two
axes, has the Jacobian (`pointing_jacobian`)

    ∂n/∂q_j = (I − n nᵀ)/|x − p| · ∂t/∂q_j,   ∂t/∂q_j = −Rᵀ (ω_j × (x − o_j))   (rotary, axis ω_j at o_j)
                                              ∂t/∂q_j = −Rᵀ ω_j                  (prismatic)

with everything in the chain's parent frame. Each frame a few steps of eq. 6 (pseudoinverse, centre
angles in the null space: `poda_hw.limb.ik.step_batch`) solve the pointing from the frame before; the
frame's change is then scaled down so that no joint moves faster than its speed limit, so the head
turns smoothly toward a target that jumps. Released (no target), the chain goes back to its centre
angles at the same limits.
"""

from __future__ import annotations

import numpy as np

from ..figure.model import Figure
from ..limb.ik import step_batch
from ..limb.kinematics import Chain

#: eq. 6 steps per frame toward the target
AIM_STEPS_PER_FRAME = 3
#: the pointing's damping scale (rad): the task is an angle
AIM_SCALE_RAD = 1.0


def pointing_axis(chain: Chain) -> int:
    """The index (0 x, 1 y, 2 z) of the end frame's axis that at the centre angles points most along
    the chain (from its base to its end), and its sign, as ±(index + 1)."""
    F = chain.frames(chain.clip(chain.center))
    along = F[-1][:3, 3] - F[0][:3, 3]
    along = along / max(float(np.linalg.norm(along)), 1e-12)
    dots = F[-1][:3, :3].T @ along
    i = int(np.argmax(np.abs(dots)))
    return (i + 1) * (1 if dots[i] >= 0 else -1)


def pointing_error(chain: Chain, q: np.ndarray, x: np.ndarray, axis: int) -> tuple[np.ndarray, float]:
    """(2,) the pointing error at joints q for the target x (3,) in the chain's parent frame, and the
    angle (rad) between the pointing axis and the target's direction."""
    F = chain.forward(q)
    t = F[:3, :3].T @ (x - F[:3, 3])
    n = t / max(float(np.linalg.norm(t)), 1e-12)
    i, s = abs(axis) - 1, np.sign(axis)
    others = [j for j in range(3) if j != i]
    return n[others], float(np.arccos(np.clip(s * n[i], -1.0, 1.0)))


def pointing_jacobian(chain: Chain, q: np.ndarray, x: np.ndarray, axis: int) -> np.ndarray:
    """(2, n) ∂e/∂q of `pointing_error` (module doc)."""
    F = chain.frames(q)
    R, p = F[-1][:3, :3], F[-1][:3, 3]
    t = R.T @ (x - p)
    r = max(float(np.linalg.norm(t)), 1e-12)
    n = t / r
    dt = np.empty((3, chain.n))
    for j in range(chain.n):
        w, o = F[j][:3, 2], F[j][:3, 3]                         # joint j + 1 turns about z_j of frame j
        dt[:, j] = -R.T @ (w if chain.prismatic[j] else np.cross(w, x - o))
    dn = (np.eye(3) - np.outer(n, n)) @ dt / r
    others = [j for j in range(3) if j != abs(axis) - 1]
    return dn[others]


class Aim:
    """The aimed chains of `figure` (not legs, carrying no section) with joint speed limits
    `speed_rad_s` (n_joints,) and `dt_s` per frame: `target` (3,) a world point or None."""

    def __init__(self, figure: Figure, speed_rad_s: np.ndarray, dt_s: float):
        self.figure = figure
        self.chains = [c for c in figure.chains if not c.is_leg and c.child is None]
        self.axes = {c.name: pointing_axis(c) for c in self.chains}
        self.step_max = {c.name: np.asarray(speed_rad_s, float)[figure.slices[c.name]] * dt_s for c in self.chains}
        self.target: np.ndarray | None = None
        #: the aim drives the chains (from the first look-at on; released, it brings them back)
        self.active = False

    def frame(self, q_prev: np.ndarray, q: np.ndarray, sections_in_world: dict[str, np.ndarray]) -> None:
        """Write the aimed chains' joints of one frame into q (n_joints,), each from q_prev (n_joints,),
        with their parent sections' world poses {section: (4, 4)}."""
        for c in self.chains:
            sl = self.figure.slices[c.name]
            q0 = q_prev[sl]
            if self.target is None:
                dq = c.clip(c.center) - q0
            else:
                S = sections_in_world[c.parent]
                x = S[:3, :3].T @ (self.target - S[:3, 3])
                qc = q0.copy()
                for _ in range(AIM_STEPS_PER_FRAME):
                    e, _ = pointing_error(c, qc, x, self.axes[c.name])
                    J = pointing_jacobian(c, qc, x, self.axes[c.name])
                    dq1, _, _ = step_batch(J[None], qc[None], -e[None], c.lower[None], c.upper[None],
                                           c.center[None], c.gain[None], AIM_SCALE_RAD, np.ones(1))
                    qc = qc + dq1[0]
                dq = qc - q0
            lim = self.step_max[c.name]
            over = float(np.max(np.abs(dq) / lim))
            if over > 1.0:
                dq = dq / over
            q[sl] = q0 + dq
