"""Denavit–Hartenberg chains: forward kinematics and the Jacobian (paper eq. 1–3).

A chain is mounted on a parent frame (a body section) by a fixed base transform — the hip — and is a
list of DH joints (a, α, d, θ). A rotary joint's variable adds to θ, a prismatic joint's to d. Frame 0
is the base; frame i is the base carried through the first i link transforms; the chain's end (a foot,
a head) is the origin of frame n.
"""

from __future__ import annotations

import numpy as np

ROTARY, PRISMATIC = "R", "P"


def link_transform(a, alpha, d, theta) -> np.ndarray:
    """The paper's link transform ^{i-1}T_i (after eq. 1), broadcast over any leading shape.

    Returns (..., 4, 4): columns n, o, a, p with n = (cθ, sθ, 0), o = (−cα sθ, cα cθ, sα),
    a = (sα sθ, −sα cθ, cα), p = (a cθ, a sθ, d).
    """
    a, alpha, d, theta = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a, alpha, d, theta)))
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    T = np.zeros(a.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = ct, -ca * st, sa * st, a * ct
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st, ca * ct, -sa * ct, a * st
    T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca, d
    T[..., 3, 3] = 1.0
    return T


def pose(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) transform from a translation and roll-pitch-yaw angles (rad): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    T = np.eye(4)
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = xyz
    return T


class Chain:
    """A serial chain of DH joints on a fixed base.

    Attributes: `name`; `n` joints; `dh` (n, 4) rows (a, α, d, θ) in m and rad (θ for a prismatic
    joint and d for a rotary one are fixed offsets); `kinds` one letter per joint ("R"/"P"); `base`
    (4, 4) first frame in the parent; `joint_names` (n,); per-joint `lower`, `upper` limits, `center`
    angles and `gain` in [0, 1] (rad for rotary, m for prismatic).
    """

    def __init__(self, dh, kinds: str, base=None, *, name: str = "chain", joint_names=None,
                 lower=None, upper=None, center=None, gain=None, parent: str = "body",
                 child: str | None = None, reference_in_parent=None, child_in_end=None):
        self.dh = np.array(dh, dtype=float).reshape(-1, 4)
        self.n = len(self.dh)
        if len(kinds) != self.n or set(kinds) - {ROTARY, PRISMATIC}:
            raise ValueError(f"kinds must be {self.n} letters of R/P, got {kinds!r}")
        self.kinds = kinds
        self.prismatic = np.array([k == PRISMATIC for k in kinds])
        self.base = np.eye(4) if base is None else np.array(base, dtype=float)
        self.name = name
        self.joint_names = list(joint_names) if joint_names is not None else [f"j{i}" for i in range(self.n)]
        def full(v, fill: float) -> np.ndarray:
            return np.full(self.n, fill) if v is None else np.array(v, dtype=float).reshape(self.n)

        self.lower = full(lower, -np.inf)
        self.upper = full(upper, np.inf)
        self.center = full(center, 0.0)
        self.gain = full(gain, 0.0)
        # Place in a figure: mounted on section `parent`; a connector chain carries section `child`
        # at its end (child frame = end frame · child_in_end); a leg has a reference foot position
        # (mid-stance, paper fig. 10), kept in the parent section's frame.
        self.parent = parent
        self.link_mass_kg = np.zeros(self.n)     # for previews: mass carried by each link
        self.foot_radius_m = 0.01
        self.link_radius_m: float | None = None  # the links' capsule radius (None: the foot's)
        self.sole_m: np.ndarray | None = None    # a leg's flat sole (2,) length, width (None: a point foot)
        self.step_keys: list | None = None       # key leg positions of the step (None: default)
        self.child = child
        self.child_in_end = np.eye(4) if child_in_end is None else np.array(child_in_end, dtype=float)
        self.reference_in_parent = None if reference_in_parent is None else np.array(reference_in_parent, dtype=float)

    @property
    def is_leg(self) -> bool:
        """A leg ends in a foot and carries a reference leg position."""
        return self.reference_in_parent is not None

    @classmethod
    def from_dh(cls, rows, kinds: str | None = None, base=None, **kw) -> Chain:
        """A chain from DH rows (a, alpha, d, theta) in m and rad; kinds one letter per joint."""
        rows = np.array(rows, dtype=float).reshape(-1, 4)
        return cls(rows, kinds if kinds is not None else ROTARY * len(rows), base, **kw)

    # -- kinematics --------------------------------------------------------------------------
    def link_transforms(self, q) -> np.ndarray:
        """(n, 4, 4) link transforms ^{i-1}T_i at joint vector q (n,)."""
        q = np.asarray(q, dtype=float)
        a, alpha, d, theta = self.dh.T
        return link_transform(a, alpha, d + np.where(self.prismatic, q, 0.0),
                              theta + np.where(self.prismatic, 0.0, q))

    def frames(self, q) -> np.ndarray:
        """(n + 1, 4, 4): frame 0 is the base, frame i = base · ^0T_1 ⋯ ^{i-1}T_i (paper eq. after 1)."""
        A = self.link_transforms(q)
        F = np.empty((self.n + 1, 4, 4))
        F[0] = self.base
        for i in range(self.n):
            F[i + 1] = F[i] @ A[i]
        return F

    def forward(self, q) -> np.ndarray:
        """(4, 4) end frame in the parent frame."""
        return self.frames(q)[-1]

    def forward_many(self, q) -> np.ndarray:
        """(m, 4, 4) end frames in the parent frame at joint vectors q (m, n)."""
        q = np.asarray(q, dtype=float)
        a, alpha, d, theta = self.dh.T
        A = link_transform(a, alpha, d + np.where(self.prismatic, q, 0.0),
                           theta + np.where(self.prismatic, 0.0, q))          # (m, n, 4, 4)
        F = np.broadcast_to(self.base, (len(q), 4, 4))
        for i in range(self.n):
            F = F @ A[:, i]
        return F

    def folded(self, q_fixed, varying) -> FoldedChain:
        """This chain with every joint but `varying` (indices) held at q_fixed (n,)."""
        return FoldedChain(self, q_fixed, varying)

    def position(self, q) -> np.ndarray:
        """(3,) end point in the parent frame."""
        return self.frames(q)[-1, :3, 3]

    def jacobian(self, q, frames=None) -> np.ndarray:
        """(6, n): rows 0–2 the linear velocity of the end frame's origin, rows 3–5 the angular
        velocity, both in the parent frame, per unit joint rate (paper eq. 3).

        The paper's screw form gives column i as the motor (p_{i-1} × a_{i-1}, a_{i-1}) about the
        parent's origin, where a and p are the z axis and origin of frame i−1; carrying the velocity to
        the end point p_e (eq. 2 inverted: v = μ + ω × p_e) gives a × (p_e − p_{i−1}) for a rotary
        joint; a prismatic joint moves along a and does not rotate.
        """
        F = self.frames(q) if frames is None else frames
        z = F[:-1, :3, 2]                     # (n, 3) joint axes
        p = F[:-1, :3, 3]                     # (n, 3) joint origins
        pe = F[-1, :3, 3]
        J = np.empty((6, self.n))
        J[:3] = np.where(self.prismatic[:, None], z, np.cross(z, pe - p)).T
        J[3:] = np.where(self.prismatic[:, None], 0.0, z).T
        return J

    def reach(self) -> float:
        """An upper bound on the distance from frame 0's origin to the end (m)."""
        key = (self.dh.tobytes(), self.lower.tobytes(), self.upper.tobytes())
        if getattr(self, "_reach_key", None) != key:
            self._reach_key, self._reach = key, self._compute_reach()
        return self._reach

    def _compute_reach(self) -> float:
        span = np.abs(self.dh[:, 0]).sum() + np.abs(self.dh[:, 2]).sum()
        travel = np.where(self.prismatic, np.maximum(np.abs(self.lower), np.abs(self.upper)), 0.0)
        return float(span + np.where(np.isfinite(travel), travel, 0.0).sum())

    def clip(self, q) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def __repr__(self) -> str:
        return f"Chain({self.name!r}, n={self.n}, kinds={self.kinds!r})"


class FoldedChain:
    """A chain whose joints other than `varying` stay at q_fixed: the fixed links between the varying
    joints are multiplied out once, so `forward_many` costs one link transform per varying joint."""

    def __init__(self, chain: Chain, q_fixed, varying):
        self.varying = np.asarray(varying, dtype=int)
        A = chain.link_transforms(q_fixed)
        self.dh = chain.dh[self.varying]
        self.prismatic = chain.prismatic[self.varying]
        self.between = []                      # (len(varying) + 1, 4, 4): fixed products around them
        M, start = chain.base.copy(), 0
        for i in self.varying:
            for j in range(start, i):
                M = M @ A[j]
            self.between.append(M)
            M, start = np.eye(4), i + 1
        for j in range(start, chain.n):
            M = M @ A[j]
        self.between.append(M)

    def forward_many(self, q_varying) -> np.ndarray:
        """(m, 4, 4) end frames at the varying joints' values q_varying (m, len(varying))."""
        q = np.asarray(q_varying, dtype=float)
        a, alpha, d, theta = self.dh.T
        A = link_transform(a, alpha, d + np.where(self.prismatic, q, 0.0),
                           theta + np.where(self.prismatic, 0.0, q))          # (m, v, 4, 4)
        if not len(self.varying):                    # nothing moves: the fixed product alone
            return np.repeat(self.between[0][None], len(q), axis=0)
        F = self.between[0] @ A[:, 0]
        for j in range(1, len(self.varying)):
            F = F @ self.between[j] @ A[:, j]
        return F @ self.between[-1]
