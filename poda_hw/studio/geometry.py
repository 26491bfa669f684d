"""What the 3D view draws of a frame, in the world (m): the sections' poses, the chains' links as
segments, the feet, the support polygon, the centre of mass — the whole figure's at the frame's joint
angles: each section's mass at its origin, each link's at the middle of its joint origins (the mass
model of `locomotion.sway.section_masses` and sim/mjcf.py, which take the centre angles). NumPy
alone (no viser), so it is tested on its own.

    g = frame_geometry(figure, frame)      # or, frame after frame: Kinematics(figure).geometry(frame)
    g.section_poses   # (S, 4, 4) each section's pose, in figure.sections order
    g.links           # (L, 2, 3) every chain's DH links with a length (limb.clearance.link_segments)
    g.feet            # (n_legs, 3) the feet, g.contact (n_legs,) bool which are in support
    g.com             # (3,) the whole figure's centre of mass at the frame's joint angles
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..figure.model import Figure
from ..limb.clearance import link_segments
from ..limb.kinematics import link_transform
from ..locomotion.engine import Frame


@dataclass(frozen=True)
class FrameGeometry:
    """One frame drawn: `section_poses` (S, 4, 4), `links` (L, 2, 3), `feet` (n_legs, 3) m, `contact`
    (n_legs,) bool, `com` (3,) m."""

    section_poses: np.ndarray
    links: np.ndarray
    feet: np.ndarray
    contact: np.ndarray
    com: np.ndarray


class Kinematics:
    """`figure`'s chains laid out once for drawing its frames (`geometry`): every joint's DH row in one
    array, the chains in an order where each one's parent section is placed before it, each chain's
    segments (`limb.clearance.link_segments`). A frame is then one vectorised link transform of all
    its joints (paper eq. 1) and a 4 × 4 product per joint, where `chain_points` and
    `Figure.section_poses` per chain took the PODA animal 11 ms a frame in NumPy calls (load 14);
    the same points to rounding (tests/test_studio_view.py)."""

    def __init__(self, figure: Figure):
        self.figure = figure
        chains = figure.chains
        n_q = sum(c.n for c in chains)
        self.q_index = np.concatenate([np.arange(n_q)[figure.slices[c.name]] for c in chains]).astype(int)
        dh: np.ndarray = np.vstack([c.dh for c in chains]) if chains else np.zeros((0, 4))   # (J, 4)
        self.a, self.alpha, self.d, self.theta = dh[:, 0], dh[:, 1], dh[:, 2], dh[:, 3]
        self.prismatic = np.concatenate([c.prismatic for c in chains]) if chains else np.zeros(0, bool)
        starts = np.cumsum([0] + [c.n for c in chains])
        placed, self.order = {figure.root.name}, []          # (chain, its first joint's row)
        pending = list(zip(chains, starts[:-1]))
        while pending:                     # a loaded figure's sections all hang from the root
            ready = [(c, k) for c, k in pending if c.parent in placed]
            if not ready:
                raise ValueError("sections are not connected to the root")
            for c, k in ready:
                pending.remove((c, k))
                self.order.append((c, int(k)))
                if c.child is not None:
                    placed.add(c.child)
        self.segments = {c.name: link_segments(c) for c in chains}
        self.masses_kg = np.array([float(s.mass_kg) for s in figure.sections])
        self.mass_kg = float(self.masses_kg.sum() + sum(float(c.link_mass_kg.sum()) for c in chains))

    def geometry(self, frame: Frame) -> FrameGeometry:
        """The world geometry of `frame` (the root section at frame.body_in_world)."""
        fig = self.figure
        body = np.asarray(frame.body_in_world, dtype=float)
        q = np.asarray(frame.q, dtype=float)[self.q_index]
        d_q = self.d + np.where(self.prismatic, q, 0.0)
        A = link_transform(self.a, self.alpha, d_q, self.theta + np.where(self.prismatic, 0.0, q))  # (J, 4, 4)
        poses = {fig.root.name: body}
        links: dict[str, np.ndarray] = {}
        moment = np.zeros(3)
        for c, k in self.order:
            F = poses[c.parent] @ c.base
            pts = np.empty((2 * c.n + 1, 3))           # chain_points' o0, e1, o1, e2, o2, ...
            pts[0] = F[:3, 3]
            for i in range(c.n):
                pts[2 * i + 1] = F[:3, 3] + d_q[k + i] * F[:3, 2]
                F = F @ A[k + i]
                pts[2 * i + 2] = F[:3, 3]
            if c.child is not None:
                poses[c.child] = F @ c.child_in_end
            links[c.name] = pts[self.segments[c.name]]
            origins = pts[0::2]                          # the joint origins: each link's mass at their middle
            moment += c.link_mass_kg @ (0.5 * (origins[:-1] + origins[1:]))
        section_poses = np.stack([poses[s.name] for s in fig.sections])
        moment += self.masses_kg @ section_poses[:, :3, 3]
        com = moment / self.mass_kg if self.mass_kg > 0 else body[:3, 3].copy()
        drawn = [links[c.name] for c in fig.chains]
        return FrameGeometry(section_poses, np.concatenate(drawn) if drawn else np.zeros((0, 2, 3)),
                             np.asarray(frame.feet_in_world, dtype=float), np.asarray(frame.contact, dtype=bool),
                             np.asarray(com, dtype=float))


def frame_geometry(figure: Figure, frame: Frame) -> FrameGeometry:
    """The world geometry of `frame` of `figure` (`Kinematics(figure).geometry(frame)`; the view keeps
    its `Kinematics`)."""
    return Kinematics(figure).geometry(frame)


def support_polygon(feet: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """The convex hull, on the ground (z = 0), of the feet in support: (k, 3) m counter-clockwise, the
    first point not repeated; fewer than three feet give what there is (a segment, a point, none)."""
    pts = np.asarray(feet, dtype=float)[np.asarray(contact, dtype=bool), :2]
    if len(pts) < 3:
        return np.column_stack([pts, np.zeros(len(pts))])
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(points: np.ndarray) -> list[np.ndarray]:        # Andrew's monotone chain
        out: list[np.ndarray] = []
        for p in points:
            while len(out) >= 2 and _turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    hull = np.array(lower[:-1] + upper[:-1])
    return np.column_stack([hull, np.zeros(len(hull))])


def _turn(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """The z of (b − a) × (c − a): > 0 when a, b, c turn counter-clockwise."""
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
