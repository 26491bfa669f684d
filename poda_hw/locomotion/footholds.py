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
from .step import Step, Transfer, transfers_at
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
class _Plan:
    """What a block's `n_lifts` lift-offs plan whatever the feet: each one's touchdown frame (`k_touch`) and
    eq. 11 foothold (`holds`, 3 floats in the world), and the sections (4 × 4 nested lists) in the world at
    the lift-offs, the frames after, the touchdowns, the frames after (n_lifts each, in that order), then at
    the block's landings."""

    k_touch: list[int]
    holds: list[list[float]]
    sections: list[list[list[float]]]
    n_lifts: int


#: per leg, the states that drive it over a block: (first frame in the block, state), in order
Segments = list[list[tuple[int, LegState]]]


def pose_between(A: list[list[float]], B: list[list[float]], w: float) -> list[list[float]]:
    """The pose (4 × 4, nested lists) a fraction w of the way from pose A to pose B (4 × 4 nested lists: a
    body's poses at the frames either side of a fractional frame), the rotation along the geodesic between
    them (Rodrigues' formula on w × the relative rotation); A itself where w < 1e-12. Scalar code, one
    lift-off at a time: NumPy's calls cost more than the arithmetic on 4 × 4."""
    if w < 1e-12:
        return A
    p = [A[r][3] + w * (B[r][3] - A[r][3]) for r in range(3)]
    R = [[B[r][0] * A[c][0] + B[r][1] * A[c][1] + B[r][2] * A[c][2] for c in range(3)] for r in range(3)]  # B Aᵀ
    x, y, z, angle = axis_angle(R)
    if angle <= 1e-12:
        rot = [row[:3] for row in A[:3]]
    else:
        s, c = math.sin(w * angle), 1.0 - math.cos(w * angle)
        Q = [[1 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y],
             [c * x * y + s * z, 1 - c * (x * x + z * z), c * y * z - s * x],
             [c * x * z - s * y, c * y * z + s * x, 1 - c * (x * x + y * y)]]
        rot = [[Q[r][0] * A[0][c] + Q[r][1] * A[1][c] + Q[r][2] * A[2][c] for c in range(3)] for r in range(3)]
    return [rot[0] + [p[0]], rot[1] + [p[1]], rot[2] + [p[2]], [0.0, 0.0, 0.0, 1.0]]


def _heading(T: list[list[float]]) -> tuple[float, float]:
    """(cos, sin) of the heading of pose T (4 × 4 nested lists): its level axes' rotation (`level`)."""
    h = math.atan2(T[1][0], T[0][0])
    return math.cos(h), math.sin(h)


def _in_section(T: list[list[float]], p: list[float]) -> tuple[float, float]:
    """World point p (3 floats) horizontally from the section at T (4 × 4 nested lists), in the section's
    level axes (`level`): what `targets` and `_touch_down` turn back into the world."""
    c, s = _heading(T)
    d0, d1 = p[0] - T[0][3], p[1] - T[1][3]
    return d0 * c + d1 * s, d1 * c - d0 * s


