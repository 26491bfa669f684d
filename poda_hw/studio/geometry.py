"""What the 3D view draws of a frame, in the world (m): the sections' poses, the chains' links as
segments, the feet, the support polygon, the centre of mass — the whole figure's at the frame's joint
angles: each section's mass at its origin, each link's at the middle of its joint origins (the mass
model of `locomotion.sway.section_masses` and sim/mjcf.py, which take the centre angles). NumPy
alone (no viser), so it is tested on its own.

    g = frame_geometry(figure, frame)
    g.section_poses   # (S, 4, 4) each section's pose, in figure.sections order
    g.links           # (L, 2, 3) every chain's DH links with a length (limb.clearance.link_segments)
    g.feet            # (n_legs, 3) the feet, g.contact (n_legs,) bool which are in support
    g.com             # (3,) the whole figure's centre of mass at the frame's joint angles
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..figure.model import Figure
from ..limb.clearance import chain_points, link_segments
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


def frame_geometry(figure: Figure, frame: Frame) -> FrameGeometry:
    """The world geometry of `frame` of `figure` (the root section at frame.body_in_world)."""
    body = np.asarray(frame.body_in_world, dtype=float)
    in_root = figure.section_poses(frame.q)
    poses = {name: body @ p for name, p in in_root.items()}
    links = []
    mass_kg = sum(float(s.mass_kg) for s in figure.sections)
    moment = np.sum([float(s.mass_kg) * poses[s.name][:3, 3] for s in figure.sections], axis=0)
    for c in figure.chains:
        pts, _ = chain_points(c, figure.q_of(frame.q, c.name)[None])
        P = poses[c.parent]
        world = pts[0] @ P[:3, :3].T + P[:3, 3]
        links.append(world[link_segments(c)])
        origins = world[0::2]                        # the joint origins o0, o1, … (chain_points' order)
        mass_kg += float(c.link_mass_kg.sum())
        moment += c.link_mass_kg @ (0.5 * (origins[:-1] + origins[1:]))
    com = moment / mass_kg if mass_kg > 0 else body[:3, 3].copy()
    return FrameGeometry(np.stack([poses[s.name] for s in figure.sections]),
                         np.concatenate(links) if links else np.zeros((0, 2, 3)),
                         np.asarray(frame.feet_in_world, dtype=float), np.asarray(frame.contact, dtype=bool),
                         np.asarray(com, dtype=float))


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
