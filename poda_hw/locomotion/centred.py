"""Footholds about the whole figure's centre of mass on a bend (beyond the paper's eq. 11).

Eq. 11 places each foot at its reference leg position under the predicted body. On a figure whose
carried sections follow the path (`bend.ConnectorBend`: the PODA animal's rear section on its bent
spine), the sections lie on an arc, and the figure's centre of mass — its mass sits mostly in the
two sections at the arc's ends — lies on the chord, inside the arc by about the sagitta L²/(8R)
(58 mm for the animal's 0.68 m on a 1 m circle), while the feet, each under its own section, stay
about the arc: the centre of mass then rides 58 mm toward the inner feet (only 0.09 m from the
axis), and outside the triangle of the three supporting feet whenever an outer foot lifts.

So every foothold is moved by the same horizontal offset δ(k), the centre of mass's lead on a
weighted centroid of the reference positions,

    δ(k) = c(k) − Σᵢ wᵢ rᵢ(k)    (2,) in the root's horizontal axes,

c the whole figure's centre of mass (`sway.section_masses`, the sections where the bend puts them),
rᵢ leg i's reference position on its section; the weights w (Σ wᵢ = 1, the least change from equal
weights) put the weighted centroid on the centre of mass at the centre pose, Σ wᵢ rᵢ(0) = c(0)
horizontally — for the animal, a point on the line from the front pair's middle to the rear
pair's, as far along it as the centre of mass is. Standing straight δ = 0; on a bend δ is how far
the centre of mass has left that line (16 mm toward the outside on the 1 m circle): the feet
follow it, and the two diagonals a three-legged support stands on keep the margins they have on a
straight path. With no bend (a straight path, a figure without a connector) the footholds are
eq. 11's exactly.
"""

from __future__ import annotations

import numpy as np

from ..figure.model import Figure
from .bend import ConnectorBend
from .sway import section_masses


class CentredFootholds:
    """The foothold offset δ of `figure` with its sections placed by `bend` (`offset(k)`)."""

    def __init__(self, figure: Figure, bend: ConnectorBend):
        self.figure, self.bend = figure, bend
        self.masses = section_masses(figure)
        self.total_kg = sum(m for m, _ in self.masses.values())
        self.legs = figure.legs
        self.active = bool(bend.connector_names) and self.total_kg > 0 and len(self.legs) > 0
        self.weights = self._weights() if self.active else np.zeros(len(self.legs))

    def _com_refs(self, poses: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(m, 2) the centre of mass and (m, L, 2) the legs' reference positions, horizontal, in the
        root's frame, with the sections at `poses` {section: (m, 4, 4) in the root}."""
        com = sum(m * (np.einsum("mij,j->mi", poses[s][:, :3, :3], c) + poses[s][:, :3, 3])
                  for s, (m, c) in self.masses.items()) / self.total_kg
        refs = np.stack([np.einsum("mij,j->mi", poses[c.parent][:, :3, :3], np.asarray(c.reference_in_parent))
                         + poses[c.parent][:, :3, 3] for c in self.legs], axis=1)
        return com[:, :2], refs[:, :, :2]

    def _weights(self) -> np.ndarray:
        """(L,) w: Σ w = 1 and Σ w r(0) = c(0), nearest to equal weights (least norm: w = w₀ + Aᵀ(AAᵀ)⁺(b − A w₀))."""
        com, refs = self._com_refs({s: T[None] for s, T in self.bend.section_in_root.items()})
        com, refs = com[0], refs[0]
        L = len(self.legs)
        A = np.vstack([np.ones(L), refs.T])                       # (3, L)
        b = np.concatenate([[1.0], com])
        w0 = np.full(L, 1.0 / L)
        return w0 + A.T @ np.linalg.pinv(A @ A.T) @ (b - A @ w0)

    def offset(self, k: int) -> np.ndarray:
        """(2,) δ at frame k (m, in the root's horizontal axes): 0 without a bend."""
        return self.offsets_at(np.array([k]))[0]

    def offsets_at(self, ks: np.ndarray) -> np.ndarray:
        """(m, 2) δ at frames ks (m,) int (m, in the root's horizontal axes): 0 without a bend."""
        if not self.active:
            return np.zeros((len(ks), 2))
        com, refs = self._com_refs({s: self.bend.offsets_at(ks, s) for s in self.masses})
        return com - np.einsum("l,mlj->mj", self.weights, refs)
