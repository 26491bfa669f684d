"""The connectors' bend: sections carried by a connector on the root (the PODA animal's rear section on
its spine) follow the path's turn, and the connector is solved to join them.

A connector's yaw joints (axes along the root's z at its centre pose) share the path's turn: the
carried section heads where the path headed the section's distance L behind the root (Δψ = ψ(s − L) −
ψ(s), −κ·L on a circle), so in a turn the rear follows the front and the spine curves, and where the
curvature changes (a circle entered, an eight's crossing) the bend grows or reverses over the L the
body walks, as the sections come onto the new curve — not at once. The carried section's offset
from the root follows from the yaw joints alone (the connector's other joints at their centres);
the offsets are computed for chunks of frames at once and kept until forgotten or a live change.
The connector's own joint angles then come from its IK (eq. 6 with a full-pose target, `ConnectorSolver`).
"""

from __future__ import annotations

import numpy as np

from ..compiled.pose_kernels import ConnectorSolver
from ..figure.model import Figure
from ..limb.kinematics import Chain, FoldedChain
from .body import BodyModel


def _wrapped(a: np.ndarray) -> np.ndarray:
    """Angles a (rad) wrapped into [−π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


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
    def carried_sections(self) -> list[str]:
        return list(self._carried)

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

    def offsets_at(self, ks: np.ndarray, section: str) -> np.ndarray:
        """(m, 4, 4) `offset` of `section` at frames ks (m,) int, any order (a fresh array)."""
        ks = np.asarray(ks, dtype=int)
        if section not in self._carried:
            return np.repeat(self.section_in_root[section][None], len(ks), axis=0)
        B = self.chunk_frames
        starts = ks - ks % B
        out = np.empty((len(ks), 4, 4))
        firsts = np.unique(starts)
        self._fill(section, firsts.tolist())
        for c0 in firsts:
            at = starts == c0
            out[at] = self._chunks[(section, int(c0))][ks[at] - c0]
        return out

    def offsets(self, k0: int, n: int) -> dict[str, np.ndarray]:
        """{carried section: (n, 4, 4)} `offset` for frames k0 … k0 + n − 1."""
        B = self.chunk_frames
        a = k0 - k0 % B
        starts = list(range(a, k0 + n, B))
        out = {}
        for section in self._carried:
            self._fill(section, starts)
            out[section] = np.concatenate([self._chunks[(section, c0)] for c0 in starts])[k0 - a:k0 - a + n]
        return out

    def _chunk(self, section: str, k0: int) -> np.ndarray:
        """(chunk_frames, 4, 4) a carried section's offsets for frames k0 … (computed once, kept)."""
        self._fill(section, [k0])
        return self._chunks[(section, k0)]

    def _fill(self, section: str, starts: list[int]) -> None:
        """Compute the chunks of a carried section that start at `starts` (multiples of chunk_frames) and
        are not kept yet, in one go: every frame from the first missing to the end of the last (each
        frame's offset is its own, however many are computed together)."""
        missing = [c0 for c0 in starts if (section, c0) not in self._chunks]
        if not missing:
            return
        B, cs = self.chunk_frames, self._carried[section]
        a, b = min(missing), max(missing) + B
        q = self._angles(a, b - a, cs)[:, cs.yaw]
        T = cs.folded.forward_many(q) @ cs.chain.child_in_end
        for c0 in missing:
            self._chunks[(section, c0)] = T[c0 - a:c0 - a + B]

    def turn(self, s_m: np.ndarray, back_m: float) -> np.ndarray:
        """(n,) Δψ (rad): the path's heading back_m behind each progress s_m (n,) less its heading
        there — where a section carried back_m behind the root heads when it follows the path (for
        a circle of curvature κ, −κ·back_m). Behind an open path's start the path is taken to go on
        with its first curvature, its mean over the first back_m (a live path or steering window
        starts where the body is, on the turn it was on); a closed path is followed around its loop."""
        path = self.body.path
        s_m = np.asarray(s_m, dtype=float)
        if path.closed:
            back = path.wrap(s_m - back_m)
            return _wrapped(path.frames(back)[:, 4] - path.frames(path.wrap(s_m))[:, 4])
        s_m = np.minimum(s_m, path.length_m)
        back = np.maximum(s_m - back_m, 0.0)
        b = min(back_m, path.length_m)                 # the first curvature: the turn over the first b
        h = path.frames(np.array([0.0, b]))[:, 4]
        first = float(_wrapped(h[1:] - h[:1])[0]) / b if b > 0 else 0.0
        before = np.maximum(back_m - s_m, 0.0)                   # how far behind the start
        return _wrapped(path.frames(back)[:, 4] - path.frames(s_m)[:, 4]) - first * before

    def _angles(self, k0: int, n: int, cs: _Carried) -> np.ndarray:
        """(n, c.n) a connector's joint angles at frames k0 … k0 + n − 1: its centre angles with the
        path's turn (Δψ = −κ·L) spread evenly over its yaw joints, within its limits."""
        c = cs.chain
        turn = self.turn(self.body.progress(k0, n), cs.back_m)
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

    def solve_at(self, k: int, q: np.ndarray) -> None:
        """Solve every connector in q (N,), the figure's joints, in place onto its carried section's
        pose at frame k, to convergence: the first frame's legs stand on the bent sections, so its
        connector must already be bent (not reach the bend over the frames after it)."""
        for section, cs in self._carried.items():
            sl = self.figure.slices[cs.chain.name]
            target = self.offset(k, section) @ np.linalg.inv(cs.chain.child_in_end)
            q[sl] = cs.solver.solve(q[sl], target, max_iter=200)[0]

    def forget_before(self, k: int) -> None:
        """Drop the chunks that end before frame k."""
        for key in [x for x in self._chunks if x[1] + self.chunk_frames < k]:
            del self._chunks[key]

    def rewind(self, k: int) -> None:
        """Drop the chunks that reach frame k or later (a live change: computed again on demand)."""
        for key in [x for x in self._chunks if x[1] + self.chunk_frames > k]:
            del self._chunks[key]
