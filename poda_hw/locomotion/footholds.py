"""Where each foot goes: the legs' states (planted or swinging), their footholds and targets.

A planted foot stays where it was placed in the world (eq. 10); at lift-off a leg plans its foothold
(eq. 11) — the reference leg position carried to the world at the predicted body pose at
f1 = touchdown + support/2 — and adapts its step's Catmull-Rom trajectory from the lift-off point to it
(`poda_hw.locomotion.step`); at touchdown the foot is planted where its transfer ends. Every change is
recorded (`LegChange`) so that a live command can undo the changes made for frames not yet shown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..compiled.body_kernels import EPS_S
from ..figure.model import Figure
from ..limb.ik import axis_angle
from .bend import ConnectorBend
from .body import BodyModel
from .centred import CentredFootholds
from .schedule import Schedule
from .step import Step, Transfer, adapt_many, transfer_ends, transfers_at
from .values import Immutable


@dataclass(frozen=True)
class Planted(Immutable):
    """A supporting leg: its foot stays at `foot_w` (3,) in the world (eq. 10). Read-only: the legs'
    states are shared by the engine's copies (as its changes are)."""

    foot_w: np.ndarray

    def __post_init__(self) -> None:
        self.foot_w.setflags(write=False)


@dataclass(frozen=True)
class Swinging(Immutable):
    """A leg in transfer: its foot follows `transfer` from lift-off frame `k_lift` to touchdown frame
    `k_touch`, toward `foothold_w` (3,), the world foothold planned at lift-off (eq. 11)."""

    transfer: Transfer
    k_lift: int
    k_touch: int
    foothold_w: np.ndarray

    def __post_init__(self) -> None:
        self.foothold_w.setflags(write=False)


LegState = Planted | Swinging


@dataclass(frozen=True)
class LegChange(Immutable):
    """Leg `leg` touched down or lifted off at frame `k`; `before` its state until then."""

    k: int
    leg: int
    before: LegState


@dataclass(frozen=True)
class _LiftOffs:
    """Lift-offs of legs (m,) at frames k_lift (m,) as planned whatever the feet: touchdown frames k_touch
    (m,), eq. 11 footholds `holds` (m, 3) in the world, each where it is in its section at touchdown, B
    (m, 2), and seen moving from there, V1 (m, 2) m/s; the sections at lift-off and the frame after (m, 4, 4)."""

    legs: np.ndarray
    k_lift: np.ndarray
    k_touch: np.ndarray
    holds: np.ndarray
    B: np.ndarray
    V1: np.ndarray
    lift_sections: np.ndarray
    next_sections: np.ndarray


#: per leg, the states that drive it over a block: (first frame in the block, state), in order
Segments = list[list[tuple[int, LegState]]]


def poses_between(body: BodyModel, kf: np.ndarray) -> np.ndarray:
    """(m, 4, 4) the body poses at fractional frames kf (m,), each interpolated between the frames either
    side (the rotation along the geodesic between them: Rodrigues' formula on w × the relative rotation)."""
    kf = np.asarray(kf, dtype=float)
    k0 = np.floor(kf).astype(int)
    w = kf - k0
    out = body.poses_at(k0)
    move = np.flatnonzero(w >= 1e-12)
    if not len(move):
        return out
    A, B, w = out[move], body.poses_at(k0[move] + 1), w[move]
    out[move, :3, 3] = A[:, :3, 3] + w[:, None] * (B[:, :3, 3] - A[:, :3, 3])
    x, y, z, angle = axis_angles(B[:, :3, :3] @ np.swapaxes(A[:, :3, :3], 1, 2))
    turn = angle > 1e-12
    s, c = np.sin(w * angle), 1.0 - np.cos(w * angle)
    rot = np.stack([1 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y,
                    c * x * y + s * z, 1 - c * (x * x + z * z), c * y * z - s * x,
                    c * x * z - s * y, c * y * z + s * x, 1 - c * (x * x + y * y)], axis=1).reshape(-1, 3, 3)
    out[move[turn], :3, :3] = rot[turn] @ A[turn, :3, :3]
    return out


