"""Rigs: how a figure's joints map onto servos on serial buses (`configs/rigs/*.toml`, docs/rigs.md).

One figure, many rigs. A rig names its figure, its buses (driver, port, baud, protocol) and, per figure
joint, the servo that drives it: bus, id, model, mounting (`shaft`: the direction its shaft faces;
the joint's sign follows from it, `mounting.py`), zero offset, limits and max speed — or
`virtual = true` for a joint no servo drives. Angle ↔ tick conversion, per joint j on servo model m
(`angle_to_ticks`, `ticks_to_angle`: the only place it is written):

    ticks_j = centre_m + zero_offset_ticks_j + sign_j · q_j · ticks_per_rad_m

(4096 ticks per turn centred on 2048 for Dynamixel X and STS; 1024 over 300° centred on 512 for AX-12A
and SCS0009). A calibration file `<rig stem>.calibration.json` beside the rig, written by
`poda calibrate`, overrides the zero offsets it lists. Everything is validated at load and every
problem reported as `file:line: key: message`; nothing is built from a rig that did not validate.

The rig's servo vector: the servos of every bus concatenated in bus order (`buses[b].servos` order
within a bus), S servos in all — `Rig.servos`; `split()` cuts an (S,) array into the per-bus arrays a
`Driver` takes, `join()` puts them back.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.bounds import DEFAULT_RATE_HZ, MAX_ANGLE_DEG, MAX_RATE_HZ, MIN_RATE_HZ
from ..config.schema import Source, Table
from ..config.untrusted import Unreadable, read_text
from ..drivers.base import BusSpec, Driver, ServoSpec
from ..drivers.models import MODELS, PWM_MODELS, ServoModel, protocol_max_id, pwm_servo
from ..drivers.registry import load_driver
from ..errors import ConfigError, PodaError, Problem
from ..figure.loader import load_figure, resolve_figure, resolve_shipped, shipped
from ..figure.model import Figure
from .mounting import MAX_OFF_AXIS_DEG, joint_axes, mounting_sign, named, parse_shaft

ON_FAULT = ("torque_off", "hold")
PROTOCOL_ALIASES = {"2": "2.0", "2.0": "2.0", "1": "1.0", "1.0": "1.0", "sts": "sts", "scs": "scs", "lx16a": "lx16a"}
MAX_CALIBRATION_BYTES = 1 << 20
#: a zero offset is at most a full turn of the finest servo here (ticks)
MAX_OFFSET_TICKS = max(m.ticks for m in MODELS.values())


def angle_to_ticks(zero_ticks, ticks_per_rad, q_rad):
    """Servo ticks (float, unrounded) at joint angle `q_rad`: zero_ticks + ticks_per_rad · q_rad, with
    `zero_ticks` = centre + zero offset and `ticks_per_rad` signed. Elementwise on arrays."""
    return zero_ticks + ticks_per_rad * q_rad


def ticks_to_angle(zero_ticks, ticks_per_rad, ticks):
    """The inverse of `angle_to_ticks`: joint angle (rad) at servo position `ticks`. Elementwise."""
    return (ticks - zero_ticks) / ticks_per_rad


#: the fraction of a bus's wire limit a stream runs at by default (`Rig.default_rate_hz`)
WIRE_MARGIN = 0.75


@dataclass(frozen=True)
class RigJoint:
    """A figure joint driven by a servo. Angles in rad; the limits are the rig's within the figure's
    (their intersection: the servo's own position limits are written from them). `shaft` (3,) is the
    unit direction the servo's shaft faces (root section axes, reference pose); `sign` follows from it."""

    name: str
    index: int  # in the figure's joint vector
    bus: int  # index into Rig.buses
    id: int
    model: ServoModel
    sign: int
    zero_offset_ticks: int
    lower_rad: float
    upper_rad: float
    max_speed_rad_s: float
    shaft: tuple[float, float, float]

    @property
    def zero_ticks(self) -> float:
        """Ticks at 0 rad: the model's centre plus the zero offset."""
        return float(self.model.centre_ticks + self.zero_offset_ticks)

    @property
    def ticks_per_rad(self) -> float:
        """Ticks per rad, with the joint's sign."""
        return self.sign * self.model.ticks_per_rad

    def ticks(self, q_rad: float) -> float:
        """Ticks (float, unrounded) at joint angle `q_rad`."""
        return float(angle_to_ticks(self.zero_ticks, self.ticks_per_rad, q_rad))

    def tick_range(self) -> tuple[int, int]:
        """(low, high) ticks the joint's limits map to, rounded inwards (never past a limit)."""
        a, b = self.ticks(self.lower_rad), self.ticks(self.upper_rad)
        return int(math.ceil(min(a, b) - 1e-9)), int(math.floor(max(a, b) + 1e-9))


def range_problem(model: ServoModel, lo: int, hi: int) -> str | None:
    """Why ticks lo..hi cannot be commanded on `model` (None if they can)."""
    if hi - lo > model.ticks - 1:
        return (f"span {(hi - lo) / model.ticks_per_rad * 180 / math.pi:.1f} deg exceeds the "
                f"{model.name}'s range of {model.range_deg:g} deg")
    if lo >= model.min_tick and hi <= model.max_tick:
        return None
    if model.wraps:
        return (f"map to ticks {lo}..{hi}, which straddles the encoder wrap at "
                f"{model.max_tick}/0 of the {model.name}; shift the zero offset or re-seat the horn")
    return (f"map to ticks {lo}..{hi}, beyond the {model.name}'s range {model.min_tick}..{model.max_tick} "
            f"({model.range_deg:g} deg)")


class Rig:
    """A validated rig. Per-joint arrays are (n_joints,) in the figure's joint order; per-servo arrays
    (S,) in the servo vector's order (the module doc); per-bus arrays (n_servos_on_bus,) in
    `buses[b].servos` order.

    Servo arrays: `servo_joint` (S,) figure joint index, `servo_zero_ticks` (S,) ticks at 0 rad,
    `servo_ticks_per_rad` (S,) ticks per rad with sign; `bus_sizes` servos per bus."""

    def __init__(self, path: Path, figure: Figure, buses: tuple[BusSpec, ...], joints: list[RigJoint],
                 on_fault: str, calibration: Path | None):
        self.path, self.figure, self.buses, self.joints = path, figure, buses, joints
        self.on_fault, self.calibration = on_fault, calibration
        n = figure.n_joints
        self.joint_names = list(figure.joint_names)
        self.driven = np.zeros(n, bool)
        self.lower_rad, self.upper_rad = figure.lower.copy(), figure.upper.copy()
        self.max_speed_rad_s = np.full(n, np.inf)
        for j in joints:
            self.driven[j.index] = True
            self.lower_rad[j.index], self.upper_rad[j.index] = j.lower_rad, j.upper_rad
            self.max_speed_rad_s[j.index] = j.max_speed_rad_s
        by_key = {(j.bus, j.id): j for j in joints}
        self.servos = tuple(by_key[(b, s.id)] for b, bus in enumerate(buses) for s in bus.servos)
        self.bus_sizes = [len(bus.servos) for bus in buses]
        self.servo_joint = np.array([j.index for j in self.servos], dtype=np.int64)
        self.servo_zero_ticks = np.array([j.zero_ticks for j in self.servos], dtype=float)
        self.servo_ticks_per_rad = np.array([j.ticks_per_rad for j in self.servos], dtype=float)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_servos(self) -> int:
        return len(self.servos)

    def split(self, ticks: np.ndarray) -> list[np.ndarray]:
        """(S,) → per bus (n_b,) arrays (views)."""
        return np.split(ticks, np.cumsum(self.bus_sizes)[:-1])

    def join(self, per_bus: Sequence) -> np.ndarray:
        """Per-bus tick arrays → (S,) int64."""
        return np.concatenate([np.asarray(t, dtype=np.int64) for t in per_bus]) if per_bus else np.zeros(0, np.int64)

    def servo_ticks(self, q_servo_rad: np.ndarray) -> np.ndarray:
        """Servo angles (..., S) rad, in servo-vector order → (..., S) float ticks; no rounding, no limits."""
        return angle_to_ticks(self.servo_zero_ticks, self.servo_ticks_per_rad, np.asarray(q_servo_rad, dtype=float))

    def servo_rad(self, ticks: np.ndarray) -> np.ndarray:
        """(..., S) ticks → (..., S) servo angles in rad."""
        return ticks_to_angle(self.servo_zero_ticks, self.servo_ticks_per_rad, np.asarray(ticks, dtype=float))

    def ticks(self, q: np.ndarray) -> np.ndarray:
        """Joint angles q (n_joints,) rad → (S,) float ticks; no rounding, no limits."""
        return self.servo_ticks(np.asarray(q, dtype=float)[self.servo_joint])

    def bus_joint_index(self, b: int) -> np.ndarray:
        """(n_servos_on_bus,) figure joint index of each servo on bus b."""
        return self.split(self.servo_joint)[b]

    def to_ticks(self, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """Joint angles q (n_joints,) rad → per bus (n_servos,) int64 goal ticks. No clipping: limits are
        checked by the caller (`out_of_limits`) before anything is sent."""
        return tuple(self.split(np.rint(self.ticks(q)).astype(np.int64)))

    def to_radians(self, ticks: Sequence) -> np.ndarray:
        """Per-bus tick arrays (as from `to_ticks` or Driver.read_present) → q (n_joints,) rad; NaN for
        virtual joints."""
        q = np.full(self.n_joints, np.nan)
        if self.servos:
            q[self.servo_joint] = self.servo_rad(np.concatenate([np.asarray(t, dtype=float) for t in ticks]))
        return q

    def out_of_limits(self, q: np.ndarray) -> np.ndarray:
        """(n_joints,) bool: driven joints whose angle lies outside the rig's limits."""
        q = np.asarray(q, dtype=float)
        return self.driven & ((q < self.lower_rad) | (q > self.upper_rad))

    def calibration_path(self) -> Path:
        return calibration_path(self.path)

    def default_rate_hz(self, feedback_every: int = 1) -> float:
        """The frame rate to stream at when none is given: DEFAULT_RATE_HZ, or where a bus's wire
        (`Driver.wire_s`) cannot keep it, WIRE_MARGIN of the fastest rate it keeps, in whole Hz (a
        stream nearer its wire limit skips frames: each round trip costs a little more than its bytes)."""
        rate = DEFAULT_RATE_HZ
        for b in self.buses:
            wire = load_driver(b.driver).wire_s(b) if b.driver else None
            if wire is not None:
                write_s, read_s = wire
                best_hz = 1.0 / max(write_s + read_s / feedback_every, (write_s + read_s) / 2.0)
                rate = min(rate, max(MIN_RATE_HZ, math.floor(WIRE_MARGIN * best_hz)))
        return rate

    def check_rate(self, rate_hz: float, feedback_every: int = 1) -> None:
        """Refuse (PodaError), before anything is sent, a frame rate the buses cannot keep: outside
        MIN_RATE_HZ..MAX_RATE_HZ; beyond a bus's wire limit (`Driver.wire_s`: its goals every frame and
        its present positions every `feedback_every` frames must fit in the frames' periods on
        average, and a frame that also reads in less than two periods, so that none is skipped); or
        a frame period over half a bus's watchdog (goals are its only instructions between frames:
        one late frame must not trip it and stop every servo)."""
        if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
            raise PodaError(f"rate {rate_hz:g} Hz: the frame rate must be {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz")
        period_ms = 1000.0 / rate_hz
        for b in self.buses:
            wire = load_driver(b.driver).wire_s(b) if b.driver else None
            if wire is not None:
                write_ms, read_ms = 1000.0 * wire[0], 1000.0 * wire[1]
                frame_ms = write_ms + read_ms / feedback_every
                if period_ms < frame_ms or 2.0 * period_ms <= write_ms + read_ms:
                    best = 1000.0 / max(frame_ms, (write_ms + read_ms) / 2.0)
                    raise PodaError(
                        f"rate {rate_hz:g} Hz: bus '{b.name}' of {self.path} cannot keep a frame every "
                        f"{period_ms:.3g} ms: at {b.baud} baud its {len(b.servos)} goals take {write_ms:.1f} ms "
                        f"of wire and reading their positions {read_ms:.1f} ms (every {feedback_every} "
                        f"frame(s)); stream at {math.floor(best * 10) / 10:g} Hz or less, or read positions "
                        f"less often (--feedback-every; the goals alone allow {1000.0 / write_ms:.0f} Hz)")
            if b.watchdog_ms and period_ms > 0.5 * b.watchdog_ms:
                raise PodaError(f"rate {rate_hz:g} Hz: a frame every {period_ms:g} ms is too slow for bus "
                                f"'{b.name}' of {self.path} (watchdog_ms = {b.watchdog_ms}: its servos stop after "
                                f"{b.watchdog_ms} ms without an instruction); stream at "
                                f"{2000.0 / b.watchdog_ms:g} Hz or more (two frames a watchdog interval)")


def calibration_path(rig_path: Path) -> Path:
    return Path(rig_path).with_name(Path(rig_path).stem + ".calibration.json")


def shipped_rigs() -> list[Path]:
    return shipped("rigs")


def resolve_rig(arg: str | Path) -> Path:
    """A path as given if it exists, else a shipped rig by name (`dxl_quadruped`)."""
    return resolve_shipped(arg, "rigs")


def load_rig(path: str | Path, calibration: bool = True) -> Rig:
    """Load and validate a rig (a path or a shipped rig's name) and its figure; raises ConfigError.
    With `calibration`, the calibration file beside the rig (if any) supplies zero offsets."""
    path = resolve_rig(path)
    src = Source.load(path)
    return _Loader(src, path, calibration).run()


@dataclass(frozen=True)
class _Bus:
    """A [buses.NAME] table as read: each value None where the table gave none or a bad one (reported)."""

    name: str
    table: Table
    driver: str | None
    cls: type[Driver] | None
    port: str | None
    baud: int | None
    protocol: str | None
    model: ServoModel | None  # the default model of the bus's joints
    return_delay_us: int | None
    watchdog_ms: int | None
    latency_timer_ms: int | None
    frequency_hz: float | None
    pwm: tuple[tuple[int, int], float] | None  # hobby PWM servos: (pulse_us (lo, hi), pulse_range_deg)
    board: str | None  # the controller board's model (drivers with `boards`)
    fast_sync_read: bool | None  # Dynamixel 2.0: positions by Fast Sync Read where the servos can

    def id_problem(self, sid: int) -> str | None:
        """Why servo id (or board channel) `sid` cannot be on this bus, or None: a board's channels (the
        driver's `boards`, else its `max_id`), or the ids of the bus's protocol (drivers.models.protocol_max_id:
        Dynamixel 2.0 0..252, 1.0, Feetech and LX-16A 0..253)."""
        if sid < 0:
            return f"id {sid}: ids and channels start at 0"
        if self.cls is None:  # the bus itself was reported
            return None
        top = protocol_max_id(self.protocol) if self.protocol else None
        if top is not None:
            return f"id {sid}: protocol {self.protocol} ids run 0..{top}" if sid > top else None
        top = self.cls.boards.get(self.board or "", self.cls.max_id) if self.cls.boards else self.cls.max_id
        what = f"the {self.board}" if self.board else f"driver {self.driver}"
        return f"channel {sid}: {what} has channels 0..{top}" if sid > top else None


@dataclass(frozen=True)
class _Joint:
    """A driven joint as read, with what its later messages need: its table, the limits the rig gave
    (rad; None: the figure's), and the calibration file its zero offset came from (None: the rig)."""

    joint: RigJoint
    table: Table
    given_rad: tuple[float, float] | None
    offset_from: str | None = None


class _Loader:
    """Phases: the figure, the buses (`_Bus`), the joints (`_Joint`), the calibration's zero offsets,
    the tick ranges, the bus specs and the drivers' own checks; problems are collected in `src`."""

    def __init__(self, src: Source, path: Path, calibration: bool):
        self.src, self.path, self.use_calibration = src, path, calibration
        self._model_reported: set[str] = set()  # buses whose default model's protocol was reported

    def run(self) -> Rig:
        src = self.src
        root = src.root()
        figure = self._figure(root)
        on_fault = root.text("on_fault", "torque_off", choices=ON_FAULT)
        buses = self._buses(root)
        if figure is None:
            root.used.add("joints")
        joints = self._joints(root, figure, buses) if figure is not None else []
        root.done()
        src.raise_if_any()
        assert figure is not None and on_fault is not None  # both were reported otherwise
        cal = calibration_path(self.path)
        loaded_cal = None
        if self.use_calibration and cal.exists():
            joints = self._calibrated(joints, cal, figure)
            loaded_cal = cal
        self._check_ranges(joints)
        specs = self._bus_specs(buses, joints)
        self._driver_checks(buses, specs)
        src.raise_if_any()
        return Rig(self.path, figure, tuple(specs), [j.joint for j in joints], on_fault, loaded_cal)

    # -- figure --------------------------------------------------------------------------------
    def _figure(self, root: Table) -> Figure | None:
        name = root.text("figure")
        if name is None:
            return None
        local = self.path.parent / name
        target = local if local.exists() else resolve_figure(name)
        if not Path(target).exists():
            root.problem("figure", f"no figure '{name}' (neither a file beside the rig nor a shipped figure)")
            return None
        try:
            return load_figure(target)
        except ConfigError as e:
            self.src.problems.extend(e.problems)
            return None

    # -- buses ---------------------------------------------------------------------------------
    def _buses(self, root: Table) -> list[_Bus]:
        t = root.table("buses")
        if t is None:
            return []
        out = []
        if not t.keys():
            t.problem(None, "a rig needs at least one bus")
        for name in t.keys():
            bt = t.table(name)
            if bt is not None:
                out.append(self._bus(name, bt))
        t.done()
        return out

    def _bus(self, name: str, bt: Table) -> _Bus:
        driver = bt.text("driver")
        cls = None
        if driver is not None:
            try:
                cls = load_driver(driver)
            except PodaError as e:
                bt.problem("driver", str(e))
        port = bt.text("port")
        baud = bt.integer("baud", 1_000_000, lo=1)
        given = bt.text("protocol", None)
        if given is not None and given not in PROTOCOL_ALIASES:
            bt.problem("protocol", f"must be one of {', '.join(dict.fromkeys(PROTOCOL_ALIASES.values()))}; "
                                   f"got '{given}'")
            given = None
        protocol = PROTOCOL_ALIASES.get(given) if given else None
        if cls is not None:
            if cls.protocols is not None and protocol is None and "protocol" not in bt:
                bt.problem(None, f"missing required key 'protocol' (driver {driver} speaks "
                                 f"{', '.join(cls.protocols)})")
            elif cls.protocols is not None and protocol not in cls.protocols and protocol:
                bt.problem("protocol", f"driver {driver} speaks {', '.join(cls.protocols)}, not {protocol}")
                protocol = None  # reported: no model checks against it
            if cls.bauds is not None and baud is not None and baud not in cls.bauds:
                bt.problem("baud", f"{baud} is not a baud rate driver {driver} supports "
                                   f"({', '.join(str(x) for x in cls.bauds)})")
        model = self._model(bt, "model", None)
        bus = _Bus(name, bt, driver, cls, port, baud, protocol, model,
                   bt.integer("return_delay_us", 0, lo=0, hi=508), bt.integer("watchdog_ms", 0, lo=0, hi=2540),
                   bt.integer("latency_timer_ms", 16, lo=1, hi=255), bt.num("frequency_hz", 50.0, lo=0.0, lo_open=True),
                   self._pwm(bt, model), self._board(bt, driver, cls), bt.flag("fast_sync_read", True))
        bt.done()
        return bus

    def _board(self, bt: Table, driver: str | None, cls: type[Driver] | None) -> str | None:
        """The `board` key: required by a driver that drives several boards, refused by the others."""
        if cls is None:
            bt.used.add("board")
            return None
        if not cls.boards:
            if "board" in bt:
                bt.used.add("board")
                bt.problem("board", f"driver {driver} drives no choice of boards")
            return None
        if "board" not in bt:
            bt.problem(None, f"missing required key 'board' (driver {driver}: {', '.join(cls.boards)})")
            return None
        return bt.text("board", None, choices=cls.boards)

    def _pwm(self, bt: Table, model: ServoModel | None) -> tuple[tuple[int, int], float] | None:
        """A PWM bus's pulse range (µs) and the angle it turns over it, from `pulse_us` and
        `pulse_range_deg` (defaults: the model's); None if the bus's model is no PWM servo."""
        if model is None or model.protocol != "pwm":
            for k in ("pulse_us", "pulse_range_deg"):
                if k in bt:
                    bt.used.add(k)
                    if model is not None:
                        bt.problem(k, f"only for hobby PWM servos ({', '.join(PWM_MODELS)}), not the {model.name}")
            return None
        pulse = bt.vec("pulse_us", 2, [model.min_tick, model.max_tick + 1], lo=1, hi=1_000_000)
        deg = bt.num("pulse_range_deg", model.range_deg, lo=0.0, hi=MAX_ANGLE_DEG, lo_open=True)
        if pulse is not None and not (pulse[0] < pulse[1] and all(x == int(x) for x in pulse)):
            bt.problem("pulse_us", f"must be two whole µs, the shorter first, got {[f'{x:g}' for x in pulse]}")
            pulse = None
        if pulse is None or deg is None:
            return None
        return (int(pulse[0]), int(pulse[1])), deg

    def _model(self, t: Table, key: str, default: str | None) -> ServoModel | None:
        name = t.text(key, default)
        if name is None:
            return None
        known = MODELS | PWM_MODELS
        if name not in known:
            t.problem(key, f"unknown servo model '{name}'; known: {', '.join(known)}")
            return None
        return known[name]

    # -- joints --------------------------------------------------------------------------------
    def _joints(self, root: Table, figure: Figure, buses: list[_Bus]) -> list[_Joint]:
        names = figure.joint_names
        index = {n: i for i, n in enumerate(names)}
        chains = {n.split(".", 1)[0] for n in names}
        t = root.table("joints")
        if t is None:
            return []
        seen: set[str] = set()
        axes = joint_axes(figure, figure.reference_q)
        out: list[_Joint] = []
        used_ids: dict[tuple[int, int], str] = {}  # (bus index, id) -> joint name
        for chain in t.keys():
            ct = t.table(chain)
            if ct is None:
                continue
            if chain not in chains:
                ct.problem(None, f"unknown chain '{chain}'; the figure {figure.name} has {', '.join(sorted(chains))}")
                ct.used.update(ct.keys())
                ct.done()
                continue
            for joint in ct.keys():
                jt = ct.table(joint)
                name = f"{chain}.{joint}"
                if jt is None:
                    continue
                if name not in index:
                    own = [n.split(".", 1)[1] for n in names if n.startswith(chain + ".")]
                    jt.problem(None, f"unknown joint '{name}'; chain {chain} has {', '.join(own)}")
                    continue
                seen.add(name)
                j = self._joint(jt, name, index[name], figure, buses, used_ids, axes[index[name]])
                if j is not None:
                    out.append(j)
            ct.done()
        t.done()
        for name in names:
            if name not in seen:
                chain, joint = name.split(".", 1)
                self.src.problem(("joints", chain, joint),
                                 f"figure joint '{name}' has no servo: give it one or mark it virtual = true")
        return out

    def _joint(self, jt: Table, name: str, i: int, figure: Figure, buses: list[_Bus],
               used_ids: dict[tuple[int, int], str], axis: np.ndarray) -> _Joint | None:
        if jt.flag("virtual", False):
            for k in jt.keys():
                if k != "virtual":
                    jt.problem(k, "a virtual joint has no servo: remove this key")
                    jt.used.add(k)
            return None
        if figure.prismatic[i]:
            jt.problem(None, f"'{name}' is prismatic: a rotary servo cannot drive it; mark it virtual = true")
            jt.used.update(jt.keys())
            return None
        ok = True
        bus_by_name = {b.name: (k, b) for k, b in enumerate(buses)}
        bus_name = jt.text("bus", buses[0].name if len(buses) == 1 else None)
        if bus_name is None and "bus" not in jt:
            jt.problem(None, "missing required key 'bus' (the rig has several buses)")
        b_index, bus = bus_by_name.get(bus_name, (None, None)) if bus_name is not None else (None, None)
        if bus_name is not None and bus is None:
            jt.problem("bus", f"no bus '{bus_name}'; buses: {', '.join(bus_by_name)}")
        sid = jt.integer("id")
        if sid is not None and bus is not None and (why := bus.id_problem(sid)):
            jt.problem("id", why)
            sid = None
        model = self._model(jt, "model", None) if "model" in jt else (bus.model if bus else None)
        if model is not None and model.protocol == "pwm" and bus is not None:
            model = pwm_servo(model, *bus.pwm) if bus.pwm is not None else None
        if model is None and "model" not in jt and bus is not None and "model" not in bus.table:
            jt.problem(None, f"missing required key 'model' (or a default 'model' on bus '{bus_name}')")
        shaft, sign = self._mounting(jt, name, axis)
        if "zero_offset_ticks" in jt and "zero_offset_deg" in jt:
            jt.problem("zero_offset_deg", "give zero_offset_ticks or zero_offset_deg, not both")
        off_deg = jt.num("zero_offset_deg", None, -MAX_ANGLE_DEG, MAX_ANGLE_DEG)
        off_ticks = jt.integer("zero_offset_ticks", None, -MAX_OFFSET_TICKS, MAX_OFFSET_TICKS)
        limits = jt.vec("limits_deg", 2, None, -MAX_ANGLE_DEG, MAX_ANGLE_DEG)
        if limits is not None and not limits[0] < limits[1]:
            jt.problem("limits_deg", f"lower limit must be below the upper, got {limits}")
            limits = None
        max_speed = jt.num("max_speed_rad_s", None, lo=0.0, lo_open=True)
        jt.done()
        if bus is None or b_index is None or sid is None or model is None or sign is None or shaft is None:
            return None
        if bus.protocol is not None and model.protocol != bus.protocol:
            msg = f"{model.name} speaks protocol {model.protocol}, but bus '{bus_name}' is {bus.protocol}"
            if "model" in jt:
                jt.problem("model", msg)
            elif bus.name not in self._model_reported:  # the bus's default model: say it once, there
                bus.table.problem("model", msg)
                self._model_reported.add(bus.name)
            ok = False
        key = (b_index, sid)
        if key in used_ids:
            jt.problem("id", f"id {sid} is already used by {used_ids[key]} on bus '{bus_name}'")
            ok = False
        used_ids.setdefault(key, name)
        if max_speed is not None and max_speed > model.max_speed_rad_s * (1 + 1e-9):
            jt.problem("max_speed_rad_s", f"{max_speed:g} rad/s exceeds the {model.name}'s no-load speed "
                                          f"{model.max_speed_rad_s:.2f} rad/s")
            ok = False
        lower, upper = float(figure.lower[i]), float(figure.upper[i])
        if limits is not None:    # within the figure's: the servo's own limits are no wider than the software's
            if not (math.radians(limits[0]) < upper and lower < math.radians(limits[1])):
                jt.problem("limits_deg", f"{limits} deg lie outside the figure's limits "
                                         f"[{math.degrees(lower):g}, {math.degrees(upper):g}] deg")
                return None
            lower, upper = max(lower, math.radians(limits[0])), min(upper, math.radians(limits[1]))
        elif not (math.isfinite(lower) and math.isfinite(upper)):
            jt.problem(None, "the figure gives this joint no finite limits: set limits_deg")
            return None
        if off_deg is not None:
            zero = int(round(math.radians(off_deg) * model.ticks_per_rad))
        else:
            zero = off_ticks or 0
        if not ok:
            return None
        speed = max_speed if max_speed is not None else model.max_speed_rad_s
        given = None if limits is None else (math.radians(limits[0]), math.radians(limits[1]))
        return _Joint(RigJoint(name, i, b_index, sid, model, sign, zero, lower, upper, speed,
                               (float(shaft[0]), float(shaft[1]), float(shaft[2]))), jt, given)

    def _mounting(self, jt: Table, name: str, axis: np.ndarray) -> tuple[np.ndarray | None, int | None]:
        """The joint's `shaft` (unit (3,)) and the sign that follows from it and the joint's `axis`
        (unit (3,), root section axes at the reference pose); a given `sign` must agree. (None, None)
        where a problem was reported."""
        given = jt.integer("sign", None)
        if given not in (1, -1, None):
            jt.problem("sign", f"must be 1 or -1, got {given}")
        jt.used.add("shaft")
        if "shaft" not in jt:
            jt.problem(None, f"missing required key 'shaft': the direction {name}'s servo shaft faces, out of its "
                             f"case through the horn, in body axes with the figure standing (the joint's axis "
                             f"is {named(axis)} there; docs/rigs.md, Mounting)")
            return None, None
        shaft = parse_shaft(jt.data["shaft"])
        if isinstance(shaft, str):
            jt.problem("shaft", shaft)
            return None, None
        sign, off_deg = mounting_sign(shaft, axis)
        if off_deg > MAX_OFF_AXIS_DEG:
            jt.problem("shaft", f"{named(shaft)} is {off_deg:.0f} deg off {name}'s axis {named(axis)} (with the "
                                f"figure standing): a servo turns its joint about its shaft, so it must face "
                                f"within {MAX_OFF_AXIS_DEG:g} deg of {named(axis)} or {named(-axis)}")
            return None, None
        if given in (1, -1) and given != sign:
            jt.problem("sign", f"sign = {given} contradicts shaft = {named(shaft)}: {name}'s axis is "
                               f"{named(axis)} with the figure standing, so this servo turns it "
                               f"{'with' if sign > 0 else 'against'} the joint angle: sign = {sign} (or leave "
                               f"sign out: it follows from shaft)")
            return None, None
        return shaft, sign if given in (1, -1, None) else None

    # -- calibration, ranges, bus specs ----------------------------------------------------------
    def _calibrated(self, joints: list[_Joint], cal: Path, figure: Figure) -> list[_Joint]:
        """The joints with the zero offsets the calibration file `cal` lists."""
        offsets = read_calibration(cal, {j.joint.name: j.joint.model for j in joints}, figure.joint_names)
        return [dataclasses.replace(j, joint=dataclasses.replace(j.joint, zero_offset_ticks=offsets[j.joint.name]),
                                    offset_from=cal.name) if j.joint.name in offsets else j for j in joints]

    def _check_ranges(self, joints: list[_Joint]) -> None:
        for j in joints:
            # the rig's own limits must fit the servo even where the figure's narrow them
            rj = j.joint if j.given_rad is None else dataclasses.replace(j.joint, lower_rad=j.given_rad[0],
                                                                          upper_rad=j.given_rad[1])
            why = range_problem(rj.model, *rj.tick_range())
            if why:
                where = "limits_deg" if j.given_rad else None
                src = "" if j.given_rad else " (the figure's limits)"
                cal = f" with the zero offset from {j.offset_from}" if j.offset_from else ""
                lim = f"[{math.degrees(rj.lower_rad):g}, {math.degrees(rj.upper_rad):g}] deg{src}"
                j.table.problem(where, f"limits {lim}{cal}: {why}")

    def _bus_specs(self, buses: list[_Bus], joints: list[_Joint]) -> list[BusSpec]:
        specs = []
        for b, bus in enumerate(buses):
            mine = sorted((j.joint for j in joints if j.joint.bus == b), key=lambda j: j.id)
            servos = tuple(ServoSpec(j.id, j.model, *j.tick_range(), joint=j.name) for j in mine)
            if bus.watchdog_ms and any(j.model.bus_watchdog is None for j in mine):
                bus.table.problem("watchdog_ms", "these servos have no bus watchdog")
            if bus.protocol is not None and bus.baud:  # on a servo wire: each model must speak its baud
                for why in dict.fromkeys(j.model.baud_problem(bus.baud) for j in mine):
                    if why:
                        bus.table.problem("baud", why)
            specs.append(BusSpec(bus.name, bus.driver or "", bus.port or "", bus.baud or 0, bus.protocol, servos,
                                 bus.return_delay_us or 0, bus.watchdog_ms or 0, bus.latency_timer_ms or 16,
                                 bus.frequency_hz or 50.0, bus.board or "",
                                 fast_sync_read=bus.fast_sync_read is not False))
        return specs

    def _driver_checks(self, buses: list[_Bus], specs: list[BusSpec]) -> None:
        """Each driver's constraints across all the rig's buses it drives (e.g. Feetech byte order)."""
        by_cls: dict[type[Driver], list[int]] = {}
        for i, b in enumerate(buses):
            if b.cls is not None:
                by_cls.setdefault(b.cls, []).append(i)
        for cls, idx in by_cls.items():
            for k, msg in cls.check_buses([specs[i] for i in idx]):
                buses[idx[k]].table.problem("protocol", msg)
            for i in idx:
                for key, msg in cls.check_bus(specs[i]):
                    buses[i].table.problem(key, msg)


def read_calibration(path: Path, driven: dict[str, ServoModel], names: list[str]) -> dict[str, int]:
    """Zero offsets {joint: ticks} from a calibration file, for the `driven` joints {name: servo model}
    of the figure's joints `names`, each within its servo's tick count; ConfigError naming file, line and
    key."""
    name = str(path)
    try:
        text = read_text(path, MAX_CALIBRATION_BYTES)
    except Unreadable as e:
        raise ConfigError([Problem(name, None, "", f"cannot read: {e}")]) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError([Problem(name, e.lineno, "", f"not valid JSON: {e.msg}")]) from None
    except (ValueError, RecursionError) as e:  # a number of over 4300 digits; arrays nested too deeply
        raise ConfigError([Problem(name, None, "", f"not valid JSON: {type(e).__name__}: {e}")]) from None
    lines = text.splitlines()

    def line_of(key: str) -> int | None:
        return next((k + 1 for k, ln in enumerate(lines) if f'"{key}"' in ln), None)

    problems = []
    offsets = data.get("zero_offset_ticks") if isinstance(data, dict) else None
    if not isinstance(offsets, dict):
        raise ConfigError([Problem(name, None, "zero_offset_ticks", "missing, or not an object")])
    out = {}
    for joint, v in offsets.items():
        key = f"zero_offset_ticks.{joint}"
        if joint not in names:
            problems.append(Problem(name, line_of(joint), key, "unknown joint"))
        elif joint not in driven:
            problems.append(Problem(name, line_of(joint), key, "a virtual joint has no servo to calibrate"))
        elif not isinstance(v, int) or isinstance(v, bool):
            problems.append(Problem(name, line_of(joint), key, f"must be an integer, got {v!r}"))
        elif abs(v) >= driven[joint].ticks:
            problems.append(Problem(name, line_of(joint), key, f"{v} ticks is beyond the "
                                    f"{driven[joint].name}'s whole range ({driven[joint].ticks} ticks)"))
        else:
            out[joint] = v
    if problems:
        raise ConfigError(problems)
    return out
