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
import math
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from ..compiled.leg_kernels import LegSolver
from ..config.bounds import MAX_RATE_HZ, MIN_FRAMES_PER_PERIOD, MIN_RATE_HZ
from ..config.tomlpos import key_lines
from ..errors import PodaError
from ..figure.model import Dynamics, Figure
from .bend import ConnectorBend
from .body import BodyModel, KinematicBody
from .dynamics import DynamicBody
from .footholds import FootholdPlanner, LegChange
from .gait import Gait
from .path import BodyPath, parse_path
from .plan import UNREACHABLE_M, WalkPlan, max_curvature, plan_gait
from .reach import LegReach
from .schedule import Schedule
from .step import Step, default_keys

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
    """Something the animator should hear about: `kind` ("unreachable", "limit", "connector"), frame,
    leg (or connector), value."""

    kind: str
    index: int
    leg: str
    value: float


@dataclass(frozen=True)
class _Block:
    """Frames k0 … k0 + n − 1 computed ahead, all read-only: body (n, 4, 4), q (n, N), feet (n, L, 3)
    in the world, support and residual (n, L), connector residuals {name: (n,)}, events by frame in
    the block, and the legs' changes made for it, so a live command can undo those from its frame on."""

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
    raise before any frame. Frames are computed `block_frames` at a time (the frames do not depend on it)."""

    def __init__(self, figure: Figure, gait: str | Gait | None = None, path: str | BodyPath | None = None,
                 speed: float | None = None, rate_hz: float = 100.0, *, stroke: float | None = None,
                 period: float | None = None, step_height: float | None = None, kinematic: bool = False,
                 dynamics: Dynamics | None = None, block_frames: int = BLOCK_FRAMES):
        if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
            raise PodaError(f"rate {rate_hz:g} Hz: the frame rate must be {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz "
                            f"(config/bounds.py says why)")
        if not block_frames >= 1:
            raise PodaError(f"block_frames must be ≥ 1, got {block_frames}")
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
        self._sec_fixed = np.array([self.section_in_root[c.parent] for c in self.legs])   # (L, 4, 4)
        self.bend = ConnectorBend(figure, self.body, self.block_frames)
        self.footholds = FootholdPlanner(figure, self.schedule, self.body, self.bend, self.plan.steps, self.dt)
        self.connector_residual_m = {name: 0.0 for name in self.bend.connector_names}
        self.q = figure.reference_q.copy()
        self._block: _Block | None = None
        self._start()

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
        free_stroke = stroke is None and loc.stroke_m is None
        if stroke is not None:
            stroke_m = float(stroke)
        elif loc.stroke_m is not None:
            stroke_m = float(loc.stroke_m)
        else:
            stroke_m = min(STROKE_OF_HEIGHT * scale, reach.stroke(np.zeros(len(fig.sections)), kmax))
        if step_height is not None:
            step_height_m = float(step_height)
        elif loc.step_height_m is not None:
            step_height_m = float(loc.step_height_m)
        else:
            step_height_m = min(STEP_HEIGHT_OF_HEIGHT * scale, reach.lift() / 1.05)
        gait_name = gait if gait is not None else loc.gait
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
        steps = tuple(Step(c.step_keys or default_keys(stroke_m, step_height_m), c.center, c.gain)
                      for c in self.legs)
        plan = WalkPlan(g, walk, stroke_m, step_height_m, kmax, steps)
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
        body = self.body.pose(0)
        T_ws = (body @ np.array([self.bend.offset(0, c.parent) for c in self.legs]))[None]
        targets, _, _ = self.footholds.targets(np.zeros(1, dtype=int), T_ws,
                                               [[(0, s)] for s in self.footholds.states])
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
        sections = np.repeat(self._sec_fixed[None], n, axis=0)                 # (n, L, 4, 4) in the root
        for i, c in enumerate(self.legs):
            if c.parent in offsets:
                sections[:, i] = offsets[c.parent]
        T_ws = body[:, None] @ sections
        segments, changes, landed = self.footholds.advance(k0, support)
        targets, centers, gains = self.footholds.targets(ks, T_ws, segments)
        q = np.empty((n, N))
        residual = np.empty((n, L))
        locked = np.empty((n, L, self._solver.n_max), dtype=bool)
        feet_s = np.empty((n, L, 3))
        self._solver.track_block(self.q, targets, centers, gains, steps=IK_STEPS_PER_FRAME, tol_m=IK_TOL_M,
                                 fade_of_reach=DAMPING_FADE_OF_REACH, q_out=q, residual_out=residual,
                                 locked_out=locked, feet_out=feet_s)
        connector = self.bend.track(self.q, offsets, q)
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
        feet = np.einsum("nlij,nlj->nli", T_ws[..., :3, :3], feet_s) + T_ws[..., :3, 3]
        _read_only(body, q, feet, support, residual, *connector.values())
        return _Block(k0, body, q, feet, support, residual, connector, events, changes)

    def _forget_before(self, k: int) -> None:
        """Drop what the body, the schedule and the bend keep for frames before k."""
        self.body.forget_before(k)
        self.schedule.forget_before(k * self.dt - 1.0)
        self.bend.forget_before(k)

    def step(self) -> Frame:
        """The next frame (computed with the block_frames − 1 after it, when it is the first of a
        block). Its arrays are read-only views: what a caller wants to change it copies."""
        k = self.index
        b = self._block
        if b is None or not b.k0 <= k < b.k0 + b.n:
            b = self._block = self._compute_block(k, self.block_frames)
            self._forget_before(k - int(np.ceil(2 * self.gait.period_s * self.rate_hz)) - 2)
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

    def _rewind_block(self) -> None:
        """Undo what the computed-ahead block did from the current frame on (before a live change)."""
        if self._block is not None:
            self.footholds.undo(self._block.changes, self.index)
        self._block = None

    def command(self, *, gait: str | Gait | None = None, speed: float | None = None,
                period: float | None = None, path: str | BodyPath | None = None) -> None:
        """Change the walk while it runs (the paper's live parameters). From the next frame on the
        body's predictions are computed again; a new gait or period reaches each leg at its next
        mid-stance, the start of its push (poda_hw.locomotion.schedule), so no foot slips and no joint
        jumps; a new speed alone keeps the period and duty factor, the stroke follows (eq. 7), and the
        body reaches it force-limited (eq. 14–15). Under the dynamics the body's height cross-fades from
        the old gait's superposition to the new one's while the legs shift phase. A new `path` (a
        CLI spec or a BodyPath, given from the origin heading +x) is walked from where the body is
        at the next frame, heading where it heads; the feet already placed stay. Refused, changing
        nothing, when the new walk is out of the legs' reach."""
        if gait is None and period is None and speed is None and path is None:
            return
        k, plan = self.index, self.plan
        g, stroke_m = plan.gait, plan.stroke_m
        if gait is None and period is None:
            if speed is not None:
                g = plan.gait.with_(speed_mps=float(speed), keep=("duty", "period_s"))
                stroke_m = g.stroke_m
        else:
            g = plan_gait(self.figure, gait if gait is not None else plan.gait,
                          speed if speed is not None or period is not None else plan.gait.speed_mps, period,
                          plan.stroke_m, self._timed)
        self._check_period(g, lambda: period_origin(self.figure, gait if gait is not None else plan.gait,
                                                    speed, period))
        walk, kmax = plan.path, plan.max_curvature_per_m
        if path is not None:
            T = self.body.pose(k)
            shape = parse_path(path) if not isinstance(path, BodyPath) else path
            walk = shape.placed(T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0]))
            kmax = max_curvature(walk)
        if walk.speed_keys is None:
            walk = walk.with_speed(g.speed_mps)
        new = plan.with_(gait=g, path=walk, stroke_m=stroke_m, max_curvature_per_m=kmax)
        self._check(new, self.body, k)
        self.plan = new
        self._rewind_block()
        if gait is not None or period is not None:
            anchor = self.schedule.shift(g, k * self.dt)
            self.body.shift_vertical(g, anchor, k * self.dt, k * self.dt + 3 * g.period_s)
        if path is not None:
            self.body.restart(k, walk)
        else:
            self.body.retime(k, walk)
        self.bend.rewind(k)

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
