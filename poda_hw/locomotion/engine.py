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

The jobs live apart: the walk plan and its checks (`plan`, `reach`), the body model
(`body.BodyModel`: `body.KinematicBody`, `dynamics.DynamicBody`), the legs' states and footholds
(`footholds`), the connectors' bend (`bend`). The engine computes frames in blocks of `block_frames`
and hands them out read-only.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from ..compiled import body_kernels
from ..compiled.leg_kernels import LegSolver
from ..config.bounds import MAX_RATE_HZ, MIN_FRAMES_PER_PERIOD, MIN_RATE_HZ
from ..config.tomlpos import key_lines
from ..errors import PodaError, UnreachableError
from ..figure.model import Dynamics, Figure
from .aim import Aim
from .bend import ConnectorBend
from .body import CHUNK, BodyModel, KinematicBody
from .centred import CentredFootholds
from .dynamics import DynamicBody
from .footholds import FootholdPlanner, LegChange
from .gait import Gait, named_gait
from .gaitwalk import DEFAULT_LIFT, GaitWalk
from .outlook import Outlook, outlook_of
from .path import BodyPath, parse_path
from .plan import MAX_TURN_PER_PERIOD_RAD, UNREACHABLE_M, WalkPlan, max_curvature, plan_gait
from .posture import Move, Pose, Poser, body_offset
from .reach import LegReach
from .schedule import Schedule
from .soles import Soles
from .stance import StanceBody, braking_limit
from .steer import Steer
from .step import Step, default_keys
from .sway import Sway, check_reach
from .values import Immutable

#: IK per frame: at most this many resolved-rate steps, stopping below the tolerance (m)
IK_STEPS_PER_FRAME = 4
IK_TOL_M = 1e-7
DAMPING_FADE_OF_REACH = 0.01
#: a connector (spine) farther than this from its carried section's pose is reported (m, rad)
CONNECTOR_TOL_M = 1e-3
#: defaults when neither the caller nor the figure says: stroke and step height as fractions of the
#: hip height above the ground
STROKE_OF_HEIGHT = 0.4
STEP_HEIGHT_OF_HEIGHT = 0.2
#: frames computed ahead in one go (body poses, footholds, targets, one compiled IK call for them all)
BLOCK_FRAMES = 64
#: a gait change cross-fades the body's height over this many of the new gait's periods
FADE_PERIODS = 3
#: a gait change whose kept speed is out of reach: checks to find the longest stroke that fits
CAP_STEPS = 5
#: a steered path reaches this many periods (and a block and two body chunks) ahead of the body, with
#: STEER_MARGIN_M more
AHEAD_PERIODS = 5
STEER_MARGIN_M = 0.05
#: a steered path's window is made reaching this many times that far (at a command and when it regrows),
#: so that it regrows once every so much travel, not in a command's walk-through (which would then keep
#: only the blocks before the regrowth, and a copy of the trial)
WINDOW_OF_AHEAD = 2.0
#: a joint's speed limit when neither the caller nor the rig says (rad/s): about half a hobby servo's
#: no-load speed (an XL430-W250 turns 5.97 rad/s at 11.1 V)
DEFAULT_JOINT_SPEED_RAD_S = 3.0
#: a command's walk-through on a fixed path is computed in blocks of up to this many frames (a block's
#: fixed cost, ~1 ms in Python, spread over more frames; the frames do not depend on the block size).
#: Not for flat soles (`Soles.hold` differs by ~1e-8 rad with where its blocks start), nor for a steered
#: path whose window would regrow within the block (it regrows before a block: `step`'s blocks there)
PROBE_BLOCK_FRAMES = 1024
#: a change whose body is this near its straight path, moving and facing along it (m, m/s, rad), has a walk
#: that repeats itself after each leg's next cycle (`Engine._straight_from`): far under the IK's tolerance
STRAIGHT_TOL = 1e-9
#: the most recent events kept in `Engine.events` (`Engine.event_counts` counts them all)
MAX_EVENTS = 10_000


@dataclass
class Frame:
    """One frame: `t` (s), `index`, `body_in_world` (4, 4), `q` (n_joints,), `feet_in_world`
    (n_legs, 3), `contact` (n_legs,) bool (the gait's support), `residual_m` (n_legs,) IK error. From
    the engine the arrays are read-only views of its block."""

    t: float
    index: int
    body_in_world: np.ndarray
    q: np.ndarray
    feet_in_world: np.ndarray
    contact: np.ndarray
    residual_m: np.ndarray


@dataclass
class Event:
    """Something the animator should hear about: `kind` ("unreachable", "limit", "connector", "posture":
    a posture's move that failed its checks from where it really started), frame, leg (or connector,
    or posture), value."""

    kind: str
    index: int
    leg: str
    value: float


@dataclass(frozen=True)
class _Block(Immutable):
    """Frames k0 … k0 + n − 1 computed ahead, all read-only: body (n, 4, 4), q (n, N), feet (n, L, 3)
    in the world, support and residual (n, L), connector residuals {name: (n,)}, events by frame in
    the block, and the legs' changes made for it, so a live command can undo those from its frame on.
    Never changed once made: the engine's copies share it."""

    k0: int
    body: np.ndarray
    q: np.ndarray
    feet: np.ndarray
    support: np.ndarray
    residual: np.ndarray
    connector: dict[str, np.ndarray]
    events: dict[int, list[Event]]
    changes: list[LegChange]

    @property
    def n(self) -> int:
        return len(self.q)


@dataclass(frozen=True)
class EngineState:
    """What the engine is doing, for a live status line: `speed_mps` and `turn_rate_dps` commanded
    (0 while stopping or stopped), the `gait` name, the `posture` name (or None), and `mode`:
    "walking", "stopping" (braking, legs finishing their steps), "standing" (settled), "starting"
    (asked to walk, waiting to settle first) or "posing" (moving to or holding a posture); `period_s`,
    `duty` and `gait_speed_mps` the gait's timing, whatever the mode: what a fresh start or a preview
    of the present settings is built from (the studio's Arm and Physics). Plain numbers: a live run
    sends the state from the engine's process every frame."""

    speed_mps: float
    turn_rate_dps: float
    gait: str
    posture: str | None
    mode: str
    period_s: float = 0.0
    duty: float = 0.0
    gait_speed_mps: float = 0.0


@dataclass(frozen=True)
class _Change:
    """A live command, checked: the new `plan`, its `steer` (None on a fixed path), whether it
    re-times the legs (a gait or period) or walks a `new_path` (from `progress_m` along it), the heights
    it was checked for, and when (s) the body's height has faded to the new rhythm (`Engine._shift`)."""

    plan: WalkPlan
    steer: Steer | None
    retimed: bool
    new_path: bool
    z_lo: np.ndarray
    z_hi: np.ndarray
    faded_s: float
    progress_m: float = 0.0


def period_origin(fig: Figure, gait: str | Gait, speed: float | None, period: float | None) -> str:
    """Where a walk's period came from, for a message: the argument, the speed that implied it, the
    figure's key (file:line), or the gait's default."""
    if period is not None:
        return f"period = {period:g} s as given (--period)"
    if speed is not None:
        return f"speed = {speed:g} m/s as given (--speed) with the stroke and duty factor (eq. 7)"
    name = gait.name if isinstance(gait, Gait) else gait
    keys: list[tuple[str, ...]] = [("locomotion", "period_s"), ("locomotion", "speed_mps")]
    if name in fig.gaits:
        keys = [("gaits", name, k) for k in ("period_s", "support_s", "transfer_s", "speed_mps")] + keys
    lines = key_lines(fig.text)
    where = next((f"{fig.source}:{lines[k]}: {'.'.join(k)}" for k in keys if k in lines), None)
    return where or f"gait {name}'s default period"