def axis_angles(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`limb.ik.axis_angle` of rotations R (m, 3, 3): x, y, z, angle (m,) each (the rare rotations near π
    by it, one at a time)."""
    cos = np.clip((R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    f = 1.0 / (2.0 * np.sin(np.where(angle > 1e-12, angle, 1.0)))
    xyz = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]]) * f
    xyz[:, angle <= 1e-12] = 0.0
    for j in np.flatnonzero(angle > math.pi - 1e-5):
        xyz[:, j] = axis_angle(R[j])[:3]
    return xyz[0], xyz[1], xyz[2], angle


class FootholdPlanner:
    """The legs' states of `figure` (`states`, one per leg) walking on `schedule` with `body` moving
    and `bend` placing the carried sections, `dt_s` per frame; `steps` each leg's generic step."""

    def __init__(self, figure: Figure, schedule: Schedule, body: BodyModel, bend: ConnectorBend,
                 steps: tuple[Step, ...], dt_s: float):
        self.figure, self.schedule, self.body, self.bend = figure, schedule, body, bend
        self.legs = figure.legs
        self.steps = steps
        self.dt = dt_s
        self.foot_radius = np.array([c.foot_radius_m for c in self.legs])
        self.states: list[LegState] = []
        #: every foothold moved with the centre of mass on a bend (poda_hw.locomotion.centred)
        self.centred = CentredFootholds(figure, bend)

    @property
    def contact(self) -> np.ndarray:
        """(L,) bool: which legs are planted."""
        return np.array([isinstance(s, Planted) for s in self.states])

    # -- timing ------------------------------------------------------------------------------
    def _horizon(self, i: int) -> int:
        """Frames to search for leg i's next change: a bit over its longest cycle."""
        return int(np.ceil(2 * self.schedule.gait_of(i).period_s / self.dt)) + 2

    def _touchdown_after(self, k_lift: int, i: int) -> int:
        """The first frame after lift-off frame k_lift where leg i supports again: the first frame at
        or after its cycle's touchdown (support from t ≥ t_touch − ε, the schedule's convention)."""
        edge = self.schedule.cycle_at(i, k_lift * self.dt).t_touch - EPS_S
        k = max(math.ceil(edge / self.dt) - 1, k_lift + 1)
        while k * self.dt < edge:
            k += 1
        return k

    def _last_change(self, k: int, i: int, to_support: bool, support: np.ndarray) -> int:
        """Last frame ≤ k (≤ 0) where leg i's support state became `to_support`, read from `support`
        (m, L) bool, the legs' support at frames 0, −1, −2, … (reaching k − the leg's horizon)."""
        n = self._horizon(i)
        ks = k - np.arange(n + 1)
        sup = support[-k:n + 1 - k, i]
        hit = np.nonzero((sup[:-1] == to_support) & (sup[1:] != to_support))[0]
        return int(ks[hit[0]]) if len(hit) else k - n

    # -- footholds (eq. 11) and transfers, many at once ----------------------------------------
    def _section_poses(self, ks: np.ndarray, legs: np.ndarray) -> np.ndarray:
        """(m, 4, 4) leg legs[j]'s section in the world at frame ks[j] (m,)."""
        return self.body.poses_at(ks) @ self._offsets(ks, legs)

    def _offsets(self, ks: np.ndarray, legs: np.ndarray) -> np.ndarray:
        """(m, 4, 4) leg legs[j]'s section in the root's frame at frame ks[j] (m,) (the bend's)."""
        out = np.empty((len(ks), 4, 4))
        parents = [self.legs[i].parent for i in legs]
        for parent in set(parents):
            at = np.array([p == parent for p in parents])
            out[at] = self.bend.offsets_at(ks[at], parent)
        return out

    def _mid_stance_after(self, i: int, k_touch: int) -> float:
        """f1 (a fractional frame): leg i's next mid-stance after its touchdown at frame k_touch."""
        return self.schedule.cycle_at(i, k_touch * self.dt).t_next / self.dt

    def _footholds(self, legs: np.ndarray, k_touch: np.ndarray) -> np.ndarray:
        """(m, 3) eq. 11 for legs (m,) touching down at frames k_touch (m,): the reference leg position in
        the world at f1 = touchdown + support / 2, on the ground, moved with the centre of mass on a bend
        (`centred`)."""
        f1 = np.array([self._mid_stance_after(int(i), int(k)) for i, k in zip(legs, k_touch)])
        T = poses_between(self.body, f1)
        k1 = np.rint(f1).astype(int)                       # (half to even, as round())
        S = self._offsets(k1, legs)
        refs = np.array([self.legs[i].reference_in_parent for i in legs]).reshape(-1, 3)
        ref_root = np.einsum("mij,mj->mi", S[:, :3, :3], refs) + S[:, :3, 3]
        p = np.einsum("mij,mj->mi", T[:, :2, :3], ref_root) + T[:, :2, 3]
        p = p + np.einsum("mij,mj->mi", T[:, :2, :2], self.centred.offsets_at(k1))    # about the centre of mass
        return np.column_stack([p, self.foot_radius[legs]])

    @staticmethod
    def _in_sections(T: np.ndarray, p_w: np.ndarray) -> np.ndarray:
        """(m, 2) the horizontal part of world points p_w (m, 3) in the section frames T (m, 4, 4)."""
        return np.einsum("mi,mij->mj", p_w - T[:, :3, 3], T[:, :3, :2])

    def _plan_lift_offs(self, legs: np.ndarray, k_lift: np.ndarray) -> _LiftOffs:
        """What legs (m,) lifting off at frames k_lift (m,) plan whatever their feet: the touchdown
        frames, the eq. 11 footholds, where those are in the sections at touchdown and the frame after,
        and the sections at lift-off and the frame after (`_lift_offs` then takes the feet)."""
        k_touch = np.array([self._touchdown_after(int(k), int(i)) for i, k in zip(legs, k_lift)], dtype=int)
        holds = self._footholds(legs, k_touch)
        m = len(legs)
        T = self._section_poses(np.concatenate([k_lift, k_lift + 1, k_touch, k_touch + 1]), np.tile(legs, 4))
        B = self._in_sections(T[2 * m:3 * m], holds)
        V1 = (self._in_sections(T[3 * m:], holds) - B) / self.dt                # planted foot seen from the body
        return _LiftOffs(legs, k_lift, k_touch, holds, B, V1, T[:m], T[m:2 * m])

    def _lift_offs(self, plan: _LiftOffs, at: np.ndarray, feet_w: np.ndarray) -> list[Swinging]:
        """The lift-offs `at` (m,) of `plan` from feet_w (m, 3): their transfers to the eq. 11 footholds,
        leaving and landing at rest in the world."""
        A = self._in_sections(plan.lift_sections[at], feet_w)
        V0 = (self._in_sections(plan.next_sections[at], feet_w) - A) / self.dt
        k_lift, k_touch = plan.k_lift[at], plan.k_touch[at]
        transfers = adapt_many([self.steps[i] for i in plan.legs[at]], A, plan.B[at], V0, plan.V1[at],
                               (k_touch - k_lift) * self.dt)
        holds = plan.holds[at]
        return [Swinging(tr, int(k_lift[j]), int(k_touch[j]), holds[j]) for j, tr in enumerate(transfers)]

    def _touch_downs(self, legs: np.ndarray, T: np.ndarray, swings: list[Swinging]) -> list[Planted]:
        """Legs (m,) landing with their sections at T (m, 4, 4) in the world: each planted where its transfer
        puts the foot at φ = 1 (the planned foothold when the body went where it was predicted)."""
        H, height = transfer_ends([s.transfer for s in swings])
        p = np.einsum("mij,mj->mi", T[:, :2, :2], H) + T[:, :2, 3]
        feet = np.column_stack([p, self.foot_radius[legs] + height])
        return [Planted(f) for f in feet]

    def start(self) -> None:
        """Frame 0 mid-stride, as if the figure had always walked: planted feet where their last
        placement put them, swinging feet on their way. Every leg's last changes are read from one
        support table, and the body's poses before frame 0 that the footholds and lift-offs use are
        computed at once (`BodyModel.prefetch`)."""
        L = len(self.legs)
        support = self.schedule.in_support(0.0)
        reach = max(self._horizon(i) for i in range(L))
        table = self.schedule.support_block(-np.arange(2 * reach + 2) * self.dt)    # frames 0, −1, …
        placed, lifts = [], []            # the frame each leg's foot was placed at; a swinging leg's lift-off
        for i in range(L):
            k_lift = None if support[i] else self._last_change(0, i, False, table)
            placed.append(self._last_change(0, i, True, table) if k_lift is None else
                          self._last_change(k_lift - 1, i, True, table))
            lifts.append(k_lift)
        mids = [self._mid_stance_after(i, k) for i, k in enumerate(placed)]
        self.body.prefetch([math.floor(f) + d for f in mids for d in (0, 1)]
                           + [k + d for k in lifts if k is not None for d in (0, 1)])
        legs = np.arange(L)
        holds = self._footholds(legs, np.array(placed))
        self.states = [Planted(h) for h in holds]
        up = np.array([i for i in legs if lifts[i] is not None], dtype=int)
        if len(up):
            plan = self._plan_lift_offs(up, np.array([lifts[i] for i in up], dtype=int))
            for i, swing in zip(up, self._lift_offs(plan, np.arange(len(up)), holds[up])):
                self.states[i] = swing

    def advance(self, k0: int, support: np.ndarray) -> tuple[Segments, list[LegChange], list[tuple[int, int]]]:
        """Touchdowns and lift-offs in frame order over the block of frames k0 … with the gait's
        support (n, L): the legs' segments, the changes made (to undo them), and the landings
        (frame in the block, leg). A leg's changes depend on its own states alone, and what a lift-off
        plans (eq. 11) not even on those: that is done for every lift-off of the block at once
        (`_plan_lift_offs`), then each leg's r-th change for every leg at once, r = 0, 1, …"""
        L = len(self.legs)
        before = np.vstack([self.contact[None], support])
        edges = np.argwhere(before[1:] != before[:-1])                       # (E, 2) (j, leg), frame order
        lift = before[edges[:, 0], edges[:, 1]]                             # (E,) a lift-off, else a touchdown
        plan = self._plan_lift_offs(edges[lift, 1], k0 + edges[lift, 0])
        land_sections = self._section_poses(k0 + edges[~lift, 0], edges[~lift, 1])
        index = np.empty(len(edges), dtype=int)                             # the edge's row in plan / landing
        index[lift], index[~lift] = np.arange(int(lift.sum())), np.arange(int((~lift).sum()))
        rank, count = np.empty(len(edges), dtype=int), [0] * L              # the leg's r-th change of the block
        for e, leg in enumerate(edges[:, 1].tolist()):
            rank[e], count[leg] = count[leg], count[leg] + 1
        segments: Segments = [[(0, s)] for s in self.states]
        for r in range(max(count, default=0)):
            up, down = np.flatnonzero((rank == r) & lift), np.flatnonzero((rank == r) & ~lift)
            if len(up):
                legs = edges[up, 1]
                feet = np.array([self._planted(i).foot_w for i in legs])
                for i, j, lifted in zip(legs, edges[up, 0], self._lift_offs(plan, index[up], feet)):
                    self.states[i] = lifted
                    segments[i].append((int(j), lifted))
            if len(down):
                legs = edges[down, 1]
                swings = [self._swinging(i) for i in legs]
                for i, j, landed in zip(legs, edges[down, 0], self._touch_downs(legs, land_sections[index[down]],
                                                                               swings)):
                    self.states[i] = landed
                    segments[i].append((int(j), landed))
        changes = [LegChange(k0 + int(j), int(i), segments[i][rank[e]][1]) for e, (j, i) in enumerate(edges)]
        return segments, changes, [(int(j), int(i)) for j, i in edges[~lift]]

    def _planted(self, i: int) -> Planted:
        state = self.states[i]
        assert isinstance(state, Planted)
        return state

    def _swinging(self, i: int) -> Swinging:
        state = self.states[i]
        assert isinstance(state, Swinging)
        return state

    def undo(self, changes: list[LegChange], k: int) -> None:
        """Undo `changes` (in the order made) at frame k and later."""
        for change in reversed(changes):
            if change.k < k:
                break
            self.states[change.leg] = change.before

    # -- targets (eq. 10) ----------------------------------------------------------------------
    def targets(self, ks: np.ndarray, T_ws: np.ndarray, segments: Segments, T_shown: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every foot's target in its section frame (n, L, 3) at frames ks (n,) with the sections'
        world poses T_ws (n, L, 4, 4), and the figure's centre angles and gains (n, N) — a swinging
        leg's interpolated between its step's keys. A planted foot stays where it was placed in the
        world (eq. 10); a swinging foot follows its transfer, its height above the ground in the world.
        `T_shown` (n, L, 4, 4), when given, are the sections' poses the targets are expressed in (the
        body swayed, poda_hw.locomotion.sway): the feet go where they go in the world with T_ws."""
        fig = self.figure
        n, L = len(ks), len(self.legs)
        target_w = np.empty((n, L, 3))
        centers = np.tile(fig.center, (n, 1))
        gains = np.tile(fig.gain, (n, 1))
        swings = []                                   # (leg, first frame, end frame, transfer, phases)
        for i in range(L):
            ends = [j for j, _ in segments[i][1:]] + [n]
            for (j0, state), j1 in zip(segments[i], ends):
                if j1 <= j0:
                    continue
                if isinstance(state, Planted):
                    target_w[j0:j1, i] = state.foot_w
                else:
                    phase = (ks[j0:j1] - state.k_lift) / max(state.k_touch - state.k_lift, 1)
                    swings.append((i, j0, j1, state.transfer, phase))
        if swings:
            H, height, lam = transfers_at([s[3] for s in swings], [s[4] for s in swings])
            leg = np.concatenate([np.full(s[2] - s[1], s[0]) for s in swings])
            frame = np.concatenate([np.arange(s[1], s[2]) for s in swings])
            T = T_ws[frame, leg]
            target_w[frame, leg, :2] = np.einsum("mij,mj->mi", T[:, :2, :2], H) + T[:, :2, 3]
            target_w[frame, leg, 2] = self.foot_radius[leg] + height
            start = 0
            for i, j0, j1, transfer, _ in swings:
                if transfer.step.keys_set_centers:
                    sl = fig.slices[self.legs[i].name]
                    centers[j0:j1, sl], gains[j0:j1, sl] = transfer.step.centers_gains(lam[start:start + j1 - j0])
                start += j1 - j0
        T_out = T_ws if T_shown is None else T_shown
        targets = np.einsum("nlji,nlj->nli", T_out[..., :3, :3], target_w - T_out[..., :3, 3])
        return targets, centers, gains
