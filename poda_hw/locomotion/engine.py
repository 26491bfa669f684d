"""The PODA engine: frame by frame, the body pose and every joint angle of a walking figure.

Per frame k (t = k / rate_hz):
1. the gait says which legs support (eq. 9);
2. the body's pose comes from the body model, computed ahead of the legs (fig. 13);
3. a supporting foot stays where it was placed in the world (eq. 10): its target in the leg's hip
   frame is the world foothold carried through the body's current pose;
4. at lift-off a leg plans its foothold (eq. 11) — the reference leg position carried to the world
   at the predicted body pose at f1 = t + transfer + support/2 — and adapts its step's Catmull-Rom
   trajectory from the lift-off point to it (`poda_hw.locomotion.step`);
5. every leg is solved by pseudoinverse IK with its centre angles (eq. 6), from the previous frame's
   angles; chains that are not legs hold their centre angles.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from ..compiled.leg_kernels import LegSolver
from ..compiled.pose_kernels import ConnectorSolver
from ..errors import PodaError, UnreachableError
from ..figure.model import Figure
from ..limb.ik import rotation_log, solve_ik
from .body import KinematicBody
from .dynamics import DynamicBody, Dynamics
from .gait import Gait, named_gait
from .path import BodyPath, parse_path
from .schedule import EPS_S as SCHEDULE_EPS
from .schedule import Schedule
from .step import Step, Transfer, default_keys, transfers_at

#: IK per frame: at most this many resolved-rate steps, stopping below the tolerance (m)
IK_STEPS_PER_FRAME = 4
IK_TOL_M = 1e-7
DAMPING_FADE_OF_REACH = 0.01
#: a connector (spine) farther than this from its carried section's pose is reported (m, rad)
CONNECTOR_TOL_M = 1e-3
#: a foothold farther than this from what IK reaches counts as unreachable (m)
UNREACHABLE_M = 1e-4
#: defaults when neither the caller nor the figure says: stroke and step height as fractions of the
#: hip height above the ground
STROKE_OF_HEIGHT = 0.4
STEP_HEIGHT_OF_HEIGHT = 0.2
#: the transfer's horizontal overshoot beyond the stroke's ends (step.Step.adapt): checked before a run
STROKE_MARGIN = 1.1
#: frames computed ahead in one go (body poses, footholds, targets, one compiled IK call for them all)
BLOCK_FRAMES = 64
#: the most recent events kept in `Engine.events` (`Engine.event_counts` counts them all)
MAX_EVENTS = 10_000


@dataclass
class Frame:
    """One frame: `t` (s), `index`, `body_in_world` (4, 4), `q` (n_joints,), `feet_in_world`
    (n_legs, 3), `contact` (n_legs,) bool (the gait's support), `residual_m` (n_legs,) IK error."""

    t: float
    index: int
    body_in_world: np.ndarray
    q: np.ndarray
    feet_in_world: np.ndarray
    contact: np.ndarray
    residual_m: np.ndarray


@dataclass
class Event:
    """Something the animator should hear about: `kind` ("unreachable", "limit"), frame, leg, value."""

    kind: str
    index: int
    leg: str
    value: float


@dataclass
class _Leg:
    step: Step
    transfer: Transfer | None = None
    k_lift: int = 0
    k_touch: int = 0
    foothold_w: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class _Block:
    """Frames k0 … k0 + n − 1 computed ahead: body (n, 4, 4), q (n, N), feet (n, L, 3) in the world,
    support and residual (n, L), connector residuals {name: (n,)}, events by frame in the block, and
    the leg-state changes made for it (k, leg, contact, foot, plan before) so a live command can undo
    those from its frame on."""

    k0: int
    body: np.ndarray
    q: np.ndarray
    feet: np.ndarray
    support: np.ndarray
    residual: np.ndarray
    connector: dict
    events: dict
    undo: list
    q_own: np.ndarray = None          # the engine's copy of q: what a caller does to a frame's q stays there

    @property
    def n(self) -> int:
        return len(self.q)


def _max_curvature(path: BodyPath) -> float:
    """The path's largest |curvature| (1/m), sampled at 400 points."""
    return float(np.max(np.abs(path.curvature(np.linspace(0, path.length_m, 400)))))


class Engine:
    """Walk `figure` with `gait` (a name, a figure's custom gait, or a Gait) along `path` (a CLI spec
    or a BodyPath) at `speed` m/s, `rate_hz` frames per second. The body moves under PODA's dynamics
    (`poda_hw.locomotion.dynamics`, parameters from the figure's [dynamics] table or `dynamics`), or, with
    `kinematic=True`, follows the path exactly at the commanded speed (the kinematic model). Unset
    parameters come from the figure's [locomotion] table, then from defaults. Impossible requests
    raise before any frame."""

    def __init__(self, figure: Figure, gait: str | Gait | None = None, path: str | BodyPath | None = None,
                 speed: float | None = None, rate_hz: float = 100.0, *, stroke: float | None = None,
                 period: float | None = None, step_height: float | None = None, kinematic: bool = False,
                 dynamics: Dynamics | None = None):
        if not rate_hz > 0:
            raise PodaError(f"rate must be > 0 Hz, got {rate_hz}")
        self.figure = figure
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        loc = figure.locomotion
        self.legs = figure.legs
        self.foot_radius = np.array([c.foot_radius_m for c in self.legs])
        self.section_in_root = figure.section_poses(figure.reference_q)
        refs = np.array([self.section_in_root[c.parent][:3, :3] @ c.reference_in_parent
                         + self.section_in_root[c.parent][:3, 3] for c in self.legs])
        self.height_m = float(np.mean(self.foot_radius - refs[:, 2]))
        scale = float(np.mean(-refs[:, 2]))
        shape = parse_path(path if path is not None else loc.path)
        self._kmax = _max_curvature(shape)
        self.kinematic = kinematic
        self.dynamics = dynamics if dynamics is not None else figure.dynamics
        # Unset stroke and step height: a fraction of the hip height, shrunk to what every leg reaches
        # (with the margins the transfer's overshoot, the outer legs of turns and the body's bounce
        # under the dynamics need) so that the defaults always work.
        free_stroke = stroke is None and loc.stroke_m is None
        self.stroke_m = stroke if stroke is not None else loc.stroke_m
        if free_stroke:
            self.stroke_m = min(STROKE_OF_HEIGHT * scale, self._reachable_stroke(np.zeros(len(figure.sections))))
        if step_height is None and loc.step_height_m is None:
            up = min(self._reach_along(c, [0, 0, 1]) for c in self.legs)
            step_height = min(STEP_HEIGHT_OF_HEIGHT * scale, up / 1.05)
        self.step_height_m = step_height if step_height is not None else loc.step_height_m
        gait_name = gait if gait is not None else loc.gait
        for _ in range(6):
            self.gait = self._gait(gait_name, speed, period)
            self.schedule = Schedule(self.gait)
            self.path = shape if shape.has_speed else shape.with_speed(self.gait.speed_mps)
            self.body = self._body()
            if not free_stroke or kinematic:
                break
            fits = self._reachable_stroke(self._vertical_range()[1])
            if self.stroke_m <= fits * (1 + 1e-9):
                break
            self.stroke_m = fits
        self._legs = [_Leg(Step(c.step_keys or default_keys(self.stroke_m, self.step_height_m),
                                c.center, c.gain)) for c in self.legs]
        self.events: deque[Event] = deque(maxlen=MAX_EVENTS)
        self.event_counts: Counter[str] = Counter()
        self._preflight()
        self.index = 0
        self._solver = LegSolver(figure)
        self._sec_fixed = np.array([self.section_in_root[c.parent] for c in self.legs])   # (L, 4, 4)
        # sections carried by connectors on the root (the PODA animal's rear on its spine): the
        # connector's yaw joints (axes along the root's z at the centre pose) bend with the path
        self._carrier = {c.child: c for c in figure.chains if c.child is not None and c.parent == figure.root.name}
        self._connectors = {c.name: ConnectorSolver(c) for c in self._carrier.values()}
        self._yaw_joints = {}
        self._folded = {}                     # the connector with its other joints at their centres
        for c in self._carrier.values():
            axes = c.frames(c.center)[:-1, :3, 2]
            yaw = np.flatnonzero(np.abs(axes[:, 2]) > 0.9)
            self._folded[c.name] = c.folded(c.clip(c.center), yaw)
            self._yaw_joints[c.name] = (yaw, np.sign(axes[yaw, 2]),
                                        float(np.hypot(*self.section_in_root[c.child][:2, 3])))
        self._chunks: dict[tuple, np.ndarray] = {}     # (section, k0 a multiple of BLOCK_FRAMES): (B, 4, 4)
        self.connector_residual_m = {c.name: 0.0 for c in self._carrier.values()}
        self.q = figure.reference_q.copy()
        self.contact = np.zeros(len(self.legs), dtype=bool)
        self.foot_w = np.zeros((len(self.legs), 3))
        self._block: _Block | None = None
        self._start()

    # -- set-up ------------------------------------------------------------------------------
    def _gait(self, gait, speed, period) -> Gait:
        fig, loc = self.figure, self.figure.locomotion
        if isinstance(gait, Gait):
            base = gait
        elif gait in fig.gaits:
            base = fig.gaits[gait]
        else:
            base = named_gait(str(gait), fig.hips_in_body(), fig.leg_names)
        if base.n_legs != len(self.legs):
            raise PodaError(f"gait '{base.name}' has {base.n_legs} legs, the figure {len(self.legs)}")
        speed = speed if speed is not None else (loc.speed_mps if period is None else None)
        period = period if period is not None else (loc.period_s if speed is None else None)
        if speed is not None and speed == 0.0:
            g = base.with_(stroke_m=0.0, speed_mps=0.0, period_s=period or base.period_s)
        elif speed is not None and period is not None:     # both given: the stroke follows (eq. 7)
            g = base.with_(speed_mps=float(speed), period_s=float(period))
        elif speed is not None:
            g = base.with_(stroke_m=self.stroke_m, speed_mps=float(speed))
        else:
            g = base.with_(stroke_m=self.stroke_m, period_s=float(period or base.period_s))
        return self._force_timing(g)

    def _force_timing(self, g: Gait) -> Gait:
        """With the animator's vertical leg force F, eq. 13 fixes the transfer: a leg's net upward
        acceleration in support, a = F/m_s − g/N_s, must carry the body through its fall, so
        transfer = (a / (g/N_s)) · support. The support (eq. 7) and speed are kept; the period follows."""
        F = self.dynamics.vertical_force_n
        if F is None or self.kinematic:
            return g
        names = [s.name for s in self.figure.sections]
        total = self.dynamics.mass_kg if self.dynamics.mass_kg is not None else sum(s.mass_kg for s in self.figure.sections)
        share = [s.mass_kg / sum(x.mass_kg for x in self.figure.sections) for s in self.figure.sections]
        sec = names.index(self.legs[0].parent)
        n_on = sum(1 for c in self.legs if c.parent == self.legs[0].parent)
        m_s, gs = total * share[sec], self.dynamics.gravity_mps2 / n_on
        a = F / m_s - gs                                                   # eq. 12, this leg's share
        if a <= 0:
            raise PodaError(f"--vertical-force {F:g} N cannot lift the body: each of the {n_on} legs on "
                            f"section {names[sec]} must push more than its share of the weight, "
                            f"{m_s * gs:.3g} N (eq. 12)")
        return g.with_(support_s=g.support_s, transfer_s=a / gs * g.support_s)

    def _body(self):
        if self.kinematic:
            return KinematicBody(self.path, self.dt, self.height_m)
        names = [s.name for s in self.figure.sections]
        return DynamicBody(self.path, self.schedule, self.dt, self.height_m, self.dynamics,
                           [names.index(c.parent) for c in self.legs], [s.mass_kg for s in self.figure.sections],
                           [self.section_in_root[n] for n in names])

    def _reachable_stroke(self, rise_m: np.ndarray) -> float:
        """The longest stroke every leg reaches with its section raised by rise_m (S,), with margins."""
        names = [s.name for s in self.figure.sections]
        out = np.inf
        for c in self.legs:
            low = [0.0, 0.0, -float(rise_m[names.index(c.parent)])]
            fore_aft = min(self._reach_along(c, [1, 0, 0], low), self._reach_along(c, [-1, 0, 0], low))
            out = min(out, 2 * fore_aft / (STROKE_MARGIN * self._turn_factor(c) * 1.05))
        return float(out)

    def _turn_factor(self, c) -> float:
        """How much farther than the stroke leg c's foot travels on the path's tightest turn."""
        return 1.0 + abs((self.section_in_root[c.parent] @ c.base)[1, 3]) * self._kmax

    def _preflight(self) -> None:
        """Refuse what cannot work before the first frame: strokes and steps out of reach, transfers
        faster than the figure's feet may move."""
        g, loc = self.gait, self.figure.locomotion
        z_lo, z_hi = self._vertical_range()
        names = [s.name for s in self.figure.sections]
        for c, leg in zip(self.legs, self._legs):
            half = 0.5 * g.stroke_m * self._turn_factor(c) * STROKE_MARGIN
            ref = c.reference_in_parent
            lo, hi = z_lo[names.index(c.parent)], z_hi[names.index(c.parent)]
            for name, offset in (("rear end of the stroke", [-half, 0, -hi]), ("front end of the stroke", [half, 0, -hi]),
                                 ("top of the step", [0, 0, leg.step.height_m - lo])):
                target = ref + np.array(offset)
                _, residual = solve_ik(c, target, self.figure.q_of(self.figure.reference_q, c.name))
                if residual > UNREACHABLE_M:
                    bob = (f"; the body rises {hi * 1000:.0f} mm and sinks {-lo * 1000:.0f} mm under this gait's "
                           f"dynamics (the bounce grows with the period squared: try a shorter --period, "
                           f"or --kinematic)" if hi - lo > 1e-4 else "")
                    raise UnreachableError(
                        f"leg {c.name}: the {name} ({np.round(target, 4).tolist()} m in its section) is "
                        f"{residual * 1000:.1f} mm out of reach within the joint limits; shorten the stroke "
                        f"(now {g.stroke_m:.3f} m) or the step height (now {leg.step.height_m:.3f} m){bob}")
            if loc.max_foot_speed_mps is not None and g.transfer_s > 0:
                need = (leg.step.arclength_m + g.speed_mps * g.transfer_s) / g.transfer_s
                if need > loc.max_foot_speed_mps:
                    raise UnreachableError(
                        f"leg {c.name}: the transfer needs a mean foot speed of {need:.3f} m/s, above the "
                        f"figure's max_foot_speed_mps = {loc.max_foot_speed_mps:.3f}; lower the speed or "
                        f"raise the duty factor")

    def _vertical_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(S,), (S,): the lowest and highest height offsets of each section over a cycle."""
        S = len(self.figure.sections)
        if self.kinematic:
            return np.zeros(S), np.zeros(S)
        t0 = getattr(self, "index", 0) * self.dt
        t = t0 + np.linspace(0.0, self.gait.period_s, 200, endpoint=False)
        z = self.body.section_heights(t)                                    # (200, S)
        return z.min(axis=0), z.max(axis=0)

    def _reach_along(self, c, direction, start=(0.0, 0.0, 0.0), step_m: float = 0.002) -> float:
        """How far (m) the foot can go along `direction` in its section from its reference + `start`,
        within the joint limits, to within step_m (continuation from the standing pose in strides
        that halve where they fail; 0 if the start is out of reach)."""
        d = np.asarray(direction, dtype=float)
        origin = c.reference_in_parent + np.asarray(start, dtype=float)
        q, residual = solve_ik(c, origin, self.figure.q_of(self.figure.reference_q, c.name), tol=1e-7,
                               max_iter=60, restarts=0)
        if residual > 1e-5:
            return 0.0
        t, reach = 0.0, c.reach()
        stride = 8 * step_m
        while t < reach and stride >= step_m:
            q_next, residual = solve_ik(c, origin + (t + stride) * d, q, tol=1e-7,
                                        max_iter=30, restarts=0)
            if residual > 1e-5:
                stride /= 2
                continue
            t, q = t + stride, q_next
        return t

    def _pose_between(self, kf: float) -> np.ndarray:
        """The body pose at a fractional frame, interpolated between the frames either side (the
        rotation along the geodesic between them: Rodrigues' formula on w × the relative rotation)."""
        k0 = math.floor(kf)
        w = kf - k0
        A = self.body.pose(k0)
        if w < 1e-12:
            return A
        B = self.body.pose(k0 + 1)
        out = np.eye(4)
        out[:3, 3] = A[:3, 3] + w * (B[:3, 3] - A[:3, 3])
        R = (B[:3, :3] @ A[:3, :3].T).tolist()
        cos = min(max((R[0][0] + R[1][1] + R[2][2] - 1.0) / 2.0, -1.0), 1.0)
        angle = math.acos(cos)
        if angle > math.pi - 1e-5:                                   # the axis from the symmetric part
            x, y, z = rotation_log(np.array(R)) / angle
        elif angle > 1e-12:
            f = 1.0 / (2.0 * math.sin(angle))
            x, y, z = (R[2][1] - R[1][2]) * f, (R[0][2] - R[2][0]) * f, (R[1][0] - R[0][1]) * f
        else:
            out[:3, :3] = A[:3, :3]
            return out
        s, c = math.sin(w * angle), 1.0 - math.cos(w * angle)
        rot = np.array([[1 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y],
                        [c * x * y + s * z, 1 - c * (x * x + z * z), c * y * z - s * x],
                        [c * x * z - s * y, c * y * z + s * x, 1 - c * (x * x + y * y)]])
        out[:3, :3] = rot @ A[:3, :3]
        return out

    def _offset(self, k: int, section: str) -> np.ndarray:
        """(4, 4) the section in the root's frame at frame k: its centre pose, or, for a section a
        connector carries (the PODA animal's rear on its spine), where the connector's bend puts it
        (computed for the whole block of frames around k at once, and kept)."""
        if section not in self._carrier:
            return self.section_in_root[section]
        k = int(k)
        return self._chunk(section, k - k % BLOCK_FRAMES)[k % BLOCK_FRAMES]

    def _chunk(self, section: str, k0: int) -> np.ndarray:
        """(BLOCK_FRAMES, 4, 4) a carried section's offsets for frames k0 … (k0 a multiple of
        BLOCK_FRAMES), computed once and kept until forgotten or a live change."""
        T = self._chunks.get((section, k0))
        if T is None:
            c = self._carrier[section]
            yaw_idx = self._yaw_joints[c.name][0]
            q = self._bend(k0, BLOCK_FRAMES, c)[:, yaw_idx]
            T = self._chunks[(section, k0)] = self._folded[c.name].forward_many(q) @ c.child_in_end
        return T

    def _offsets_block(self, k0: int, n: int) -> dict[str, np.ndarray]:
        """{carried section: (n, 4, 4)} `_offset` for frames k0 … k0 + n − 1."""
        a = k0 - k0 % BLOCK_FRAMES
        starts = range(a, k0 + n, BLOCK_FRAMES)
        return {section: np.concatenate([self._chunk(section, c0) for c0 in starts])[k0 - a:k0 - a + n]
                for section in self._carrier}

    def _bend(self, k0: int, n: int, c) -> np.ndarray:
        """(n, c.n) a connector's joint angles at frames k0 … k0 + n − 1: its centre angles with the
        path's turn spread evenly over its yaw joints — the carried section heads where the path was
        the section's distance behind (Δψ = −κ·L), so in a turn the rear follows the front and the
        spine curves."""
        yaw_idx, signs, back_m = self._yaw_joints[c.name]
        s_m = self.body.progress(k0, n)
        s_m = s_m if self.path.closed else np.minimum(s_m, self.path.length_m)
        turn = -np.asarray(self.path.curvature(s_m), dtype=float) * back_m
        q = np.tile(c.center, (n, 1))
        q[:, yaw_idx] += signs * turn[:, None] / max(len(yaw_idx), 1)
        return np.clip(q, c.lower, c.upper)

    def _section_pose(self, k: int, c) -> np.ndarray:
        return self.body.pose(k) @ self._offset(k, c.parent)

    def _support(self, k: int) -> np.ndarray:
        return self.schedule.in_support(k * self.dt)

    def _horizon(self, i: int) -> int:
        """Frames to search for leg i's next change: a bit over its longest cycle."""
        return int(np.ceil(2 * self.schedule.gait_of(i).period_s / self.dt)) + 2

    def _touchdown_after(self, k_lift: int, i: int) -> int:
        """The first frame after lift-off frame k_lift where leg i supports again: the first frame at
        or after its cycle's touchdown (support from t ≥ t_touch − ε, the schedule's convention)."""
        edge = self.schedule.cycle_at(i, k_lift * self.dt).t_touch - SCHEDULE_EPS
        k = max(math.ceil(edge / self.dt) - 1, k_lift + 1)
        while k * self.dt < edge:
            k += 1
        return k

    def _last_change(self, k: int, i: int, to_support: bool) -> int:
        """Last frame ≤ k where leg i's support state became `to_support`."""
        n = self._horizon(i)
        ks = k - np.arange(n + 1)
        sup = self.schedule.leg_support(i, ks * self.dt)
        hit = np.nonzero((sup[:-1] == to_support) & (sup[1:] != to_support))[0]
        return int(ks[hit[0]]) if len(hit) else k - n

    def _foothold(self, i: int, k_touch: int) -> np.ndarray:
        """Eq. 11: the reference leg position in the world at f1 = touchdown + support / 2, on the ground."""
        c = self.legs[i]
        f1 = self.schedule.cycle_at(i, k_touch * self.dt).t_next / self.dt      # the next mid-stance
        T = self._pose_between(f1)
        S = self._offset(int(round(f1)), c.parent)
        p = T[:2, :3] @ (S[:3, :3] @ c.reference_in_parent + S[:3, 3]) + T[:2, 3]
        return np.array([p[0], p[1], self.foot_radius[i]])

    def _in_section(self, k: int, c, p_w: np.ndarray) -> np.ndarray:
        """(2,) the horizontal part of world point p_w (3,) in leg c's section frame at frame k."""
        T = self._section_pose(k, c)
        return (p_w - T[:3, 3]) @ T[:3, :2]

    def _plan_transfer(self, i: int, k_lift: int, foot_w: np.ndarray) -> None:
        c, leg = self.legs[i], self._legs[i]
        k_touch = self._touchdown_after(k_lift, i)
        hold = self._foothold(i, k_touch)
        A, B = self._in_section(k_lift, c, foot_w), self._in_section(k_touch, c, hold)
        V0 = (self._in_section(k_lift + 1, c, foot_w) - A) / self.dt            # planted foot seen from the body
        V1 = (self._in_section(k_touch + 1, c, hold) - B) / self.dt
        leg.transfer = leg.step.adapt(A, B, V0, V1, (k_touch - k_lift) * self.dt)
        leg.k_lift, leg.k_touch, leg.foothold_w = k_lift, k_touch, hold

    def _transfer_end(self, i: int, k: int) -> np.ndarray:
        """World point where leg i's transfer puts the foot at φ = 1 with the body's pose at frame k
        (the planned foothold when the body went where it was predicted)."""
        H, height = self._legs[i].transfer.end()
        T = self._section_pose(k, self.legs[i])
        p = T[:2, :2] @ H + T[:2, 3]
        return np.array([p[0], p[1], self.foot_radius[i] + height])

    def _start(self) -> None:
        """Frame 0 mid-stride, as if the figure had always walked: planted feet where their last
        placement put them, swinging feet on their way."""
        support = self._support(0)
        for i, c in enumerate(self.legs):
            k_touch = self._last_change(0, i, True)
            if support[i]:
                self.foot_w[i] = self._foothold(i, k_touch)
                self.contact[i] = True
            else:
                k_lift = self._last_change(0, i, False)
                prev_touch = self._last_change(k_lift - 1, i, True)
                self._plan_transfer(i, k_lift, self._foothold(i, prev_touch))
                self.contact[i] = False
        body = self.body.pose(0)
        T_ws = (body @ np.array([self._offset(0, c.parent) for c in self.legs]))[None]
        targets, _, _ = self._targets(np.zeros(1, dtype=int), T_ws, [[(0, self._leg_state(i))] for i in range(len(self.legs))])
        for i, c in enumerate(self.legs):
            sl = self.figure.slices[c.name]
            self.q[sl], _ = solve_ik(c, targets[0, i], self.q[sl], tol=1e-9, max_iter=200)

    # -- per frame, in blocks of frames -------------------------------------------------------
    def _leg_state(self, i: int) -> tuple:
        """What drives leg i's foot from now on: ("support", world foothold (3,)) or
        ("transfer", Transfer, lift-off frame, touchdown frame)."""
        if self.contact[i]:
            return ("support", self.foot_w[i].copy())
        leg = self._legs[i]
        return ("transfer", leg.transfer, leg.k_lift, leg.k_touch)

    def _targets(self, ks: np.ndarray, T_ws: np.ndarray, segments: list[list[tuple]]):
        """Every foot's target in its section frame (n, L, 3) at frames ks (n,) with the sections'
        world poses T_ws (n, L, 4, 4), and the figure's centre angles and gains (n, N) — a swinging
        leg's interpolated between its step's keys. segments[i]: (first frame in ks, leg state) in
        order. A planted foot stays where it was placed in the world (eq. 10); a swinging foot
        follows its transfer (poda_hw.locomotion.step), its height above the ground in the world."""
        n, L = len(ks), len(self.legs)
        target_w = np.empty((n, L, 3))
        centers = np.tile(self.figure.center, (n, 1))
        gains = np.tile(self.figure.gain, (n, 1))
        swings = []                                   # (leg, first frame, end frame, transfer, phases)
        for i in range(L):
            ends = [j for j, _ in segments[i][1:]] + [n]
            for (j0, state), j1 in zip(segments[i], ends):
                if j1 <= j0:
                    continue
                if state[0] == "support":
                    target_w[j0:j1, i] = state[1]
                else:
                    _, transfer, k_lift, k_touch = state
                    swings.append((i, j0, j1, transfer, (ks[j0:j1] - k_lift) / max(k_touch - k_lift, 1)))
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
                    sl = self.figure.slices[self.legs[i].name]
                    centers[j0:j1, sl], gains[j0:j1, sl] = transfer.step.centers_gains(lam[start:start + j1 - j0])
                start += j1 - j0
        targets = np.einsum("nlji,nlj->nli", T_ws[..., :3, :3], target_w - T_ws[..., :3, 3])
        return targets, centers, gains

    def _compute_block(self, k0: int, n: int) -> _Block:
        """Frames k0 … k0 + n − 1: the gait's support (eq. 9), the body's poses (computed ahead,
        fig. 13), touchdowns and lift-offs in frame order (footholds by eq. 11), every foot's target,
        then the IK of eq. 6 for all the block's frames in one compiled call per chain family —
        legs (up to IK_STEPS_PER_FRAME steps a frame, damping faded with the small per-frame error so
        near-stretched legs track exactly) and connectors (the spine, a full-pose target with its
        centre angles), each frame from the previous frame's angles."""
        L, N = len(self.legs), self.figure.n_joints
        ks = np.arange(k0, k0 + n)
        support = self.schedule.support_block(ks * self.dt)                  # (n, L)
        body = self.body.poses(k0, n)                                          # (n, 4, 4)
        offsets = self._offsets_block(k0, n)
        sections = np.repeat(self._sec_fixed[None], n, axis=0)                 # (n, L, 4, 4) in the root
        for i, c in enumerate(self.legs):
            if c.parent in offsets:
                sections[:, i] = offsets[c.parent]
        T_ws = body[:, None] @ sections
        segments = [[(0, self._leg_state(i))] for i in range(L)]
        undo, landed = [], []
        before = np.vstack([self.contact[None], support])
        for j, i in np.argwhere(before[1:] != before[:-1]):
            k, leg = k0 + int(j), self._legs[i]
            undo.append((k, i, bool(self.contact[i]), self.foot_w[i].copy(),
                         (leg.transfer, leg.k_lift, leg.k_touch, leg.foothold_w)))
            if support[j, i]:                     # touchdown: where the transfer ends
                self.foot_w[i] = self._transfer_end(i, k)
                landed.append((int(j), int(i)))
            else:                                 # lift-off: plan the next foothold
                self._plan_transfer(i, k, self.foot_w[i].copy())
            self.contact[i] = support[j, i]
            segments[i].append((int(j), self._leg_state(i)))
        targets, centers, gains = self._targets(ks, T_ws, segments)
        q = np.empty((n, N))
        residual = np.empty((n, L))
        locked = np.empty((n, L, self._solver.n_max), dtype=bool)
        feet_s = np.empty((n, L, 3))
        self._solver.track_block(self.q, targets, centers, gains, steps=IK_STEPS_PER_FRAME, tol_m=IK_TOL_M,
                                 fade_of_reach=DAMPING_FADE_OF_REACH, q_out=q, residual_out=residual,
                                 locked_out=locked, feet_out=feet_s)
        connector, events = {}, {}
        for section, c in self._carrier.items():
            sl = self.figure.slices[c.name]
            q_c, r_c = np.empty((n, c.n)), np.empty(n)
            self._connectors[c.name].track_block(self.q[sl], offsets[section] @ np.linalg.inv(c.child_in_end),
                                                 q_out=q_c, residual_out=r_c)
            q[:, sl] = q_c
            connector[c.name] = r_c
            for j in np.flatnonzero(r_c > CONNECTOR_TOL_M):
                events.setdefault(int(j), []).append(Event("connector", k0 + int(j), c.name, float(r_c[j])))
        for j, i in np.argwhere(locked.any(axis=2)):
            events.setdefault(int(j), []).append(Event("limit", k0 + int(j), self.legs[i].name, float(locked[j, i].sum())))
        for j, i in landed:
            if residual[j, i] > UNREACHABLE_M:
                events.setdefault(j, []).append(Event("unreachable", k0 + j, self.legs[i].name, float(residual[j, i])))
        feet = np.einsum("nlij,nlj->nli", T_ws[..., :3, :3], feet_s) + T_ws[..., :3, 3]
        return _Block(k0, body, q, feet, support, residual, connector, events, undo, q.copy())

    def step(self) -> Frame:
        """The next frame (computed with the BLOCK_FRAMES − 1 after it, when it is the first of a block)."""
        k = self.index
        b = self._block
        if b is None or not b.k0 <= k < b.k0 + b.n:
            b = self._block = self._compute_block(k, BLOCK_FRAMES)
        j = k - b.k0
        if j in b.events:
            for e in b.events[j]:
                self.events.append(e)
                self.event_counts[e.kind] += 1
        for name, r in b.connector.items():
            if r[j] > self.connector_residual_m[name]:
                self.connector_residual_m[name] = float(r[j])
        self.q = b.q_own[j]
        frame = Frame(k * self.dt, k, b.body[j], b.q[j], b.feet[j], b.support[j], b.residual[j])
        self.index += 1
        if k % 64 == 0:
            old = k - int(np.ceil(2 * self.gait.period_s * self.rate_hz)) - 2
            self.body.forget_before(old)
            self.schedule.forget_before(old * self.dt - 1.0)      # (the kinematic body does not)
            for key in [x for x in self._chunks if x[1] + BLOCK_FRAMES < old]:
                del self._chunks[key]
        return frame

    def _rewind_block(self) -> None:
        """Undo what the computed-ahead block did from the current frame on (before a live change)."""
        b, k = self._block, self.index
        if b is None:
            return
        for k_event, i, contact, foot, plan in reversed(b.undo):
            if k_event < k:
                break
            leg = self._legs[i]
            self.contact[i], self.foot_w[i] = contact, foot
            leg.transfer, leg.k_lift, leg.k_touch, leg.foothold_w = plan
        self._block = None

    def command(self, *, gait: str | Gait | None = None, speed: float | None = None,
                period: float | None = None, path: str | BodyPath | None = None) -> None:
        """Change the walk while it runs (the paper's live parameters). From the next frame on the
        body's predictions are computed again; a new gait or period reaches each leg at its next
        mid-stance, the start of its push (poda_hw.locomotion.schedule), so no foot slips and no joint jumps; a
        new speed alone keeps the period and duty factor, the stroke follows (eq. 7), and the body
        reaches it force-limited (eq. 14–15). Under the dynamics the body's height cross-fades from
        the old gait's superposition to the new one's while the legs shift phase. A new `path` (a
        CLI spec or a BodyPath, given from the origin heading +x) is walked from where the body is
        at the next frame, heading where it heads; the feet already placed stay. Refused, changing
        nothing, when the new walk is out of the legs' reach."""
        if gait is None and period is None and speed is None and path is None:
            return
        old = (self.gait, self.path, self.stroke_m, self._kmax)
        k = self.index
        if gait is None and period is None:
            new = self.gait
            if speed is not None:
                new = self.gait.with_(speed_mps=float(speed), keep=("duty", "period_s"))
                self.stroke_m = new.stroke_m
        else:
            name = gait if gait is not None else self.gait
            new = self._gait(name, speed if speed is not None or period is not None else self.gait.speed_mps,
                             period)
        self.gait = new
        if path is not None:
            T = self.body.pose(k)
            shape = parse_path(path) if not isinstance(path, BodyPath) else path
            self.path = shape.placed(T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0]))
            self._kmax = _max_curvature(self.path)
        if self.path.speed_keys is None:
            self.path = self.path.with_speed(new.speed_mps)
        try:
            self._preflight()
        except PodaError:
            self.gait, self.path, self.stroke_m, self._kmax = old
            raise
        self._rewind_block()
        if gait is not None or period is not None:
            anchor = self.schedule.shift(new, k * self.dt)
            if not self.kinematic:
                self.body.shift_vertical(new, anchor, k * self.dt, k * self.dt + 3 * new.period_s)
        if path is not None:
            self.body.restart(k, self.path)
        else:
            self.body.path = self.path
            self.body.rewind(k)
        for key in [x for x in self._chunks if x[1] + BLOCK_FRAMES > k]:
            del self._chunks[key]

    def run(self, seconds: float) -> Iterator[Frame]:
        """Frames for `seconds` of animation (round(seconds × rate_hz) frames)."""
        for _ in range(int(round(seconds * self.rate_hz))):
            yield self.step()