def _read_only(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


class Engine:
    """Walk `figure` with `gait` (a name, a figure's custom gait, or a Gait) along `path` (a CLI spec
    or a BodyPath) at `speed` m/s, `rate_hz` frames per second. The body moves under PODA's dynamics
    (`poda_hw.locomotion.dynamics`, parameters from the figure's [dynamics] table or `dynamics`), or, with
    `kinematic=True`, follows the path exactly at the commanded speed (the kinematic model). Unset
    parameters come from the figure's [locomotion] table, then from defaults. Impossible requests
    raise before any frame. Frames are computed `block_frames` at a time: the frames do not depend on it
    (to rounding), except a steered walk's (`turn_rate_dps`), whose path window regrows before a block
    (`_steer_ahead`), refitted where it regrows: micrometres apart, growing with the walk. A re-run
    that must equal its frames uses the same `block_frames` (poda_hw.live.performance keeps it)."""

    #: the velocity steering in force (`command(turn_rate_dps=...)`), None on a fixed path
    _steer: Steer | None = None
    #: the heights the walk in force was checked for (`checked_height_m`): the start's, then the last
    #: command taken's
    _checked: tuple[np.ndarray, np.ndarray]
    #: when (s) the last gait or period change is over (`changed_until_s`)
    _changed_until_s: float = -math.inf

    def __init__(self, figure: Figure, gait: str | Gait | None = None, path: str | BodyPath | None = None,
                 speed: float | None = None, rate_hz: float = 100.0, *, stroke: float | None = None,
                 period: float | None = None, step_height: float | None = None, kinematic: bool = False,
                 dynamics: Dynamics | None = None, block_frames: int = BLOCK_FRAMES,
                 joint_speed_rad_s: np.ndarray | None = None):
        if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
            raise PodaError(f"rate {rate_hz:g} Hz: the frame rate must be {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz "
                            f"(config/bounds.py says why)")
        if not block_frames >= 1:
            raise PodaError(f"block_frames must be ≥ 1, got {block_frames}")
        n_joints = figure.n_joints
        speeds = np.full(n_joints, DEFAULT_JOINT_SPEED_RAD_S) if joint_speed_rad_s is None else \
            np.asarray(joint_speed_rad_s, dtype=float)
        if speeds.shape != (n_joints,) or not np.all(np.isfinite(speeds)) or not np.all(speeds > 0):
            raise PodaError(f"joint_speed_rad_s must be {n_joints} positive finite speeds (rad/s), one per joint")
        #: (n_joints,) each joint's speed limit (rad/s) for postures and look-at moves
        self.joint_speed_rad_s = speeds
        self.figure = figure
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.block_frames = int(block_frames)
        self.legs = figure.legs
        self.kinematic = kinematic
        self.dynamics = dynamics if dynamics is not None else figure.dynamics
        self._body_kind: type[BodyModel] = KinematicBody if kinematic else DynamicBody
        self._reach = LegReach(figure)
        self.section_in_root = self._reach.section_in_root
        self.foot_radius = np.array([c.foot_radius_m for c in self.legs])
        refs = np.array([self.section_in_root[c.parent][:3, :3] @ c.reference_in_parent
                         + self.section_in_root[c.parent][:3, 3] for c in self.legs])
        self.height_m = float(np.mean(self.foot_radius - refs[:, 2]))
        self.plan, self.schedule, self.body = self._first_plan(gait, path, speed, period, stroke, step_height,
                                                               float(np.mean(-refs[:, 2])))
        self.events: deque[Event] = deque(maxlen=MAX_EVENTS)
        self.event_counts: Counter[str] = Counter()
        self.index = 0
        self._solver = LegSolver(figure)
        self.bend = ConnectorBend(figure, self.body, self.block_frames)
        #: the legs whose sections stay fixed in the root (no connector carries them), and those sections
        #: side by side, (4, 4F): `_in_world`
        self._fixed_legs = [i for i, c in enumerate(self.legs) if c.parent not in self.bend.carried_sections]
        self._fixed_in_root = np.concatenate([self.section_in_root[self.legs[i].parent] for i in self._fixed_legs]
                                             + [np.zeros((4, 0))], axis=1)
        self.footholds = FootholdPlanner(figure, self.schedule, self.body, self.bend, self.plan.steps, self.dt)
        self.connector_residual_m = {name: 0.0 for name in self.bend.connector_names}
        #: the body's sway over the supporting feet (poda_hw.locomotion.sway), its gain the gait's
        self.sway = Sway(figure, self.schedule, self.bend, self.dt, self.height_m, figure.sway.of(self.gait.name),
                         self.dynamics.gravity_mps2, self.footholds.centred.masses)
        #: the legs with flat soles, held level (poda_hw.locomotion.soles)
        self.soles = Soles(figure, self._solver)
        self.q = figure.reference_q.copy()
        #: the chains that are not legs pointing at a look-at target (`look_at`)
        self.aim = Aim(figure, self.joint_speed_rad_s, self.dt)
        self._block: _Block | None = None
        #: blocks computed after `_block`, in order (a live command's walk-through, kept: `_adopt`)
        self._queued: list[_Block] = []
        self._forces: tuple[np.ndarray, float] | None = None     # (f_max (L,) N, mass kg) for a stop
        # postures (poda_hw.locomotion.posture): the move under way, a posture asked for while stopping
        # (posture, seconds, first frame), the pose of the last frame handed out while posing
        self._move: Move | None = None
        self._pending: tuple | None = None
        self._pose_last: Pose | None = None
        self._poser: Poser | None = None
        self._stand_q: np.ndarray | None = None
        self._rest_pose = np.eye(4)
        #: the posture being moved to or held (None when standing or walking)
        self.posture_name: str | None = None
        # the start's range, kept: a stop's body would answer its braking's
        self._checked = self.body.vertical_range(0.0, self.gait.period_s)
        self._start()
        check_reach(self)

    # -- the walk plan -------------------------------------------------------------------------
    @property
    def gait(self) -> Gait:
        return self.plan.gait

    @property
    def path(self) -> BodyPath:
        return self.plan.path

    @property
    def stroke_m(self) -> float:
        return self.plan.stroke_m

    @property
    def step_height_m(self) -> float:
        return self.plan.step_height_m

    def _timed(self, g: Gait) -> Gait:
        return self._body_kind.timing(g, self.figure, self.dynamics)

    def _first_plan(self, gait: str | Gait | None, path: str | BodyPath | None, speed: float | None,
                    period: float | None, stroke: float | None, step_height: float | None,
                    scale: float) -> tuple[WalkPlan, Schedule, BodyModel]:
        """The starting plan with its schedule and body. Unset stroke and step height: a fraction of
        the hip height (`scale`, m), shrunk to what every leg reaches (with the margins the transfer's
        overshoot, the outer legs of turns and the body's bounce under the model need) so that the
        defaults always work."""
        fig, loc, reach = self.figure, self.figure.locomotion, self._reach
        shape = parse_path(path if path is not None else loc.path)
        kmax = max_curvature(shape)
        gait_name = gait if gait is not None else loc.gait
        # the gait's [gaits.NAME] stroke and step, then [locomotion]'s
        own = fig.gait_walks.get(gait_name, GaitWalk()) if isinstance(gait_name, str) else GaitWalk()
        stroke = next((v for v in (stroke, own.stroke_m, loc.stroke_m) if v is not None), None)
        step_height = next((v for v in (step_height, own.step_height_m, loc.step_height_m) if v is not None), None)
        free_stroke = stroke is None
        if stroke is not None:
            stroke_m = float(stroke)
        else:
            stroke_m = min(STROKE_OF_HEIGHT * scale, reach.stroke(np.zeros(len(fig.sections)), kmax))
        if step_height is not None:
            step_height_m = float(step_height)
        else:
            step_height_m = min(STEP_HEIGHT_OF_HEIGHT * scale, reach.lift() / 1.05)
        for _ in range(6):
            g = plan_gait(fig, gait_name, speed, period, stroke_m, self._timed)
            self._check_period(g, lambda: period_origin(fig, gait_name, speed, period))
            schedule = Schedule(g)
            walk = shape if shape.has_speed else shape.with_speed(g.speed_mps)
            body = self._body_kind.for_walk(fig, self.dynamics, walk, schedule, self.dt, self.height_m)
            if not free_stroke:
                break
            fits = reach.stroke(body.vertical_range(0.0, g.period_s)[1], kmax)
            if stroke_m <= fits * (1 + 1e-9):
                break
            stroke_m = fits
        lift = (own.step_lift or DEFAULT_LIFT, own.step_land or DEFAULT_LIFT)
        steps = tuple(Step(c.step_keys or default_keys(stroke_m, step_height_m, *lift), c.center, c.gain)
                      for c in self.legs)
        plan = WalkPlan(g, walk, stroke_m, step_height_m, kmax, steps,
                        math.inf if self.kinematic else MAX_TURN_PER_PERIOD_RAD)     # (the yaw law's: dynamics.py)
        self._check(plan, body, 0)
        return plan, schedule, body

    def _check_period(self, g: Gait, origin: Callable[[], str]) -> None:
        """Refuse a gait period under MIN_FRAMES_PER_PERIOD frames: it cannot sample a support and a
        transfer (and the legs' timelines would need a cycle every few frames); `origin()` says where
        the period came from."""
        if not g.period_s * self.rate_hz >= MIN_FRAMES_PER_PERIOD:
            raise PodaError(f"gait period {g.period_s:.3g} s is under {MIN_FRAMES_PER_PERIOD} frames at "
                            f"{self.rate_hz:g} Hz ({MIN_FRAMES_PER_PERIOD / self.rate_hz:g} s); it comes from "
                            f"{origin()}: slow the gait down or raise the rate")

    def _check(self, plan: WalkPlan, body: BodyModel, k: int) -> None:
        """Refuse `plan` (raising) when it cannot work from frame k with the body's bounce."""
        plan.check(self._reach, *body.vertical_range(k * self.dt, plan.gait.period_s))

    def _start(self) -> None:
        """Frame 0 mid-stride, as if the figure had always walked: the legs' states, then the joints."""
        self.footholds.start()
        self.bend.solve_at(0, self.q)
        body = self.body.pose(0)[None]
        sections = np.array([self.bend.offset(0, c.parent) for c in self.legs])
        T_ws = body[:, None] @ sections
        T_shown = self.sway.apply(body, self.sway.offsets(0, 1))[:, None] @ sections
        targets, _, _ = self.footholds.targets(np.zeros(1, dtype=int), T_ws,
                                               [[(0, s)] for s in self.footholds.states], T_shown)
        self.q, _ = self._reach.descent.solve_legs(self.q, targets[0], tol=1e-9, max_iter=200)

    # -- per frame, in blocks of frames -------------------------------------------------------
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
        offsets = self.bend.offsets(k0, n)
        T_ws = self._in_world(body, offsets)
        segments, changes, landed = self.footholds.advance(k0, support)
        body = self.sway.apply(body, self.sway.offsets(k0, n))                 # the feet stay, the body sways
        T_shown = self._in_world(body, offsets)
        targets, centers, gains = self.footholds.targets(ks, T_ws, segments, T_shown)
        q = np.empty((n, N))
        residual = np.empty((n, L))
        locked = np.empty((n, L, self._solver.n_max), dtype=bool)
        feet_s = np.empty((n, L, 3))
        self._solver.track_block(self.q, targets, centers, gains, steps=IK_STEPS_PER_FRAME, tol_m=IK_TOL_M,
                                 fade_of_reach=DAMPING_FADE_OF_REACH, q_out=q, residual_out=residual,
                                 locked_out=locked, feet_out=feet_s)
        if self.soles.active:
            self.soles.hold(k0, q, targets, segments, T_shown, self._heading)  # flat feet level, eq. 6's null space
        connector = self.bend.track(self.q, offsets, q)
        if self.aim.active:
            for j in range(n):
                secs = {c.parent: body[j] @ (offsets[c.parent][j] if c.parent in offsets else
                                             self.section_in_root[c.parent]) for c in self.aim.chains}
                self.aim.frame(self.q if j == 0 else q[j - 1], q[j], secs)
        events: dict[int, list[Event]] = {}
        for name, r_c in connector.items():
            for jc in np.flatnonzero(r_c > CONNECTOR_TOL_M):
                events.setdefault(int(jc), []).append(Event("connector", k0 + int(jc), name, float(r_c[jc])))
        for jl, il in np.argwhere(locked.any(axis=2)):
            events.setdefault(int(jl), []).append(
                Event("limit", k0 + int(jl), self.legs[il].name, float(locked[jl, il].sum())))
        for j, i in landed:
            if residual[j, i] > UNREACHABLE_M:
                events.setdefault(j, []).append(Event("unreachable", k0 + j, self.legs[i].name, float(residual[j, i])))
        feet = np.einsum("nlij,nlj->nli", T_shown[..., :3, :3], feet_s) + T_shown[..., :3, 3]
        _read_only(body, q, feet, support, residual, *connector.values())
        return _Block(k0, body, q, feet, support, residual, connector, events, changes)

    def _in_world(self, body: np.ndarray, offsets: dict[str, np.ndarray]) -> np.ndarray:
        """(n, L, 4, 4) each leg's section in the world with the root at poses body (n, 4, 4): a carried
        section where `offsets` {section: (n, 4, 4) in the root} puts it (`bend.offsets`: every carried
        section), the others fixed in the root — all of those in one product, (4n × 4) by (4 × 4F), summed by
        `einsum` (NumPy's stacked 4 × 4 products cost ~3 × as much on a long block, BLAS's threads on a
        loaded machine more). Read-only."""
        n, fixed = len(body), self._fixed_legs
        prod = np.einsum("ak,kc->ac", body.reshape(4 * n, 4), self._fixed_in_root).reshape(n, 4, len(fixed), 4)
        if len(fixed) == len(self.legs):
            out = np.ascontiguousarray(prod.transpose(0, 2, 1, 3))
        else:
            out = np.empty((n, len(self.legs), 4, 4))
            out[:, fixed] = prod.transpose(0, 2, 1, 3)
            for i, c in enumerate(self.legs):
                if c.parent in offsets:
                    out[:, i] = body @ offsets[c.parent]
        out.setflags(write=False)
        return out

    def _heading(self, k: int) -> float:
        """The body's heading (rad) at frame k (its pose computed ahead, as the footholds use it)."""
        R = self.body.pose(k)
        return math.atan2(R[1, 0], R[0, 0])

    def _forget_before(self, k: int) -> None:
        """Drop what the body, the schedule and the bend keep for frames before k."""
        self.body.forget_before(k)
        self.schedule.forget_before(k * self.dt - 1.0)
        self.bend.forget_before(k)

    def step(self) -> Frame:
        """The next frame (computed with the block_frames − 1 after it, when it is the first of a
        block). Its arrays are read-only views: what a caller wants to change it copies."""
        k = self.index
        if self._pending is not None and k >= self._pending[2]:
            self._begin_move(*self._pending[:2])
        if self._move is not None:
            if self._move.name is None and k >= self._move.k_end:
                self._move = self._pose_last = None                  # back standing: walking resumes
            else:
                return self._posed_frame(k)
        b = self._block_at(k)
        j = k - b.k0
        for e in b.events.get(j, ()):
            self.events.append(e)
            self.event_counts[e.kind] += 1
        for name, r in b.connector.items():
            if r[j] > self.connector_residual_m[name]:
                self.connector_residual_m[name] = float(r[j])
        self.q = b.q[j]
        frame = Frame(k * self.dt, k, b.body[j], b.q[j], b.feet[j], b.support[j], b.residual[j])
        self.index += 1
        return frame

    def _block_at(self, k: int) -> _Block:
        """The block frame k is in: the one computed ahead, else a new one from k (the steered path
        regrown first when it no longer reaches far enough, what is kept of the past trimmed after)."""
        b = self._block
        if b is None or not b.k0 <= k < b.k0 + b.n:
            if self._queued and self._queued[0].k0 == k:
                b = self._block = self._queued.pop(0)
            else:
                self._queued = []
                self._steer_ahead(k)
                b = self._block = self._compute_block(k, self.block_frames)
            self._forget_before(k - self._kept_frames())
        return b

    def compute_ahead(self) -> None:
        """Compute now the block the next frame is in (nothing to do while posing, or when it is
        computed): a copy taken after shares the work (`copy.deepcopy` copies the block; the copy's
        `step` computes nothing until the block ends)."""
        if self._pending is None and self._move is None:
            self._block_at(self.index)

    def _rewind_block(self) -> None:
        """Undo what the blocks computed ahead did from the current frame on (before a live change)."""
        for b in reversed(self._queued):
            self.footholds.undo(b.changes, self.index)
        if self._block is not None:
            self.footholds.undo(self._block.changes, self.index)
        self._block, self._queued = None, []

    def command(self, *, gait: str | Gait | None = None, speed: float | None = None,
                period: float | None = None, path: str | BodyPath | None = None,
                turn_rate_dps: float | None = None, path_progress_m: float | None = None,
                watch: Callable[[Frame], None] | None = None, watch_s: float = 0.0) -> None:
        """Change the walk while it runs (the paper's live parameters), validated as a whole: it takes
        effect from the next frame on, or raises PodaError (one line, why) and changes nothing.

        - `speed` alone keeps the period and duty factor; the stroke follows (eq. 7) and the body
          reaches it force-limited (eq. 14–15).
        - `gait` (a name, a figure's [gaits.NAME], a Gait) takes that gait's own timing — its duty and
          period (the figure's table, else the library's; a [locomotion] period_s overrides them, as
          at the start) — and keeps the speed: the stroke follows (eq. 7). When the kept speed needs
          a stroke out of the legs' reach under the new gait's bounce, the speed comes down to the
          longest stroke that fits (`engine.gait.speed_mps` says it); a `speed` given with the gait
          is kept exactly or refused. `period` likewise keeps the speed (and the gait). Each leg
          takes the new rhythm at its next mid-stance (poda_hw.locomotion.schedule); under the
          dynamics the body's height cross-fades to the new gait's (eq. 12–13).
        - `path` (a CLI spec or a BodyPath from the origin heading +x) is walked from where the body
          is at the next frame, heading where it heads; the feet already placed stay. With
          `path_progress_m` the path is walked where it lies in the world, not placed at the body, the
          body's progress on it at the next frame being `path_progress_m` (m): the walk re-anchored to
          a path as seen from a measured pose (`poda_hw.sim.steering`); the body's cross-track term
          (eq. 14–15) steers it onto that path.
        - `turn_rate_dps` steers by velocity: the path grows on line as a turn of curvature W/V from
          the body's point on its path (`poda_hw.locomotion.steer`), W in deg/s (positive left) at
          the speed V; a later `speed` keeps the turn rate. A turn rate at speed 0 is refused (the
          body's yaw follows its motion: it cannot turn in place).

        The new walk is checked (`WalkPlan.check`: strokes, steps, turns in reach) against the body's
        heights over the cross-fade and a period of the new rhythm (`checked_height_m`), then walked
        through on a copy of the engine until the feet planted for the old walk have lifted (`_probe`);
        the engine keeps that walk-through's frames and hands them out (a later command undoes them).
        `watch(frame)`, when given, is shown every frame of that walk-through (the frames the engine will
        hand out from the next frame on), which lasts at least `watch_s` seconds; a PodaError it raises
        refuses the command (the live frame source's servo-speed check rides on it: one walk-through)."""
        as_given = path_progress_m is not None
        if path_progress_m is not None and (path is None or not math.isfinite(path_progress_m)):
            raise PodaError(f"path_progress_m = {path_progress_m} needs a path and a finite progress (m) on it")
        if gait is None and period is None and speed is None and path is None and turn_rate_dps is None:
            return
        if path is not None and turn_rate_dps is not None:
            raise PodaError("give a path or a turn rate, not both (a turn rate grows its own path)")
        k, t, plan = self.index, self.index * self.dt, self.plan
        retimed = gait is not None or period is not None
        g = self._commanded_gait(gait, speed, period, None)
        origin = lambda: period_origin(self.figure, gait if gait is not None else plan.gait, speed, period)  # noqa: E731
        self._check_period(g, origin)
        trial = copy.deepcopy(self, self._copy_memo())            # walks the change through (`_probe`)
        faded_s = t + FADE_PERIODS * g.period_s
        if retimed:                 # (a speed `_slowed` later has the same timing: the same shift)
            trial._rewind_block()
            faded_s = self._shift(trial.schedule, trial.body, g, t)
        lo, hi = self._heights(trial.body, t, faded_s, g.period_s)
        turn = turn_rate_dps if turn_rate_dps is not None else (
            self._steer.turn_rate_dps if self._steer is not None and path is None else None)
        new, steer = self._commanded_plan(g, path, turn, k, as_given)
        try:
            new.check(self._reach, lo, hi)
        except UnreachableError:
            if not retimed or speed is not None or g.speed_mps == 0.0:
                raise
            slowed = self._slowed(gait, period, path, turn, k, lo, hi, new.max_curvature_per_m, as_given)
            if slowed is None:
                raise                                   # not even a short stroke: the bounce is out of reach
            new, steer = slowed
        progress = 0.0 if path_progress_m is None else float(new.path.wrap(path_progress_m))
        change = _Change(new, steer, retimed, path is not None, lo, hi, faded_s, progress)
        trial._take(dataclasses.replace(change, steer=copy.copy(steer)), shifted=True)   # its own steer
        kept = self._probe(trial, change, watch, watch_s)
        if kept is not None:         # the walk-through's frames are this engine's next ones: kept, not made again
            self._adopt(*kept)
        else:
            self._take(change)

    def _adopt(self, trial: Engine, blocks: list[_Block]) -> None:
        """Become `trial`, a copy of this engine that took a change and walked it through to the end of
        `blocks` (from this frame on, each computed from the frame it starts at), back at this frame: its
        frames are handed out from those blocks (a later command undoes them from its frame on, as it
        does a block's); this engine's events, counts and joints are kept."""
        keep = (self.index, self.q, self.events, self.event_counts, self.connector_residual_m)
        vars(self).update(vars(trial))
        self.index, self.q, self.events, self.event_counts, self.connector_residual_m = keep
        self._block, self._queued = blocks[0], blocks[1:]
        self._forget_before(self.index - self._kept_frames())

    def _kept_frames(self) -> int:
        """Frames of the past kept before the frame being computed (two periods and two frames): what
        `_block_at` keeps, and a command too — a live walk given a command within every block is handed its
        frames from adopted blocks and would otherwise keep every frame's body pose (10⁵ frames with a command
        every 100: RSS +140 MiB)."""
        return int(np.ceil(2 * self.gait.period_s * self.rate_hz)) + 2

    def _copy_memo(self) -> dict[int, object]:
        """A deepcopy memo for a trial copy of the engine: the figure, the IK solver and the reach
        tables shared (never changed by a walk), so are the compiled kernels; the events started
        afresh (a trial's are its own)."""
        memo: dict[int, object] = {id(x): x for x in (self.figure, self._solver, self._reach)}
        memo.update((id(f), f) for f in vars(body_kernels).values() if hasattr(f, "py_func"))  # compiled kernels
        memo[id(self.events)] = deque(maxlen=MAX_EVENTS)
        memo[id(self.event_counts)] = Counter()
        return memo

    @property
    def posing(self) -> bool:
        """Moving to, holding or coming back from a posture, or about to (`posture`)."""
        return self._move is not None or self._pending is not None

    def refit(self, *, steps: tuple[Step, ...] | None = None, dynamics: Dynamics | None = None,
              figure: Figure | None = None, watch: Callable[[Frame], None] | None = None,
              watch_s: float = 0.0) -> None:
        """Refit the walk to an edited figure from the next frame (one of: `steps`, one per leg, walked
        from each leg's next lift-off; `dynamics`, the body model's parameters swapped at the next
        frame; `figure`, the engine's with its legs' reference positions moved, every foothold from
        the next lift-off on planned from them — what may be refitted when: `locomotion.refit`): the
        steady plan checked against the heights in force, the swap made on a copy from the next frame
        (the blocks ahead undone) and walked through (`_probe`), the walk-through's frames kept
        (`_adopt`); or PodaError (one line, why) and the engine as it was. `watch`, `watch_s` as in
        `command`. A new dynamics' vertical force re-times nothing here (`refit.redynamics` commands
        the gait again)."""
        if (steps is None) + (dynamics is None) + (figure is None) != 2:
            raise PodaError("refit: give one of steps, dynamics, figure")
        checked = False
        swap: Callable[[Engine], None]
        if steps is not None:
            plan = self.plan.with_(steps=tuple(steps))
            plan.check(self._reach, *self._checked)

            def swap_steps(e: Engine) -> None:           # the planner adapts them at each lift-off
                e.plan = plan
                e.footholds.steps = plan.steps
            swap = swap_steps
        elif dynamics is not None:
            swap, checked = self._dynamics_swap(dynamics)
        else:
            assert figure is not None
            reach = LegReach(figure, self._solver)
            self.plan.check(reach, *self._checked)

            def swap_figure(e: Engine) -> None:
                e.figure, e.legs, e._reach = figure, figure.legs, reach
                e.footholds.figure, e.footholds.legs = figure, figure.legs
                e.footholds.centred = CentredFootholds(figure, e.bend)
                e.sway.figure, e.sway.legs = figure, figure.legs
                e.bend.figure = e.aim.figure = figure    # (their chains are not legs: the same objects)
            swap = swap_figure
        trial = copy.deepcopy(self, self._copy_memo())
        trial._rewind_block()
        swap(trial)
        lo, hi = trial._checked
        if checked:
            trial.plan.check(trial._reach, lo, hi)
        kept = self._probe(trial, _Change(self.plan, self._steer, False, False, lo, hi, self.index * self.dt),
                           watch, watch_s)
        if kept is not None:
            self._adopt(*kept)
        else:
            self._rewind_block()
            swap(self)

    def _dynamics_swap(self, dyn: Dynamics) -> tuple[Callable[[Engine], None], bool]:
        """`refit(dynamics=dyn)`'s swap on an engine at this frame, and whether it sets new heights to
        check (a new gravity: the bounce cross-fades over FADE_PERIODS periods, eq. 12–13)."""
        old = self.dynamics
        gravity = dyn.gravity_mps2 != old.gravity_mps2
        t0 = self.index * self.dt
        t1 = t0 + FADE_PERIODS * self.gait.period_s

        def swap(e: Engine) -> None:
            model = e.body.walking if isinstance(e.body, StanceBody) else e.body
            if isinstance(model, DynamicBody) and gravity:
                model.set_gravity(e.index, dyn, t0, t1)
                e._checked = e._heights(model, t0, t1, e.gait.period_s)
            elif isinstance(model, DynamicBody):
                model.set_forces(e.index, dyn)
            if gravity:
                e.sway.time_constant_s *= math.sqrt(old.gravity_mps2 / dyn.gravity_mps2)
            e.dynamics, e._forces = dyn, None         # (a stop's braking limit, eq. 14: from these)
            e.bend.rewind(e.index)
        return swap, gravity

    def _take(self, c: _Change, shifted: bool = False) -> None:
        """Swap in the change `c` from the current frame on (checked: `command`); `shifted`: its gait
        change is already made on the schedule and body."""
        k, t = self.index, self.index * self.dt
        self.plan = c.plan
        self._rewind_block()
        if c.retimed and not shifted:
            self._shift(self.schedule, self.body, c.plan.gait, t)
        if c.new_path or c.steer is not None:
            self.body.restart(k, c.plan.path, c.steer.join_progress_m if c.steer is not None else c.progress_m)
        else:
            self.body.retime(k, c.plan.path)
        self._steer = c.steer
        self.bend.rewind(k)
        self.sway.set_gain(k, self.figure.sway.of(c.plan.gait.name))
        self._checked = (c.z_lo, c.z_hi)
        if c.retimed:
            self._changed_until_s = c.faded_s

    def _probe(self, trial: Engine, c: _Change, watch: Callable[[Frame], None] | None = None,
               watch_s: float = 0.0) -> tuple[Engine, list[_Block]] | None:
        """Walk the change `c` through on `trial`, a copy of the engine that has taken it (the very
        frames it would send), until every leg has finished the support it began on the old plan and a
        cycle on the new one (or the cross-fade of a new gait): refuse it (UnreachableError) when a
        foot leaves the legs' reach (IK residual above UNREACHABLE_M) or goes below the ground on the
        way — the feet planted for the old walk are carried by the new one, which the steady plan's
        check does not see. The frames are checked a block at a time, as `step` would hand them out; without
        flat soles the blocks are as long as the walk-through (up to PROBE_BLOCK_FRAMES), but where a
        steered path's window regrows. Its length: `_probe_end`.

        What of the walk-through this engine can keep (not posing, no aimed chain moving): the engine
        at the end of its blocks and the blocks — the trial itself, or, when the steered path is
        regrown on the way, a copy of it taken just before (the blocks up to there); None when the
        first block already needs the path regrown."""
        k = self.index
        end = max(self._probe_end(trial, c), k + int(math.ceil(watch_s * self.rate_hz)))
        floor = self.foot_radius - UNREACHABLE_M
        blocks: list[_Block] = []
        kept: tuple[Engine, list[_Block]] | None = None
        keeping = trial._pending is None and trial._move is None and not trial.aim.active
        while trial.index < end:
            if trial._pending is not None or trial._move is not None:       # a posture's frames: step by step
                f = trial.step()
                self._judge_probe(c, [f], f.residual_m[None], f.feet_in_world[None], floor, watch)
                continue
            k1 = trial.index
            b = trial._block
            if b is None or not b.k0 <= k1 < b.k0 + b.n:
                if keeping and trial._regrow_due(k1):
                    keeping = False
                    if blocks:
                        kept = (copy.deepcopy(trial, trial._copy_memo()), blocks)
                trial._steer_ahead(k1)                 # (nothing forgotten: a later command may rewind)
                n = trial.block_frames if trial.soles.active else \
                    min(max(trial.block_frames, end - k1), PROBE_BLOCK_FRAMES)
                if n > trial.block_frames and trial._regrow_due(k1 + n - 1):
                    n = trial.block_frames              # the steered window regrows on the way: where `step` would
                b = trial._block = trial._compute_block(k1, n)
                if keeping:
                    blocks.append(b)
            j0 = k1 - b.k0
            j1 = min(b.n, j0 + end - k1)
            frames = [Frame((b.k0 + j) * self.dt, b.k0 + j, b.body[j], b.q[j], b.feet[j], b.support[j], b.residual[j])
                      for j in range(j0, j1)] if watch is not None else None
            self._judge_probe(c, frames, b.residual[j0:j1], b.feet[j0:j1], floor, watch, b.k0 + j0)
            trial.index, trial.q = b.k0 + j1, b.q[j1 - 1]
        return (trial, blocks) if keeping and blocks else kept

    def _probe_end(self, trial: Engine, c: _Change) -> int:
        """The frame a change's walk-through ends before (docs/performance.md, "How long a command's
        walk-through must be"). A gait or period change: its cross-fade, a period of the new rhythm and
        1.25 of the old. A change on a straight path with the body on it, facing along it and not
        turning (`_straight_from`): from frame k_s, when its velocity has reached the new walk's, until
        each leg has finished the support it is in (or lands for), the transfer from it, a support on
        a foothold planned after k_s and a transfer from that one — the touchdown after its second
        lift-off at or after k_s on the schedule (eq. 9, kept by such a change) — and the sway's
        kernel past that: every later support and transfer repeats one checked. Any other change
        (a turn, a curved path, the yaw still settling): 1.25 periods of the old plan and 1.25 of the
        new, as before — the yaw settles geometrically there, and a turn's steady swing can first fail
        in a leg's second cycle under it."""
        k, rate = self.index, self.rate_hz
        old_p, new_p = self.gait.period_s, c.plan.gait.period_s
        if c.retimed:
            return k + int(math.ceil((c.faded_s - k * self.dt + new_p + 1.25 * old_p) * rate))
        bound = k + int(math.ceil((1.25 * new_p + 1.25 * old_p) * rate))
        k_s = self._straight_from(trial, c, bound - k)
        if k_s is None or k_s >= bound:
            return bound
        ks = np.arange(k_s - 1, bound + 1)
        support = trial.schedule.support_block(ks * self.dt)                  # (n, L)
        lifts = support[:-1] & ~support[1:]                                    # lift-off at ks[j + 1]
        touches = ~support[:-1] & support[1:]                                  # touchdown at ks[j + 1]
        end = k_s
        for i in range(len(self.legs)):
            second = np.flatnonzero(lifts[:, i])[1:2]
            landing = np.flatnonzero(touches[:, i] & (np.arange(len(ks) - 1) > second[0]))[:1] if len(second) \
                else second
            if not len(landing):
                return bound
            end = max(end, int(ks[landing[0] + 1]) + 1)
        return min(end + int(math.ceil(trial.sway.settle_s() * rate)), bound)

    def _straight_from(self, trial: Engine, c: _Change, n: int) -> int | None:
        """For a change whose walk repeats itself once the body's velocity has settled: the frame k_s by
        which it has (the frame of the change for the kinematic body). Such a change walks a straight
        path (curvature 0 wherever it goes), its body on it to STRAIGHT_TOL, moving along it and facing
        along it, its yaw not moving over the next period (every leg's committed turn 0): the desired
        yaw is the path's heading from then on, so every later commitment is 0 too (the paper's σ̈
        equation) and the yaw stays; the cross-track term stays 0; the desired velocity is the path's
        speed along it, reached after the frames whose force caps (eq. 14, Σ F_max / m of the
        supporting legs, less the surge's share) add up to the velocity error — the acceleration is
        the error per frame under the cap (eq. 15), so from there the velocity is the path's plus the
        legs' surge, a function of the gait's phase. No gait change's cross-fade is under way (the
        bounce, eq. 12–13, is then the schedule's own). Its speed is one along the path, and an open
        path's end (where the body brakes to stop there) is beyond where `n` frames could take it.
        None when the change is not one of those (a stance, a posture, `n` frames not enough)."""
        k, body = self.index, trial.body
        if c.plan.max_curvature_per_m != 0.0 or (c.steer is not None and c.steer.curvature_per_m != 0.0) \
                or trial._pending is not None or trial._move is not None or self.changed_until_s > k * self.dt:
            return None                        # (a gait change's bounce still cross-fading: not periodic yet)
        path, s = c.plan.path, float(body.progress(k, 1)[0])
        if isinstance(body, KinematicBody):      # the path exactly, at its speed: to its end if open
            far = path.closed or path.length_m - s > 2.0 * float(path.speed(s)) * n * self.dt
            return k if far and path.speed_keys is None else None
        if not isinstance(body, DynamicBody):
            return None
        h, sp = float(path.heading(s)), float(path.speed(s))
        tangent = np.array([math.cos(h), math.sin(h)])
        off = body.pose(k)[:2, 3] - np.asarray(path.position(s), float)
        v = body.velocity(k)
        period = int(math.ceil(max(self.gait.period_s, c.plan.gait.period_s) * self.rate_hz)) + 1
        yaw = np.arctan2(*body.poses(k, period)[:, [1, 0], 0].T)
        across = lambda d: abs(float(tangent[0] * d[1] - tangent[1] * d[0]))  # noqa: E731  (m, m/s)
        if across(off) > STRAIGHT_TOL or across(v) > STRAIGHT_TOL \
                or float(np.max(np.abs((yaw - h + math.pi) % (2 * math.pi) - math.pi))) > STRAIGHT_TOL:
            return None
        sup = trial.schedule.support_block((k + np.arange(n)) * self.dt)
        cap = (sup.astype(float) @ body.f_max) / body.mass * (1.0 - body.dyn.surge_fraction) * self.dt
        keys = path.speed_keys
        if (keys is not None and np.ptp(keys[:, 1]) != 0.0) or (not path.closed and path.length_m - s <= (
                abs(float(tangent @ v)) + sp) * n * self.dt + sp * sp / (0.5 * float(np.sum(body.f_max)) / body.mass)):
            return None               # the speed changes along the path, or the body would brake for its end
        error = abs(float(tangent @ v) - sp) + 1e-12
        reached = np.flatnonzero(np.cumsum(cap) >= error)
        return k + int(reached[0]) + 1 if len(reached) else None

    def _judge_probe(self, c: _Change, frames: list[Frame] | None, residual: np.ndarray, feet: np.ndarray,
                     floor: np.ndarray, watch: Callable[[Frame], None] | None, k0: int | None = None) -> None:
        """The walk-through's frames k0 … (`frames`, or their residual (n, L) m and feet (n, L, 3) in the
        world): `watch` shown each frame up to the first that fails, which raises UnreachableError."""
        bad = np.flatnonzero((residual > UNREACHABLE_M).any(axis=1) | (feet[:, :, 2] < floor).any(axis=1))
        n_ok = int(bad[0]) if len(bad) else len(residual)
        if watch is not None and frames is not None:
            for f in frames[:n_ok]:
                watch(f)
        if not len(bad):
            return
        j = n_ok
        r, z = residual[j], feet[j, :, 2]
        worst, low = int(np.argmax(r)), int(np.argmin(z - floor))
        kf = frames[j].index if frames is not None else int(k0 if k0 is not None else self.index) + j
        i, what = ((worst, f"{r[worst] * 1000:.1f} mm out of reach") if r[worst] > UNREACHABLE_M else
                   (low, f"{(self.foot_radius[low] - z[low]) * 1000:.1f} mm below the ground"))
        raise UnreachableError(
            f"leg {self.legs[i].name}: {what} {(kf - self.index) * self.dt:.2f} s into the change "
            f"(gait {c.plan.gait.name}, period {c.plan.gait.period_s:.3g} s, speed "
            f"{c.plan.gait.speed_mps:.3g} m/s, turn {c.steer.turn_rate_dps if c.steer else 0.0:g} deg/s): "
            f"the feet planted for the walk so far cannot follow it; change less at once")

    @property
    def turn_rate_dps(self) -> float:
        """The commanded turn rate (deg/s, positive left) while steering by velocity; 0 on a fixed path."""
        return self._steer.turn_rate_dps if self._steer is not None else 0.0

    @property
    def changed_until_s(self) -> float:
        """When (s) the last gait or period change taken is over — every leg in step, the body's
        bounce and the legs' falls back to the new gait's own (`_shift`); −inf when none was. From a
        period after it the walk repeats the new gait's cycle: a check of a change's frames (the live
        performer's probe) that stops earlier has not seen the new gait's steady swings."""
        return self._changed_until_s

    @property
    def checked_height_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(S,), (S,): the lowest and highest height offsets (m, from standing) of each section that the
        walk in force was checked for (`WalkPlan.check`'s range): the start's bounce over a period, or
        that of the last command taken over its cross-fade and a period of its rhythm. The body stays
        inside it (to the sampling of a period in 200 points)."""
        return self._checked

    def _commanded_gait(self, gait: str | Gait | None, speed: float | None, period: float | None,
                        stroke_cap: float | None) -> Gait:
        """The gait a command asks for, under the body model's timing: a new speed alone keeps the
        period and duty; a gait or period keeps the speed (or takes the given one) with the gait's own
        duty and period (or the given period), its stroke following (eq. 7) — at most stroke_cap (m),
        when given, the speed then following instead."""
        cur = self.plan.gait
        if gait is None and period is None:
            return cur if speed is None else cur.with_(speed_mps=float(speed), keep=("duty", "period_s"))
        if gait is None:
            base = cur
        elif isinstance(gait, Gait):
            base = gait
        elif gait in self.figure.gaits:
            base = self.figure.gaits[gait]
        else:
            base = named_gait(str(gait), self.figure.hips_in_body(), self.figure.leg_names)
        if base.n_legs != len(self.legs):
            raise PodaError(f"gait '{base.name}' has {base.n_legs} legs, the figure {len(self.legs)}")
        loc_period = self.figure.locomotion.period_s if gait is not None else None
        p = float(period) if period is not None else float(loc_period or base.period_s)
        v = float(speed) if speed is not None else cur.speed_mps
        if v == 0.0:
            g = base.with_(stroke_m=0.0, speed_mps=0.0, period_s=p, keep=("duty",))
        elif stroke_cap is not None and v * base.duty * p > stroke_cap:
            g = base.with_(stroke_m=float(stroke_cap), period_s=p, keep=("duty",))
        else:
            g = base.with_(speed_mps=v, period_s=p, keep=("duty",))
        return self._timed(g)

    def _commanded_plan(self, g: Gait, path: str | BodyPath | None, turn_rate_dps: float | None,
                        k: int, as_given: bool = False) -> tuple[WalkPlan, Steer | None]:
        """The plan with gait g on the path a command asks for — a new `path` placed where the body is
        (`as_given`: where it lies), a steered path (a turn rate, with its Steer), or the same path at
        g's speed — and the Steer."""
        plan = self.plan
        walk, kmax = plan.path, plan.max_curvature_per_m
        steer = None
        if path is not None:
            T = self.body.pose(k)
            shape = parse_path(path) if not isinstance(path, BodyPath) else path
            walk = shape if as_given else shape.placed(T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0]))
            kmax = max_curvature(walk)
        elif turn_rate_dps is not None:
            v = g.speed_mps
            s_k = float(self.body.progress(k, 1)[0])
            steer = Steer(plan.path.position(s_k), float(plan.path.heading(s_k)), v, turn_rate_dps,
                          WINDOW_OF_AHEAD * self._ahead_m(max(v, plan.gait.speed_mps), g.period_s),
                          plan.path.kernels.name)
            walk = steer.path
            kmax = max(abs(steer.curvature_per_m), steer.max_curvature_per_m)
        if walk.speed_keys is None and steer is None:
            walk = walk.with_speed(g.speed_mps)
        return plan.with_(gait=g, path=walk, stroke_m=g.stroke_m, max_curvature_per_m=kmax), steer

    def _slowed(self, gait: str | Gait | None, period: float | None, path: str | BodyPath | None,
                turn: float | None, k: int, lo: np.ndarray, hi: np.ndarray, kmax: float,
                as_given: bool = False) -> tuple[WalkPlan, Steer | None] | None:
        """A gait or period change whose kept speed is out of reach: the plan with the longest stroke
        that passes `WalkPlan.check` with heights lo, hi (S,) — the legs' reach under the bounce
        (`LegReach.stroke`), or less, bisected over CAP_STEPS checks — the speed following (eq. 7).
        None when not even a short stroke fits (a bounce out of reach)."""
        fits = self._reach.stroke(hi, kmax)
        lo_m, hi_m, best = 0.0, fits, None
        stroke = fits
        for _ in range(CAP_STEPS):
            if stroke > 0.0:
                cand = self._commanded_plan(self._commanded_gait(gait, None, period, stroke), path, turn, k,
                                            as_given)
                try:
                    cand[0].check(self._reach, lo, hi)
                    best, lo_m = cand, stroke
                except UnreachableError:
                    hi_m = stroke
                if best is not None and stroke == fits:
                    break
            stroke = 0.5 * (lo_m + hi_m)
        if best is not None:
            self._check_period(best[0].gait, lambda: f"the longest stroke that fits, {lo_m:.3g} m")
        return best

    def _shift(self, schedule: Schedule, body: BodyModel, g: Gait, t: float) -> float:
        """A gait change at time t on `schedule` and `body` (the engine's, or a trial's copies): each
        leg takes g at its next mid-stance and shifts phase into its rhythm (`Schedule.shift`); the
        body's bounce fades to the standing height over a period of the old rhythm — the regular
        bounce of neither gait matches the legs' steps while they shift phase, and with it a swing
        at the wrong moment of the bounce turns a knee faster than either gait does — and, once every
        leg is in step (`Schedule.in_step_s`), fades in to g's over FADE_PERIODS of its periods.
        Returns when it has faded in (s)."""
        old_p = max(schedule.gait_of(i).period_s for i in range(schedule.n_legs))
        anchor = schedule.shift(g, t)
        t_in = max(schedule.in_step_s(), t)
        t_end = t_in + FADE_PERIODS * g.period_s
        body.shift_vertical(None, anchor, t, t + old_p)
        body.shift_vertical(g, anchor, t_in, t_end)
        schedule.stretch(t_in, t_end)
        return t_end

    def _heights(self, body: BodyModel, t: float, faded_s: float, period_s: float
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(S,), (S,): the lowest and highest section height offsets `body` has from time t until a
        period_s after faded_s (a cross-fade in progress or just begun, and a period of the rhythm
        after it, which then repeats), sampled at least every frame and 200 times a period. A stance
        (stopping, standing, or walking off again) answers with its walking model's heights too: a
        `start` fades that bounce back in (stance.StanceBody.section_heights), whenever it comes."""
        times = t + np.arange(0.0, max(faded_s - t, 0.0) + period_s, min(self.dt, period_s / 200))
        z = body.section_heights(times)
        if isinstance(body, StanceBody):
            z = np.concatenate([z, body.walking.section_heights(times)])
        return z.min(axis=0), z.max(axis=0)

    def _ahead_m(self, speed_mps: float, period_s: float) -> float:
        """How far ahead of the body a steered path must reach (m) for every prediction: a block and
        two body chunks computed ahead, the footholds (eq. 11, f1 = t + transfer + support/2) and
        the yaw's anticipation of one period, with a cycle's stretch while the legs shift phase."""
        horizon_s = (self.block_frames + 2 * CHUNK + 2) * self.dt + AHEAD_PERIODS * period_s
        return 1.5 * speed_mps * horizon_s + STEER_MARGIN_M

    def _regrow_due(self, k: int) -> bool:
        """Whether the steered path's window no longer reaches far enough ahead at frame k (`_steer_ahead`)."""
        st = self._steer
        return st is not None and st.remaining_m(float(self.body.progress(k, 1)[0])) < self._ahead_m(
            st.speed_mps, self.gait.period_s)

    def _steer_ahead(self, k: int) -> None:
        """Before a block from frame k: regrow the steered path's window when it no longer reaches far
        enough ahead (the same curve, its points behind the body dropped: memory stays bounded)."""
        st = self._steer
        if st is None or not self._regrow_due(k):
            return
        s_new = st.regrow(float(self.body.progress(k, 1)[0]),
                          WINDOW_OF_AHEAD * self._ahead_m(st.speed_mps, self.gait.period_s))
        self.plan = self.plan.with_(path=st.path)
        self.body.restart(k, st.path, s_new)
        self.bend.rewind(k)

    # -- the controlled stop (poda_hw.locomotion.stance) ---------------------------------------
    def _set_body(self, body: BodyModel) -> None:
        self.body = self.footholds.body = self.bend.body = body

    def _braking(self, k: int, n: int) -> np.ndarray:
        """(n,) the legs' braking limit (m/s², eq. 14) at frames k … k + n − 1 on the schedule."""
        if self._forces is None:
            b = self.body.walking if isinstance(self.body, StanceBody) else self.body
            if not isinstance(b, DynamicBody):       # the kinematic model brakes at the dynamics' rate
                b = DynamicBody.for_walk(self.figure, self.dynamics, self.path, self.schedule, self.dt, self.height_m)
            self._forces = (b.f_max.copy(), float(b.mass))
        f_max, mass = self._forces
        return braking_limit(f_max, mass, self.schedule.support_block((k + np.arange(n)) * self.dt))

    def _period_s(self) -> float:
        return max([self.gait.period_s] + [self.schedule.gait_of(i).period_s for i in range(len(self.legs))])

    @property
    def stopping(self) -> bool:
        """Stopped or coming to a stop (`stop` called, `start` not yet)."""
        return isinstance(self.body, StanceBody) and self.body.k1 is None

    @property
    def settled(self) -> bool:
        """Stopped: the body at rest at its standing height, every foot planted at its reference
        (from the last frame handed out on)."""
        b = self.body
        return (isinstance(b, StanceBody) and b.k1 is None
                and (self.index - 1) * self.dt >= b.t_settled - 1e-9)

    def stop(self) -> None:
        """A controlled stop from the next frame (poda_hw.locomotion.stance): the body brakes under
        the legs' force limit (eq. 14–15), its bounce fades to the standing height, every leg finishes
        its step onto its reference position under the stopped body (eq. 11 with the body at rest)
        and then stays in support; a swaying body (`[sway]`) sways no more: its sway fades out, and
        it settles once the sway's kernel no longer sees a step. Nothing to do when already stopping
        or stopped."""
        if self.stopping:
            return
        k = self.index
        source = self.body
        walking = source.walking if isinstance(source, StanceBody) else source
        # an earlier stance whose frames are no longer asked for (the engine looks back at most two
        # periods and a block) is dropped: the walking model answers for everything after it
        look_back = 2 * int(math.ceil(self._period_s() * self.rate_hz)) + 2 * self.block_frames + 2
        if isinstance(source, StanceBody) and k - look_back >= source.own_until:
            source = walking
        assert isinstance(walking, (KinematicBody, DynamicBody))
        self._rewind_block()
        stance = StanceBody(source, walking, k, self.dt, self._braking, self._period_s())
        stance.t_settled = (max(stance.t_rest, float(self.schedule.hold(k * self.dt, stance.t_rest).max()))
                            + self.sway.settle_s())                  # the sway's kernel sees the last step
        self._set_body(stance)
        self.bend.rewind(k)
        self.sway.set_gain(k, 0.0)                   # standing: the sway fades out (back in at `start`)

    def start(self) -> None:
        """Walk off again after a stop, with the gait, speed and path it had (or those commanded
        since): from the next frame, or once settled when still stopping. The legs take up their
        rhythm; the body's speed ramps up over period / duty (within the legs' force limit, eq. 14:
        a leg held at its reference may wait a whole period for its first lift-off, and the body
        moves only half a stroke meanwhile), then its model takes over; its bounce fades back in.
        Nothing to do when walking."""
        b = self.body
        if not isinstance(b, StanceBody) or b.k1 is not None:
            return
        self._pending, self.posture_name = None, None
        k1 = max(self.index, int(math.ceil(b.t_settled / self.dt - 1e-9)))
        if self._move is not None:                   # back to standing first, then walk
            self._begin_move(None, None)
            k1 = self._move.k_end
        self._rewind_block()
        self.schedule.resume(k1 * self.dt)
        duty = min(self.schedule.gait_of(i).duty for i in range(len(self.legs)))
        b.resume(k1, self._period_s() / duty, lambda k: np.array(
            [self.schedule.cycle_at(i, k * self.dt).t_mid for i in range(len(self.legs))]))
        self.bend.rewind(self.index)
        self.sway.set_gain(k1, self.figure.sway.of(self.gait.name))

    def stop_time_bound_s(self) -> float:
        """A bound on the time (s) from a stop now until settled: braking from the speed v at the
        mean braking limit ā over a gait period P takes less than v/ā + P, the bounce fades over at
        least P, and each leg's last step (the first lifting off after the stop whose next mid-stance
        is at rest) lands within 2 P of the body at rest. When already stopping: the time left."""
        b, k = self.body, self.index
        if isinstance(b, StanceBody) and b.k1 is None:
            return max(b.t_settled - k * self.dt, 0.0)
        P = self._period_s()
        v_now = float(np.hypot(*(b.pose(k)[:2, 3] - b.pose(k - 1)[:2, 3]))) / self.dt
        v = max(self.gait.speed_mps, v_now)
        a = float(np.mean(self._braking(k, max(int(math.ceil(P / self.dt)), 1))))
        brake = v / a + P if a > 0 else math.inf
        return max(brake, P) + 2 * P + 2 * self.dt + self.sway.settle_s()

    # -- postures (poda_hw.locomotion.posture) -----------------------------------------------
    def _standing(self) -> tuple[Poser, Pose]:
        """The poser of the figure standing as it is (or will be, once settled) and its pose now."""
        if self._poser is not None and self._pose_last is not None:
            return self._poser, self._pose_last
        q = self.q if self.settled else self.figure.reference_q
        poser = Poser.standing(self.figure, q, self.soles.task)
        return poser, Pose(np.zeros(3), q.copy(), np.ones(len(self.legs), dtype=bool))

    def _begin_move(self, posture, seconds: float | None) -> None:
        """Start the move to `posture` (None: back to standing) from the frame before this one."""
        self._pending = None
        k = self.index
        if self._poser is None or self._pose_last is None:
            rest = self.sway.apply(self.body.pose(k - 1)[None], self.sway.offsets(k - 1, 1))[0]
            self._poser = Poser(self.figure, self._feet_in_rest(rest), self.q, self.soles.task)
            self._stand_q = self.q.copy()
            self._pose_last = Pose(np.zeros(3), self.q.copy(), np.ones(len(self.legs), dtype=bool))
            self._rest_pose = rest.copy()
            self._rewind_block()
        a = self._pose_last
        assert self._stand_q is not None
        b = (Pose(np.zeros(3), self._stand_q, np.ones(len(self.legs), dtype=bool)) if posture is None
             else self._poser.target(posture, a))
        name = "stand" if posture is None else posture.name
        try:
            least = self._poser.check(a, b, name, self.joint_speed_rad_s)
        except PodaError:       # checked when asked from the pose predicted then: heard as an event
            self.events.append(Event("posture", k, name, 0.0))
            self.event_counts["posture"] += 1
            least = self._poser.duration_s(a, b, self.joint_speed_rad_s)
        want = seconds if seconds is not None else (posture.seconds if posture is not None else None)
        T = max(least, want if want is not None else least)
        self._move = Move(self._poser, a, b, k, int(math.ceil(T * self.rate_hz)),
                          None if posture is None else posture.name)

    def _feet_in_rest(self, rest: np.ndarray) -> np.ndarray:
        """(n_legs, 3) the feet of joints self.q in the frame of the body at rest pose `rest`."""
        sections = self.figure.section_poses(self.q)
        out = np.empty((len(self.legs), 3))
        for i, c in enumerate(self.legs):
            S = sections[c.parent]
            out[i] = S[:3, :3] @ c.position(self.q[self.figure.slices[c.name]]) + S[:3, 3]
        return out

    def _posed_frame(self, k: int) -> Frame:
        """Frame k of the move under way (holding its end once there)."""
        mv, poser = self._move, self._poser
        assert mv is not None and poser is not None
        offset, q, planted = mv.at(k)
        planted = planted.copy()
        body = self._rest_pose @ body_offset(*offset)
        if self.aim.active:
            sections = self.figure.section_poses(q)
            q = q.copy()
            self.aim.frame(self.q, q, {c.parent: body @ sections[c.parent] for c in self.aim.chains})
        feet = poser.feet(offset, q) @ self._rest_pose[:3, :3].T + self._rest_pose[:3, 3]
        residual = np.linalg.norm(feet - (poser.feet_root @ self._rest_pose[:3, :3].T + self._rest_pose[:3, 3]), axis=1)
        residual = np.where(planted, residual, 0.0)
        _read_only(body, q, feet, planted, residual)
        self._pose_last = Pose(offset, q, planted.copy())
        self.q = q
        self.index += 1
        return Frame(k * self.dt, k, body, q, feet, planted, residual)

    @property
    def posed(self) -> bool:
        """At a posture: its move is over (from the last frame handed out on)."""
        return (self._pending is None and self._move is not None and self._move.name is not None
                and self.index > self._move.k_end)

    def posture(self, name: str, seconds: float | None = None) -> None:
        """Move to the figure's posture `name` (`[postures.NAME]`) — from walking a controlled stop
        first (`stop`), then the move, planted feet staying where they stand — over `seconds`, or,
        when that is too short for the joints' speed limits (`joint_speed_rad_s`) or not given, the
        least time they allow (the move is lengthened, not refused). Refused, changing nothing, for an
        unknown name or a move the feet cannot follow (out of reach, under the ground)."""
        posture = self.figure.postures.get(name)
        if posture is None:
            have = ", ".join(self.figure.postures) or "none"
            raise PodaError(f"figure {self.figure.name} has no posture '{name}' (postures: {have})")
        if seconds is not None and not (math.isfinite(seconds) and 0 < seconds <= 3600):
            raise PodaError(f"posture {name}: seconds must be in (0, 3600], got {seconds}")
        poser, a = self._standing()
        poser.check(a, poser.target(posture, a), name)
        self.stop()
        self.posture_name = name
        b = self.body
        assert isinstance(b, StanceBody)
        if self._move is None and not self.settled:
            self._pending = (posture, seconds, max(self.index, int(math.ceil(b.t_settled / self.dt - 1e-9)) + 1))
        else:
            self._pending = (posture, seconds, self.index)

    def rest_time_bound_s(self) -> float:
        """A bound on the time (s) `rest()` takes from now until the rest posture is reached: the
        stop's (`stop_time_bound_s`), then the move from standing to `rest` under the joints' speed
        limits (or its `seconds`), a frame to start it and one to show its end."""
        bound = self.stop_time_bound_s()
        p = self.figure.postures.get("rest")
        if p is None:
            return bound
        poser, a = self._standing()
        move = max(poser.duration_s(a, poser.target(p, a), self.joint_speed_rad_s), p.seconds or 0.0)
        return bound + math.ceil(move * self.rate_hz) * self.dt + 3 * self.dt

    def rest(self) -> None:
        """The controlled stop into the figure's `rest` posture, or the standing stop when it has none."""
        if "rest" in self.figure.postures:
            self.posture("rest")
        else:
            self.stop()

    def look_at(self, xyz_world=None) -> None:
        """Point the ends of the chains that are neither legs nor connectors (the PODA animal's
        neck) at the world point xyz_world (3,) m, from the next frame, smoothly and under the
        joints' speed limits (poda_hw.locomotion.aim); None releases them back to their centre
        angles. Refused, changing nothing, for a figure with no such chain or a bad point."""
        if not self.aim.chains:
            raise PodaError(f"figure {self.figure.name} has no chain to aim (a chain that is neither a leg "
                            f"nor carries a section, like a neck)")
        target = None
        if xyz_world is not None:
            try:
                target = np.array(xyz_world, dtype=float).reshape(3)
            except (TypeError, ValueError):
                raise PodaError(f"look_at: a point is three numbers (x, y, z) m, got {xyz_world!r}") from None
            if not np.all(np.isfinite(target)) or np.any(np.abs(target) > 1e4):
                raise PodaError(f"look_at: the point must be finite and within 10 km, got {xyz_world!r}")
        self._rewind_block()
        self.aim.target, self.aim.active = target, True

    def state(self) -> EngineState:
        """The engine's `EngineState` now (after the frames handed out)."""
        b = self.body
        posture = self.posture_name
        if posture is not None or self._move is not None:
            mode = "posing"
        elif not isinstance(b, StanceBody):
            mode = "walking"
        elif b.k1 is None:
            mode = "standing" if self.settled else "stopping"
        else:
            mode = "starting" if self.index < b.k1 else "walking"
        moving = mode in ("walking", "starting")
        return EngineState(self.gait.speed_mps if moving else 0.0,
                           float(getattr(self, "turn_rate_dps", 0.0)) if moving else 0.0,
                           self.gait.name, posture, mode, self.gait.period_s, self.gait.duty, self.gait.speed_mps)

    def outlook(self) -> Outlook:
        """What the engine has planned around its next frame (`outlook.Outlook`: the legs' transfers,
        the touchdowns it knows ahead), for a view; nothing is computed or changed."""
        return outlook_of(self.schedule, self.footholds, self._block.changes if self._block is not None else [],
                          self.index, self.dt)

    def __deepcopy__(self, memo: dict) -> Engine:
        """A copy that goes on exactly as this engine would (the live frame source's snapshot before a
        command): it shares what no frame changes — the figure, its sections and chains, the walk plan
        (frozen; its gait, path and steps are never changed in place), the solvers' tables and the
        kernels (`compiled.sharing`) — and copies the rest (the legs' states, the schedule's and the body's
        per-frame stores, the block computed ahead)."""
        fig, plan = self.figure, self.plan
        for shared in (fig, *fig.sections, *fig.chains, plan, plan.gait, plan.path, *plan.steps):
            memo[id(shared)] = shared
        new = object.__new__(type(self))
        memo[id(self)] = new
        for name, value in vars(self).items():
            setattr(new, name, copy.deepcopy(value, memo))
        return new

    def run(self, seconds: float) -> Iterator[Frame]:
        """Frames for `seconds` of animation (round(seconds × rate_hz) frames)."""
        for _ in range(int(round(seconds * self.rate_hz))):
            yield self.step()
