"""Unit meshes for the view's batched instances (one viser handle, one message a frame, for all the
links, feet or boxes: per-object handles cost a message each, too slow for the PODA animal at the
display rate), and the poses that put a unit cylinder along segments. NumPy alone.

    v, f = cylinder()            # radius 1, height 1 along z, centred: (V, 3) m, (F, 3) vertex indices
    wxyz, mid, length = along(a, b)   # segments a → b (n, 3): (n, 4) quaternions turning z onto them,
                                      # (n, 3) their middles, (n,) their lengths (m)
"""

from __future__ import annotations

import numpy as np


def cylinder(segments: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder of radius 1 and height 1 along z, centred at the origin."""
    a = 2 * np.pi * np.arange(segments) / segments
    ring = np.column_stack([np.cos(a), np.sin(a)])
    v = np.vstack([np.column_stack([ring, np.full(segments, -0.5)]), np.column_stack([ring, np.full(segments, 0.5)]),
                   [[0, 0, -0.5], [0, 0, 0.5]]])
    i, j = np.arange(segments), (np.arange(segments) + 1) % segments
    lo, hi = 2 * segments, 2 * segments + 1
    faces = np.vstack([np.column_stack([i, j, segments + j]), np.column_stack([i, segments + j, segments + i]),
                       np.column_stack([np.full(segments, lo), j, i]),
                       np.column_stack([np.full(segments, hi), segments + i, segments + j])])
    return v, faces.astype(np.int32)


def sphere(rings: int = 6, segments: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """A sphere of radius 1 (a UV sphere: `rings` bands of latitude, `segments` of longitude)."""
    theta = np.pi * np.arange(1, rings) / rings                      # inner latitudes
    phi = 2 * np.pi * np.arange(segments) / segments
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    body = np.stack([st * np.cos(phi), st * np.sin(phi), np.broadcast_to(ct, (rings - 1, segments))], axis=-1)
    v = np.vstack([[[0, 0, 1]], body.reshape(-1, 3), [[0, 0, -1]]])
    top, bottom = 0, len(v) - 1
    j = np.arange(segments)
    k = (j + 1) % segments
    faces = [np.column_stack([np.full(segments, top), 1 + j, 1 + k])]
    for r in range(rings - 2):
        a, b = 1 + r * segments, 1 + (r + 1) * segments
        faces += [np.column_stack([a + j, b + j, b + k]), np.column_stack([a + j, b + k, a + k])]
    last = 1 + (rings - 2) * segments
    faces.append(np.column_stack([np.full(segments, bottom), last + k, last + j]))
    return v, np.vstack(faces).astype(np.int32)


def box() -> tuple[np.ndarray, np.ndarray]:
    """A box of edge 1 centred at the origin: each face its own four vertices (24), so that the page's
    vertex normals are the faces' (shared corners gave each corner the mean of three faces' normals:
    the faces shaded in curved bands)."""
    v: list[np.ndarray] = []
    faces: list[list[int]] = []
    for axis in range(3):
        for sign in (-0.5, 0.5):
            u, w = [a for a in range(3) if a != axis]
            corners = np.zeros((4, 3))
            corners[:, axis] = sign
            corners[:, u] = [-0.5, 0.5, 0.5, -0.5]
            corners[:, w] = [-0.5, -0.5, 0.5, 0.5]
            b = 4 * len(v)                       # this face's first vertex
            # counter-clockwise seen from outside: the normal (u × w) points along +axis for (u, w) in order
            turn = [[b, b + 1, b + 2], [b, b + 2, b + 3]]
            outward = np.sign(np.cross(np.eye(3)[u], np.eye(3)[w])[axis]) * np.sign(sign) > 0
            faces += turn if outward else [t[::-1] for t in turn]
            v.append(corners)
    return np.vstack(v), np.array(faces, dtype=np.int32)


def along(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For segments a → b (n, 3): (n, 4) wxyz quaternions turning +z onto each, (n, 3) the middles,
    (n,) the lengths (m). A zero-length segment keeps +z."""
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    length = np.linalg.norm(d, axis=1)
    u = d / np.maximum(length, 1e-12)[:, None]
    # the half-way quaternion: q = (1 + u_z, −u_y, u_x, 0) normalised turns z onto u
    q = np.column_stack([1.0 + u[:, 2], -u[:, 1], u[:, 0], np.zeros(len(u))])
    n = np.linalg.norm(q, axis=1)
    flip = n < 1e-9                                         # u = −z: half a turn about x
    q[flip] = [0.0, 1.0, 0.0, 0.0]
    n[flip] = 1.0
    return q / n[:, None], 0.5 * (np.asarray(a) + np.asarray(b)), length
