"""Previews of a walk in MuJoCo, and what they report.

Kinematic preview: each engine frame sets the free root body's pose (qpos of its free joint) and every
joint; MuJoCo only evaluates the kinematics — the exact animation, rendered. Physics preview: the root
is free, the position actuators track the frame's joint angles, gravity and the ground contacts do
the rest; the body goes where the feet push it.

Both report (`Report`): distance travelled along the path (the root's position projected onto the
path, from the first walking frame to the last) and the commanded distance (the engine's own body,
projected the same way), the heading error (the root's heading against the engine's body heading at
the same place on the path, circular mean over the last gait period, absolute, degrees; and against the
path's tangent), the minimum uprightness (root z · world
z), whether it fell, the largest foot slip while in contact and the number of frames; the physics
preview also how often each actuator pushed at its torque limit (`saturation`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from ..locomotion.engine import Engine, Frame
from ..locomotion.path import BodyPath
from .mj import mujoco
from .mjcf import ModelOptions
from .mjfigure import MjFigure
from .steering import PoseSteering

#: the figure counts as fallen below this uprightness, or with its root below this fraction of the
#: standing height
FALL_UPRIGHT = 0.8
FALL_HEIGHT_OF_STANDING = 0.5
#: physics preview: seconds holding the first frame's angles before walking (the body settles)
SETTLE_S = 0.5
#: an actuator counts as saturated when its force is within this fraction of its torque limit
SATURATED_OF_LIMIT = 0.999
#: the report's lines name at most this many of the most saturated actuators
SATURATION_LINES = 5

@dataclass
class Report:
    """What a preview found. Lengths in m, angles in degrees."""

    mode: str
    distance_m: float
    commanded_distance_m: float
    heading_error_deg: float
    min_upright: float
    fell: bool
    max_foot_slip_m: float
    frames: int
    lateral_error_m: float
    seconds: float
    path_heading_error_deg: float = 0.0
    #: {joint: fraction of the walk's physics steps its actuator spent at its torque limit} (physics)
    saturation: dict[str, float] = field(default_factory=dict)
    #: "open" (the engine's frames as planned) or "closed" (the engine steered from the measured pose,
    #: `steering.PoseSteering`), with the re-anchors taken and refused
    loop: str = "open"
    reanchors: int = 0
    reanchors_refused: int = 0

    @property
    def distance_ratio(self) -> float:
        return self.distance_m / self.commanded_distance_m if self.commanded_distance_m > 0 else float("nan")

    def as_dict(self) -> dict:
        out = {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in asdict(self).items()}
        out["saturation"] = {k: float(v) for k, v in self.saturation.items()}
        return out

    def lines(self) -> list[str]:
        loop = "" if self.mode == "kinematic" else (
            f", {self.loop} loop" + (f" ({self.reanchors} re-anchors, {self.reanchors_refused} refused)"
                                     if self.loop == "closed" else ""))
        return [f"{self.mode} preview: {self.frames} frames ({self.seconds:.2f} s){loop}",
                f"  distance along the path: {self.distance_m:.3f} m of {self.commanded_distance_m:.3f} m "
                f"commanded ({100 * self.distance_ratio:.1f} %)",
                f"  heading error: {self.heading_error_deg:.2f} deg (against the path's tangent "
                f"{self.path_heading_error_deg:.2f} deg); lateral error {self.lateral_error_m * 1000:.1f} mm",
                f"  min uprightness: {self.min_upright:.3f}" + ("  FELL" if self.fell else ""),
                f"  max foot slip in contact: {self.max_foot_slip_m * 1000:.3f} mm"] + self.saturation_lines()

    def saturation_lines(self) -> list[str]:
        """The actuators that reached their torque limit, most often first (at most SATURATION_LINES)."""
        hit = sorted(((v, k) for k, v in self.saturation.items() if v > 0), reverse=True)
        if not self.saturation:
            return []
        if not hit:
            return ["  actuators at their torque limit: none"]
        shown = ", ".join(f"{k} {100 * v:.1f} %" for v, k in hit[:SATURATION_LINES])
        more = f" (and {len(hit) - SATURATION_LINES} more)" if len(hit) > SATURATION_LINES else ""
        return [f"  actuators at their torque limit (of the time): {shown}{more}"]


def project_on_path(path: BodyPath, xy: np.ndarray, step_m: float = 0.0005, window_m: float = 0.05,
                    start_window_m: float = 0.5):
    """Arclength s (m,) and signed lateral offset (m,) (left of the path positive) of points xy (m, 2)
    on `path`, followed point to point: the first is searched within ±start_window_m of s = 0, each
    next within ±window_m of the previous (so a closed path's laps keep counting)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    offsets = np.arange(-window_m, window_m + step_m / 2, step_m)
    s_prev = 0.0
    s_out, lat = np.empty(len(xy)), np.empty(len(xy))
    for k, p in enumerate(xy):
        cand = s_prev + offsets if k else np.arange(-start_window_m, start_window_m + step_m / 2, step_m)
        if not path.closed:
            cand = np.clip(cand, 0.0, path.length_m)
        pts = path.position(path.wrap(cand) if path.closed else cand)
        i = int(np.argmin(np.sum((pts - p) ** 2, axis=1)))
        s_prev = float(cand[i])
        t = path.tangent(path.wrap(s_prev) if path.closed else s_prev)
        r = p - pts[i]
        s_out[k], lat[k] = s_prev, t[0] * r[1] - t[1] * r[0]
    return s_out, lat


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class SlipMeter:
    """Foot slip in contact: per leg, the horizontal travel (m) of the contact point since the foot
    last touched down; `max_m` the largest seen."""

    def __init__(self, n_legs: int):
        self.travel = np.zeros((n_legs, 2))
        self.max_m = 0.0

    def step(self, contact: np.ndarray, velocity_xy: np.ndarray, dt: float) -> None:
        """contact (n_legs,) bool, velocity_xy (n_legs, 2) m/s of each contact point, dt s."""
        self.travel[~contact] = 0.0
        self.travel[contact] += velocity_xy[contact] * dt
        if contact.any():
            self.max_m = max(self.max_m, float(np.linalg.norm(self.travel[contact], axis=1).max()))


def _mean_angle(a: np.ndarray) -> float:
    return float(np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a))))