def level(T: np.ndarray) -> np.ndarray:
    """(2, 2), or (m, 2, 2) for T (m, 4, 4): the horizontal axes of pose T (4, 4) levelled — the
    rotation by its heading alone. The transfers run horizontally in a section's level axes: in its
    own x and y axes, which a pitched or rolled section tilts, a point's horizontal coordinates would
    take in its height (a foot 0.54 m below a section pitched 2.2° moved 21 mm on the first frame of
    its transfer, where it is at rest in the world) and turned back through the horizontal part of
    those axes would not return to where they came from. For a level section the two are the same."""
    heading = np.arctan2(T[..., 1, 0], T[..., 0, 0])
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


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

    # -- footholds (eq. 11) and transfers ------------------------------------------------------
    # The poses they need are gathered for a block's lift-offs and touchdowns at once (`_plan`); the
    # arithmetic is scalar, one change at a time, in frame order.
    def _offsets(self, ks: np.ndarray, legs: np.ndarray) -> np.ndarray:
        """(m, 4, 4) leg legs[j]'s section in the root's frame at frame ks[j] (m,) (the bend's)."""
        parents = [self.legs[i].parent for i in legs]
        if len(set(parents)) == 1:
            return self.bend.offsets_at(ks, parents[0])
        out = np.empty((len(ks), 4, 4))
        for parent in set(parents):
            at = np.array([p == parent for p in parents])
            out[at] = self.bend.offsets_at(ks[at], parent)
        return out

    def _section_poses(self, ks: list[int], legs: list[int]) -> list[list[list[float]]]:
        """Leg legs[j]'s section in the world at frame ks[j] (4 × 4 nested lists each)."""
        if not ks:
            return []
        k = np.array(ks, dtype=int)
        return (self.body.poses_at(k) @ self._offsets(k, np.array(legs, dtype=int))).tolist()

    def _mid_stance_after(self, i: int, k_touch: int) -> float:
        """f1 (a fractional frame): leg i's next mid-stance after its touchdown at frame k_touch."""
        return self.schedule.cycle_at(i, k_touch * self.dt).t_next / self.dt

    def _footholds(self, legs: list[int], k_touch: list[int]) -> list[list[float]]:
        """Eq. 11 for legs touching down at frames k_touch, each (3 floats) in the world: the reference
        leg position in the world at f1 = touchdown + support / 2, on the ground, moved with the centre
        of mass on a bend (`centred`). The reference is taken about the hip with the section level: the
        hip where the section puts it at f1, the reference foot's offset from it (section axes) turned by
        the section's heading alone. Turned with the section's pitch and roll as well, a section pitched
        at mid-stance would swing the whole stroke by the leg's height × sin(pitch): the PODA bound's
        front section, 6.6° nose down at its pair's mid-stance (the bounce of eq. 12–13), put the front
        strokes 61 mm back and their lift-offs at the edge of the legs' reach. A level section places
        them as before."""
        if not legs:
            return []
        f1 = [self._mid_stance_after(i, k) for i, k in zip(legs, k_touch)]
        k0 = [math.floor(f) for f in f1]
        k1 = np.array([round(f) for f in f1], dtype=int)
        m = len(legs)
        body = self.body.poses_at(np.array(k0 + [k + 1 for k in k0], dtype=int)).tolist()
        S = self._offsets(k1, np.array(legs, dtype=int)).tolist()
        delta = self.centred.offsets_at(k1).tolist()                     # about the centre of mass
        out = []
        for j, i in enumerate(legs):
            T, Sj, (d0, d1) = pose_between(body[j], body[m + j], f1[j] - k0[j]), S[j], delta[j]
            TS = [[sum(T[a][b] * Sj[b][e] for b in range(4)) for e in range(4)] for a in range(2)]
            hip_s = self.legs[i].base[:3, 3].tolist()                       # the hip in the section
            ref = np.asarray(self.legs[i].reference_in_parent).tolist()
            hip = [TS[a][0] * hip_s[0] + TS[a][1] * hip_s[1] + TS[a][2] * hip_s[2] + TS[a][3] for a in range(2)]
            cs, ss = _heading(TS)                                          # the reference from the hip, level
            r0, r1 = ref[0] - hip_s[0], ref[1] - hip_s[1]
            cb, sb = _heading(T)                                           # about the centre of mass, level
            out.append([hip[0] + cs * r0 - ss * r1 + cb * d0 - sb * d1,
                        hip[1] + ss * r0 + cs * r1 + sb * d0 + cb * d1, float(self.foot_radius[i])])
        return out

    def _plan(self, lifting: list[int], k_lift: list[int], landing: list[int], k_land: list[int]) -> _Plan:
        """What the lift-offs of legs `lifting` at frames k_lift plan whatever their feet (their touchdown
        frames, eq. 11 footholds, and their sections at lift-off, touchdown and the frames after each),
        with the sections of legs `landing` at frames k_land."""
        k_touch = [self._touchdown_after(k, i) for i, k in zip(lifting, k_lift)]
        sections = self._section_poses(k_lift + [k + 1 for k in k_lift] + k_touch + [k + 1 for k in k_touch]
                                       + k_land, lifting * 4 + landing)
        return _Plan(k_touch, self._footholds(lifting, k_touch), sections, len(lifting))

    def _lift_off(self, i: int, k_lift: int, foot_w: list[float], plan: _Plan, a: int) -> Swinging:
        """Leg i lifting off at frame k_lift from foot_w (3 floats), the a-th lift-off of `plan`: its transfer
        to the eq. 11 foothold, leaving and landing at rest in the world."""
        k_touch, hold, T, m = plan.k_touch[a], plan.holds[a], plan.sections, plan.n_lifts
        A, A1 = _in_section(T[a], foot_w), _in_section(T[m + a], foot_w)
        B, B1 = _in_section(T[2 * m + a], hold), _in_section(T[3 * m + a], hold)
        dt = self.dt
        V0 = ((A1[0] - A[0]) / dt, (A1[1] - A[1]) / dt)                   # planted foot seen from the body
        V1 = ((B1[0] - B[0]) / dt, (B1[1] - B[1]) / dt)
        return Swinging(self.steps[i].adapt(A, B, V0, V1, (k_touch - k_lift) * dt), k_lift, k_touch, np.array(hold))

    def _touch_down(self, i: int, swing: Swinging, T: list[list[float]]) -> Planted:
        """Leg i landing with its section at T (4 × 4 nested lists) in the world: planted where its transfer
        puts the foot at φ = 1 (the planned foothold when the body went where it was predicted)."""
        x, y, height = swing.transfer.landing()
        c, s = _heading(T)                                                 # the section's level axes
        return Planted(np.array([c * x - s * y + T[0][3], s * x + c * y + T[1][3],
                                 float(self.foot_radius[i]) + height]))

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
        holds = self._footholds(list(range(L)), placed)
        self.states = [Planted(np.array(h)) for h in holds]
        up = [i for i in range(L) if lifts[i] is not None]
        k_up = [k for k in lifts if k is not None]
        plan = self._plan(up, k_up, [], [])
        for a, (i, k) in enumerate(zip(up, k_up)):
            self.states[i] = self._lift_off(i, k, holds[i], plan, a)

    def advance(self, k0: int, support: np.ndarray) -> tuple[Segments, list[LegChange], list[tuple[int, int]]]:
        """Touchdowns and lift-offs in frame order over the block of frames k0 … with the gait's
        support (n, L): the legs' segments, the changes made (to undo them), and the landings
        (frame in the block, leg). What the block's lift-offs plan whatever the feet is gathered first,
        for all of them at once (`_plan`)."""
        before = np.vstack([self.contact[None], support])
        edges = np.argwhere(before[1:] != before[:-1]).tolist()                # [j, leg], frame order
        lift = [bool(before[j, i]) for j, i in edges]                          # a lift-off, else a touchdown
        up = [e for e, f in zip(edges, lift) if f]
        down = [e for e, f in zip(edges, lift) if not f]
        plan = self._plan([i for _, i in up], [k0 + j for j, _ in up], [i for _, i in down], [k0 + j for j, _ in down])
        segments: Segments = [[(0, s)] for s in self.states]
        changes: list[LegChange] = []
        landed: list[tuple[int, int]] = []
        a = b = 0
        for (j, i), lifting in zip(edges, lift):
            k, state = k0 + j, self.states[i]
            changes.append(LegChange(k, i, state))
            if lifting:
                assert isinstance(state, Planted)
                new: LegState = self._lift_off(i, k, state.foot_w.tolist(), plan, a)
                a += 1
            else:
                assert isinstance(state, Swinging)
                new = self._touch_down(i, state, plan.sections[4 * plan.n_lifts + b])
                landed.append((j, i))
                b += 1
            self.states[i] = new
            segments[i].append((j, new))
        return segments, changes, landed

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
            target_w[frame, leg, :2] = np.einsum("mij,mj->mi", level(T), H) + T[:, :2, 3]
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
