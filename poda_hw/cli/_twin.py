"""`poda drive --twin`: the MuJoCo twin of a live drive (docs/live.md#the-mujoco-twin---twin).

- With a rig on `--port emulated` (`BusTwin`): the rig's emulated buses and the MuJoCo twin behind
  them (poda_hw.sim.twin, real time) are served on ptys from a process of their own — `poda emulate
  RIG --twin FIGURE` forked — and the stream opens those ptys as it would real adapters (the physics
  never shares the stream's interpreter lock). On close the child says how the twin moved; `poda demo`
  also takes back the physics states it recorded, to render them.
- Without a rig (`EngineTwin`): the engine's frames become the position actuators' targets of a
  MuJoCo model of the figure, one frame of physics each (poda_hw.sim.preview's physics preview, live).

Both end with one line: how far the twin's body and feet moved, the largest foot slip in contact and
whether it fell (its body's z axis tipped past FALL_UPRIGHT).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bridge.rig import Rig
from ..figure.model import Figure
from ..live.ahead import end, fork, receive
from ..locomotion.engine import Frame
from ._drivers import emulated_buses

#: the twin fell when its body's z axis points less up than this (cos of the tilt)
FALL_UPRIGHT = 0.5


class _Motion:
    """What a twin did: its root's and feet's first and last positions (m), the least upright, slip."""

    def __init__(self, root: np.ndarray, feet: np.ndarray):
        self.root0, self.root = root[:3, 3].copy(), root[:3, 3].copy()
        self.feet0, self.feet = feet.copy(), feet.copy()
        self.upright = float(root[2, 2])

    def add(self, root: np.ndarray, feet: np.ndarray) -> None:
        self.root, self.feet = root[:3, 3].copy(), feet.copy()
        self.upright = min(self.upright, float(root[2, 2]))

    def line(self, slip_m: float) -> str:
        body = float(np.linalg.norm(self.root[:2] - self.root0[:2]))
        feet = np.linalg.norm(self.feet[:, :2] - self.feet0[:, :2], axis=1)
        fell = "; it FELL" if self.upright < FALL_UPRIGHT else ""
        return (f"MuJoCo twin: the body moved {body:.3f} m, the feet {feet.min():.3f}-{feet.max():.3f} m, "
                f"foot slip in contact up to {slip_m * 1e3:.1f} mm, upright {self.upright:.2f}{fell}")


class EngineTwin:
    """The engine's frames played in MuJoCo physics as they come (`frame(f)`), for `figure` at the
    engine's frame time `dt_s`; `line()` says how the twin moved."""

    def __init__(self, figure: Figure, dt_s: float):
        from ..sim.mjfigure import MjFigure  # MuJoCo: the sim extra
        from ..sim.preview import SlipMeter
        self.mjf = MjFigure(figure, frame_dt_s=dt_s)
        self.slip = SlipMeter(len(figure.legs))
        self.dt_s = dt_s
        self.motion: _Motion | None = None

    def frame(self, frame: Frame) -> None:
        import mujoco
        mjf = self.mjf
        if self.motion is None:          # the first frame: its pose, placed, then physics from there
            mjf.set_pose(frame.body_in_world, frame.q)
            self.motion = _Motion(mjf.root_pose(), mjf.feet())
        mjf.data.ctrl[mjf.layout.actuators] = frame.q
        dt = mjf.model.opt.timestep
        for _ in range(mjf.substeps):
            mujoco.mj_step(mjf.model, mjf.data)
            self.slip.step(mjf.foot_contacts(), mjf.contact_point_velocity(), dt)
        self.motion.add(mjf.root_pose(), mjf.feet())

    def line(self) -> str:
        return self.motion.line(self.slip.max_m) if self.motion is not None else "MuJoCo twin: no frame"


@dataclass
class TwinReport:
    """What a `BusTwin` did: `line` (how it moved), `history` [(t_s, qpos (nq,))] at its record rate (empty
    without one), the largest foot slip in contact (m), and each bus's counters {bus name: {key: n}}."""

    line: str
    history: list[tuple[float, np.ndarray]] = field(default_factory=list)
    slip_max_m: float = 0.0
    stats: dict[str, dict[str, int]] = field(default_factory=dict)


def _serve(rig: Rig, conn, record_hz: float | None, priority: int) -> None:
    """The child's part: the emulated buses and the twin behind them on ptys (their paths sent; served at
    real-time `priority` where permitted when > 0), until the parent closes; then its `TwinReport`."""
    from ..sim.twin import Twin
    buses = emulated_buses(rig)
    twin = Twin(rig, buses)
    twin.record(record_hz)
    motion = _Motion(twin.mjf.root_pose(), twin.mjf.feet())
    twin.start()
    try:
        conn.send({name: bus.open_pty(priority) for name, bus in buses.items()})
        while not conn.poll(0.05):
            with twin.lock:
                motion.add(twin.mjf.root_pose(), twin.mjf.feet())
        conn.recv()
        twin.stop()
        motion.add(twin.mjf.root_pose(), twin.mjf.feet())
        conn.send(TwinReport(motion.line(twin.slip.max_m), twin.history, twin.slip.max_m,
                             {name: {k: int(v) for k, v in bus.stats.items()} for name, bus in buses.items()}))
    finally:
        twin.stop()
        for bus in buses.values():
            bus.close()


class BusTwin:
    """`rig`'s emulated buses with the MuJoCo twin behind them, in a process of their own: `ports`
    {bus name: pty path} for `--port`; `close()` ends it and returns its `TwinReport` (with the physics
    state `record_hz` times a second when given). `priority` > 0: the ptys are served by real-time threads
    where permitted (`poda emulate --realtime`)."""

    def __init__(self, rig: Rig, record_hz: float | None = None, priority: int = 0):
        self._process, self._conn = fork(lambda conn: _serve(rig, conn, record_hz, priority))
        self.ports: dict[str, str] = receive(self._process, self._conn)

    def close(self) -> TwinReport:
        try:
            self._conn.send(None)
            return receive(self._process, self._conn)
        finally:
            end(self._process, self._conn)