def report_of(mode: str, path: BodyPath, body_in_world: np.ndarray, commanded_in_world: np.ndarray,
              period_s: float, rate_hz: float, height_m: float, max_slip_m: float) -> Report:
    """The Report of a run: `body_in_world` (m, 4, 4) the root's poses at `rate_hz`,
    `commanded_in_world` (m', 4, 4) the engine's body poses over the same run. Headings are circular
    means over the last gait period: the heading error is the root's against the engine's body heading
    where the engine's body was at the same place on the path (it may lead or lag the tangent in a turn,
    by the engine's own dynamics); `path_heading_error_deg` is against the path's tangent there."""
    B, C = np.asarray(body_in_world), np.asarray(commanded_in_world)
    s, lat = project_on_path(path, B[:, :2, 3])
    s_cmd, _ = project_on_path(path, C[:, :2, 3])
    yaw = np.arctan2(B[:, 1, 0], B[:, 0, 0])
    yaw_cmd = np.arctan2(C[:, 1, 0], C[:, 0, 0])
    heading = path.heading(path.wrap(s) if path.closed else s)
    last = max(1, int(round(period_s * rate_hz)))
    # the engine's heading at s: the path's tangent plus the engine's own offset from it, interpolated
    # in s (held at the ends, where the figure went farther or less far than the engine's body)
    offset_cmd = np.unwrap(_wrap(yaw_cmd - path.heading(path.wrap(s_cmd) if path.closed else s_cmd)))
    order = np.argsort(s_cmd, kind="stable")
    yaw_cmd_here = heading + np.interp(s, s_cmd[order], offset_cmd[order])
    err = _wrap(_mean_angle(_wrap(yaw - yaw_cmd_here)[-last:]))
    err_path = _wrap(_mean_angle(_wrap(yaw - heading)[-last:]))
    upright = B[:, 2, 2]
    fell = bool(upright.min() < FALL_UPRIGHT or B[:, 2, 3].min() < FALL_HEIGHT_OF_STANDING * height_m)
    return Report(mode, float(s[-1] - s[0]), float(s_cmd[-1] - s_cmd[0]), float(np.degrees(abs(err))),
                  float(upright.min()), fell, float(max_slip_m), len(B), float(abs(lat[-1])), len(B) / rate_hz,
                  float(np.degrees(abs(err_path))))


class _Meter:
    """Accumulates the report's measurements frame by frame."""

    def __init__(self, n_legs: int):
        self.body, self.cmd = [], []
        self.slip = SlipMeter(n_legs)
        self.saturation: dict[str, float] = {}

    def add(self, body_in_world: np.ndarray, commanded: np.ndarray) -> None:
        self.body.append(body_in_world.copy())
        self.cmd.append(commanded.copy())

    def report(self, mode: str, path: BodyPath, period_s: float, rate_hz: float, height_m: float) -> Report:
        rep = report_of(mode, path, np.array(self.body), np.array(self.cmd), period_s, rate_hz, height_m,
                        self.slip.max_m)
        rep.saturation = self.saturation
        return rep


OnFrame = Callable[[int, MjFigure], None]


