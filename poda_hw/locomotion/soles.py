"""Soles kept flat: the legs with a flat foot (`sole_m`) hold their sole level, turned only in the air.

A point (sphere) foot has no orientation to keep; a sole does. At the standing pose
(`Figure.reference_q`) every sole lies level, its length along its section's x. While the figure
walks, each frame asks every sole leg's end frame for that orientation turned about the vertical by
the sole's heading ψ — level in the world whatever the body's own roll, pitch or sway:

- a **planted** sole keeps the heading it had the frame before (it does not twist on the ground: the
  body turns over it, on the hip's yaw joint);
- a **swinging** sole turns from its heading toward the body's heading at its touchdown (the body
  model's pose at the Swinging state's `k_touch`), the same share of what is left each frame, so it
  lands pointing where the body will.

The orientation, seen from the leg's section as the frame shows it, is solved by
`poda_hw.limb.sole.hold_sole` in the null space of the foot's position task (eq. 6's (I − J⁺J) term),
from the angles the foot solver found — compiled, every sole leg and frame of a block in one call
(`poda_hw.compiled.sole_kernels`). Each frame's headings are kept (`headings`, by frame) so the
next block, or a block recomputed after a live command, starts from the last frame shown. Legs
without a sole, and so every figure without one, are not touched.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..compiled.leg_kernels import LegSolver
from ..compiled.sole_kernels import SoleSolver
from ..figure.model import Figure
from .footholds import Segments, Swinging


def _turn_z(psi: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations about the vertical by psi (n,) rad."""
    c, s = np.cos(psi), np.sin(psi)
    out = np.zeros((len(psi), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Soles:
    """The sole legs of `figure`: `legs` [(leg index, chain, its slice of the joint vector, its end
    frame's rotation (3, 3) in the root at the standing pose)]; `active` when there is one;
    `headings` {frame: (n_legs,) each sole's heading (rad) in the world}; `max_error_rad` the largest
    orientation error left so far; `task` the compiled sole task (`compiled.sole_kernels.SoleSolver`) on
    the back end and tables of `solver`, the engine's `LegSolver` (the postures' `Poser` uses it too)."""

    def __init__(self, figure: Figure, solver: LegSolver):
        poses = figure.section_poses(figure.reference_q)
        self.legs = []
        for i, c in enumerate(figure.legs):
            if c.sole_m is None:
                continue
            end = c.forward(figure.q_of(figure.reference_q, c.name))
            self.legs.append((i, c, figure.slices[c.name], poses[c.parent][:3, :3] @ end[:3, :3]))
        self.active = bool(self.legs)
        self.headings: dict[int, np.ndarray] = {}
        self.max_error_rad = 0.0
        self.task = SoleSolver(solver, [i for i, *_ in self.legs])

    def hold(self, k0: int, q: np.ndarray, targets: np.ndarray, segments: Segments, T_shown: np.ndarray,
             body_heading: Callable[[int], float]) -> None:
        """Hold the soles of frames k0 … k0 + n − 1 in q (n, n_joints), in place: targets (n, n_legs,
        3) the feet in their sections (the foot solver's), `segments` the legs' states over the block
        (`FootholdPlanner.advance`: each leg's (first frame, state) in frame order), T_shown (n, n_legs,
        4, 4) each leg's section in the world as shown, body_heading(k) the body's heading (rad) at frame
        k. One call of the compiled task for every sole leg and frame."""
        n = len(q)
        before = self.headings.get(k0 - 1)
        psi = np.full(len(targets[0]), body_heading(k0)) if before is None else before.copy()
        for k in [k for k in self.headings if k < k0 - 1]:
            del self.headings[k]
        rows = np.tile(psi, (n, 1))
        want = np.empty((n, len(self.legs), 3, 3))
        for s, (i, _, _, standing) in enumerate(self.legs):
            segs = segments[i]
            for a, (j_s, state) in enumerate(segs):
                j_e = segs[a + 1][0] if a + 1 < len(segs) else n
                if isinstance(state, Swinging):
                    touch = body_heading(state.k_touch)
                    for j in range(max(j_s, 0), j_e):
                        psi[i] += _wrap(touch - psi[i]) / (max(state.k_touch - (k0 + j), 0) + 1)
                        rows[j, i] = psi[i]
                else:
                    rows[max(j_s, 0):j_e, i] = psi[i]
            want[:, s] = T_shown[:, i, :3, :3].swapaxes(1, 2) @ _turn_z(rows[:, i]) @ standing
        err = self.task.hold(q, targets, want)
        self.max_error_rad = max(self.max_error_rad, float(err.max()))
        for j in range(n):
            self.headings[k0 + j] = rows[j]
