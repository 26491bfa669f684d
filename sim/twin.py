"""The MuJoCo twin: an emulated bus's servos moved by MuJoCo physics of the rig's figure.

Every servo of the rig's emulated buses is `external` (its own motion model off). The actuators are
the servos as mounted (`mounted.py`): built from each servo's shaft direction and the model's hinges,
not from the rig's signs, so a rig whose signs disagree with its mounting moves the twin the wrong
way. Each step the twin reads every servo's goal position and torque flag, makes each goal (the
servo's angle from its zero) its actuator's target (an actuator whose servo has torque off exerts
nothing), advances the physics, and writes back present position, velocity and load (actuator torque
/ stall torque, in the servo's 0.1 % units, in its own sense) with `set_present`. Virtual joints (no
servo) hold the figure's reference angles.

Two clocks: `step(dt)` is lock-step (it also advances the buses' clocks, so watchdogs and timed faults
follow simulated time) — for tests; `start()` runs the same loop in its own thread, paced to the wall
clock, for `poda emulate RIG --twin FIGURE`, `poda drive --twin` and `poda demo` (poda_hw/cli/_twin.py's
`BusTwin`: in a process of its own).
"""

from __future__ import annotations

import threading
import time
from collections import Counter

import numpy as np

from ..bridge.rig import Rig
from .actuators import SERVOS
from .mjcf import ModelOptions
from .mjfigure import MjFigure
from .mounted import MountedServos
from .preview import SlipMeter
from .servo import EmulatedServo

#: real-time thread: physics advanced in slices of this many seconds (goals read and present positions
#: written once a slice; a servo-side update costs ~0.2 ms of Python per servo)
SLICE_S = 0.01


def servo_profile_of(rig: Rig) -> str:
    """The MJCF servo profile for a rig: its most common servo model that has one (default XL430)."""
    names = Counter(j.model.name for j in rig.joints if j.model.name in SERVOS)
    return names.most_common(1)[0][0] if names else next(iter(SERVOS))


class Twin:
    """MuJoCo physics behind `buses` ({bus name: EmulatedBus}) of `rig`. Start the figure standing at
    its reference pose, feet on the ground (`place()`); `mjf` is the MuJoCo state (MjFigure)."""

    def __init__(self, rig: Rig, buses: dict, options: ModelOptions | None = None):
        self.rig = rig
        self.buses = buses
        self.options = options or ModelOptions(servo=servo_profile_of(rig))
        self.mjf = MjFigure(rig.figure, self.options)
        self.mount = MountedServos(rig, self.mjf)
        m = self.mjf.model
        self._act = self.mjf.layout.actuators
        self._kp = m.actuator_gainprm[self._act, 0].copy()
        self._stall = m.actuator_forcerange[self._act, 1].copy()
        # per rig bus: the EmulatedServo list in bus order (None: not emulated)
        self._servos: list[list[EmulatedServo] | None] = []
        for bus in rig.buses:
            eb = buses.get(bus.name)
            if eb is None:
                self._servos.append(None)
                continue
            servos = [eb.servo(s.id) for s in bus.servos]
            for s in servos:
                s.external = True
            self._servos.append(servos)
        self.q_goal = rig.figure.reference_q.copy()
        self.t_s = 0.0
        self.lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.record_hz: float | None = None
        self.history: list[tuple[float, np.ndarray]] = []   # (t_s, qpos copy) at record_hz
        self.slip = SlipMeter(len(rig.figure.legs))
        self.place()

    def place(self, body_in_world: np.ndarray | None = None, q: np.ndarray | None = None) -> None:
        """Put the figure at `q` (default: reference) with its root pose (default: standing over the
        origin, the lowest foot on the ground), and write the present positions to the servos."""
        fig = self.rig.figure
        q = fig.reference_q.copy() if q is None else np.asarray(q, dtype=float)
        if body_in_world is None:
            body_in_world = np.eye(4)
            feet = fig.feet_in_body(q)
            radius = min(c.foot_radius_m for c in fig.legs) if fig.legs else 0.0
            body_in_world[2, 3] = radius - (feet[:, 2].min() if len(feet) else 0.0)
        with self.lock:
            self.q_goal = q.copy()
            self.mjf.set_pose(body_in_world, q)
            self.mount.ctrl(q)
            self._write_present()

    def _read_goals(self) -> None:
        """Each emulated servo's goal and torque flag → its actuator's target and gain; the joints of
        buses that are not emulated hold `q_goal`."""
        goal = np.full(self.rig.n_servos, np.nan)
        goals = self.rig.split(goal)    # views of `goal`, per bus
        torque = np.ones(self.rig.n_joints, dtype=bool)
        for b, servos in enumerate(self._servos):
            if servos is not None:
                goals[b][:] = [s.goal_ticks for s in servos]
                torque[self.rig.bus_joint_index(b)] = [s.torque_enabled for s in servos]
        m = self.mjf.model
        m.actuator_gainprm[self._act, 0] = np.where(torque, self._kp, 0.0)
        m.actuator_biasprm[self._act, 1] = np.where(torque, -self._kp, 0.0)
        self.mount.ctrl(self.q_goal, goal)

    def _write_present(self) -> None:
        ticks = self.rig.split(self.mount.present_ticks())
        vel = self.rig.split(self.mount.velocity_ticks_s())
        load = self.rig.split(self.mount.load(self._stall))
        for b, servos in enumerate(self._servos):
            if servos is None:
                continue
            for s, t, v, ld in zip(servos, ticks[b], vel[b], load[b]):
                s.set_present(int(t), float(v), int(ld))

    def _advance(self, dt_s: float) -> None:
        self._read_goals()
        self.mjf.step_frame(dt_s=dt_s)
        self.slip.step(self.mjf.foot_contacts(), self.mjf.contact_point_velocity(), dt_s)
        self.t_s += dt_s
        self._write_present()
        if self.record_hz and (not self.history or self.t_s - self.history[-1][0] >= 1.0 / self.record_hz - 1e-9):
            self.history.append((self.t_s, self.mjf.data.qpos.copy()))

    def record(self, rate_hz: float | None) -> None:
        """Keep the physics state (qpos) `rate_hz` times a simulated second in `history` (None: stop)."""
        self.record_hz = rate_hz

    def step(self, dt_s: float) -> None:
        """Lock-step: goals in, `dt_s` of physics, present state out; the buses' clocks advance too."""
        with self.lock:
            self._advance(dt_s)
            for bus in self.buses.values():
                bus.step(dt_s)

    # -- real time ---------------------------------------------------------------------------
    def start(self) -> None:
        """Run the physics in a thread, paced to the wall clock (bus clocks stay on the wall clock)."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mujoco-twin", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_t = time.perf_counter()
        while not self._stop.is_set():
            with self.lock:
                self._advance(SLICE_S)
            next_t += SLICE_S
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:      # slower than real time: do not try to catch up
                next_t = time.perf_counter()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