def kinematic_preview(engine: Engine, seconds: float, mjf: MjFigure | None = None,
                      on_frame: OnFrame | None = None) -> Report:
    """Play the engine's frames as poses. Foot slip here is how far a supporting foot's site moves
    during its support in MuJoCo's own kinematics (the engine plants feet exactly, so ~0)."""
    mjf = mjf or MjFigure(engine.figure, frame_dt_s=engine.dt)
    meter = _Meter(len(engine.figure.legs))
    start, was = None, np.zeros(len(engine.figure.legs), dtype=bool)
    for frame in engine.run(seconds):
        mjf.set_pose(frame.body_in_world, frame.q)
        feet = mjf.feet()
        c = frame.contact
        start = feet.copy() if start is None else start
        start[~c | ~was] = feet[~c | ~was]
        was = c
        if c.any():
            meter.slip.max_m = max(meter.slip.max_m, float(np.linalg.norm(feet[c] - start[c], axis=1).max()))
        meter.add(mjf.root_pose(), frame.body_in_world)
        if on_frame:
            on_frame(frame.index, mjf)
    return meter.report("kinematic", engine.path, engine.gait.period_s, engine.rate_hz, engine.height_m)


def physics_preview(engine: Engine, seconds: float, options: ModelOptions | None = None,
                    mjf: MjFigure | None = None, on_frame: OnFrame | None = None,
                    settle_s: float = SETTLE_S, rig=None, stop_when_fallen: bool = False,
                    closed_loop: bool = False) -> Report:
    """Walk the figure in physics: the first frame's pose is held for `settle_s`, then every frame's
    joint angles become the actuators' targets for one frame of simulation. Foot slip is the
    horizontal travel of each foot's contact point while the foot touches the ground; saturation
    the fraction of the walk's physics steps each actuator spent at its torque limit. The actuators
    are `rig`'s servos where a rig is given (MjFigure). `stop_when_fallen`: end the run at the first
    frame the figure is down (the report then covers the frames until then).

    `closed_loop`: the engine is steered from the measured root pose (`steering.PoseSteering`: its
    path re-anchored once a gait period, on the schedule of a copy of the engine walking open loop),
    as a puppet with a pose estimate would be; the report's commanded poses are then that copy's (what
    was asked for), on the path it started with."""
    mjf = mjf or MjFigure(engine.figure, options, frame_dt_s=engine.dt, rig=rig)
    meter = _Meter(len(engine.figure.legs))
    dt = mjf.model.opt.timestep
    act = mjf.layout.actuators
    limit = SATURATED_OF_LIMIT * mjf.model.actuator_forcerange[act, 1]
    saturated = np.zeros(len(act))
    steps = 0
    path = engine.path
    planned = copy.deepcopy(engine) if closed_loop else None
    reference = planned.run(seconds) if planned is not None else None
    steering = None if planned is None else PoseSteering(
        engine, schedule=lambda k: float(planned.body.progress(k, 1)[0]))
    frames = engine.run(seconds)
    first = next(frames)
    if reference is not None:
        next(reference)
    mjf.set_pose(first.body_in_world, first.q)
    for _ in range(int(round(settle_s / engine.dt))):
        mjf.step_frame(first.q, engine.dt)

    def advance(frame: Frame) -> None:
        nonlocal steps
        mjf.data.ctrl[act] = frame.q
        for _ in range(mjf.substeps):
            mujoco.mj_step(mjf.model, mjf.data)
            meter.slip.step(mjf.foot_contacts(), mjf.contact_point_velocity(), dt)
            saturated[np.abs(mjf.data.actuator_force[act]) >= limit] += 1
        steps += mjf.substeps
        root = mjf.root_pose()
        meter.add(root, frame.body_in_world if reference is None else next(reference).body_in_world)
        if steering is not None:
            steering.observe(frame, root)
        if on_frame:
            on_frame(frame.index, mjf)

    meter.add(mjf.root_pose(), first.body_in_world)
    if on_frame:
        on_frame(first.index, mjf)
    down = FALL_HEIGHT_OF_STANDING * engine.height_m
    for frame in frames:
        advance(frame)
        if stop_when_fallen and (mjf.data.xmat[mjf.layout.root_body, 8] < FALL_UPRIGHT
                                 or mjf.data.xpos[mjf.layout.root_body, 2] < down):
            break
    meter.saturation = dict(zip(engine.figure.joint_names, (saturated / max(steps, 1)).tolist(), strict=True))
    rep = meter.report("physics", path, engine.gait.period_s, engine.rate_hz, engine.height_m)
    if steering is not None:
        rep.loop, rep.reanchors, rep.reanchors_refused = "closed", steering.commands, steering.refused
    return rep
