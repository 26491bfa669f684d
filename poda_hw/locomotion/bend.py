"""The connectors' bend: sections carried by a connector on the root (the PODA animal's rear section on
its spine) follow the path's turn, and the connector is solved to join them.

A connector's yaw joints (axes along the root's z at its centre pose) share the path's turn: the
carried section heads where the path was the section's distance behind (Δψ = −κ·L), so in a turn the
rear follows the front and the spine curves. The carried section's offset from the root follows from
the yaw joints alone (the connector's other joints at their centres); the offsets are computed for
chunks of frames at once and kept until forgotten or a live change. The connector's own joint angles
then come from its IK (eq. 6 with a full-pose target, `ConnectorSolver`).
"""

from __future__ import annotations

import numpy as np

from ..compiled.pose_kernels import ConnectorSolver
from ..figure.model import Figure
from ..limb.kinematics import Chain, FoldedChain
from .body import BodyModel


class _Carried:
    """One connector carrying `section`: its solver, yaw joints (indices, signs along the root's z),
    the section's distance behind the root (m), and the chain folded onto its yaw joints."""

    def __init__(self, chain: Chain, section: str, section_in_root: np.ndarray):
        self.chain, self.section = chain, section
        self.solver = ConnectorSolver(chain)
        axes = chain.frames(chain.center)[:-1, :3, 2]
        self.yaw = np.flatnonzero(np.abs(axes[:, 2]) > 0.9)
        self.signs = np.sign(axes[self.yaw, 2])
        self.back_m = float(np.hypot(*section_in_root[:2, 3]))
        self.folded: FoldedChain = chain.folded(chain.clip(chain.center), self.yaw)


class ConnectorBend:
    """The carried sections' poses in the root's frame for `body` walking `body.path`, in chunks of
    `chunk_frames` frames (a chunk starts at a multiple of it), and the connectors' IK."""

    def __init__(self, figure: Figure, body: BodyModel, chunk_frames: int):
        if chunk_frames < 1:
            raise ValueError(f"chunk_frames must be ≥ 1, got {chunk_frames}")
        self.figure, self.body, self.chunk_frames = figure, body, int(chunk_frames)
        self.section_in_root = figure.section_poses(figure.reference_q)
        self._carried = {c.child: _Carried(c, c.child, self.section_in_root[c.child]) for c in figure.chains
                         if c.child is not None and c.parent == figure.root.name}
        self._chunks: dict[tuple[str, int], np.ndarray] = {}     # (section, first frame): (chunk, 4, 4)

    @property
    def connector_names(self) -> list[str]:
        return [cs.chain.name for cs in self._carried.values()]

    def offset(self, k: int, section: str) -> np.ndarray:
        """(4, 4) the section in the root's frame at frame k: its centre pose, or, for a carried
        section, where its connector's bend puts it."""
        if section not in self._carried:
            return self.section_in_root[section]
        k, B = int(k), self.chunk_frames
        return self._chunk(section, k - k % B)[k % B]

    def offsets(self, k0: int, n: int) -> dict[str, np.ndarray]:
        """{carried section: (n, 4, 4)} `offset` for frames k0 … k0 + n − 1."""
        B = self.chunk_frames
        a = k0 - k0 % B
        starts = range(a, k0 + n, B)
        return {section: np.concatenate([self._chunk(section, c0) for c0 in starts])[k0 - a:k0 - a + n]
                for section in self._carried}

    def _chunk(self, section: str, k0: int) -> np.ndarray:
        """(chunk_frames, 4, 4) a carried section's offsets for frames k0 … (computed once, kept)."""
        T = self._chunks.get((section, k0))
        if T is None:
            cs = self._carried[section]
            q = self._angles(k0, self.chunk_frames, cs)[:, cs.yaw]
            T = self._chunks[(section, k0)] = cs.folded.forward_many(q) @ cs.chain.child_in_end
        return T

    def _angles(self, k0: int, n: int, cs: _Carried) -> np.ndarray:
        """(n, c.n) a connector's joint angles at frames k0 … k0 + n − 1: its centre angles with the
        path's turn (Δψ = −κ·L) spread evenly over its yaw joints, within its limits."""
        c, path = cs.chain, self.body.path
        s_m = self.body.progress(k0, n)
        s_m = s_m if path.closed else np.minimum(s_m, path.length_m)
        turn = -np.asarray(path.curvature(s_m), dtype=float) * cs.back_m
        q = np.tile(c.center, (n, 1))
        q[:, cs.yaw] += cs.signs * turn[:, None] / max(len(cs.yaw), 1)
        return np.clip(q, c.lower, c.upper)

    def track(self, q0: np.ndarray, offsets: dict[str, np.ndarray], q_out: np.ndarray) -> dict[str, np.ndarray]:
        """The connectors' joints for a block of n frames, each from the frame before (q0 (N,) the
        figure's joints before the block), reaching the carried sections' `offsets` {section:
        (n, 4, 4)}: written into q_out (n, N); returns {connector: (n,) pose residual}."""
        residual = {}
        n = len(q_out)
        for section, cs in self._carried.items():
            c, sl = cs.chain, self.figure.slices[cs.chain.name]
            q_c, r_c = np.empty((n, c.n)), np.empty(n)
            cs.solver.track_block(q0[sl], offsets[section] @ np.linalg.inv(c.child_in_end), q_out=q_c, residual_out=r_c)
            q_out[:, sl] = q_c
            residual[c.name] = r_c
        return residual

    def forget_before(self, k: int) -> None:
        """Drop the chunks that end before frame k."""
        for key in [x for x in self._chunks if x[1] + self.chunk_frames < k]:
            del self._chunks[key]

    def rewind(self, k: int) -> None:
        """Drop the chunks that reach frame k or later (a live change: computed again on demand)."""
        for key in [x for x in self._chunks if x[1] + self.chunk_frames > k]:
            del self._chunks[key]
