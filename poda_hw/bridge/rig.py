"""Rigs: how a figure's joints map onto servos on serial buses (`configs/rigs/*.toml`, docs/rigs.md).

One figure, many rigs. A rig names its figure, its buses (driver, port, baud, protocol) and, per figure
joint, the servo that drives it: bus, id, model, sign, zero offset, limits and max speed — or
`virtual = true` for a joint no servo drives. Angle ↔ tick conversion, per joint j on servo model m:

    ticks_j = centre_m + zero_offset_ticks_j + sign_j · q_j · ticks_per_rad_m

(4096 ticks per turn centred on 2048 for Dynamixel X and STS; 1024 over 300° centred on 512 for AX-12A
and SCS0009). A calibration file `<rig stem>.calibration.json` beside the rig, written by
`poda calibrate`, overrides the zero offsets it lists. Everything is validated at load and every
problem reported as `file:line: key: message`; nothing is built from a rig that did not validate.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.schema import Source, Table
from ..drivers.base import BusSpec, ServoSpec
from ..drivers.models import MODELS, ServoModel
from ..drivers.registry import load_driver
from ..errors import ConfigError, PodaError, Problem
from ..figure.loader import load_figure, resolve_figure, resolve_shipped, shipped
from ..figure.model import Figure

ON_FAULT = ("torque_off", "hold")
PROTOCOL_ALIASES = {"2": "2.0", "2.0": "2.0", "1": "1.0", "1.0": "1.0", "sts": "sts", "scs": "scs"}
MAX_ID = 252


@dataclass(frozen=True)
class RigJoint:
    """A figure joint driven by a servo. Angles in rad (limits are the joint's, not the servo's)."""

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


def tick_range(model: ServoModel, sign: int, zero_offset_ticks: float, lower_rad: float,
               upper_rad: float) -> tuple[int, int]:
    """(low, high) ticks the joint's limits map to on `model`."""
    a, b = (model.centre_ticks + zero_offset_ticks + sign * q * model.ticks_per_rad for q in (lower_rad, upper_rad))
    return int(np.rint(min(a, b))), int(np.rint(max(a, b)))


def range_problem(model: ServoModel, lo: int, hi: int) -> str | None:
    """Why ticks lo..hi cannot be commanded on `model` (None if they can)."""
    if hi - lo > model.max_tick:
        return (f"span {(hi - lo) / model.ticks_per_rad * 180 / math.pi:.1f} deg exceeds the "
                f"{model.name}'s range of {model.range_deg:g} deg")
    if lo >= 0 and hi <= model.max_tick:
        return None
    if model.wraps:
        return (f"map to ticks {lo}..{hi}, which straddles the encoder wrap at "
                f"{model.max_tick}/0 of the {model.name}; shift the zero offset or re-seat the horn")
    return (f"map to ticks {lo}..{hi}, beyond the {model.name}'s range 0..{model.max_tick} "
            f"({model.range_deg:g} deg)")


class Rig:
    """A validated rig. Per-joint arrays are (n_joints,) in the figure's joint order; per-bus arrays
    are (n_servos_on_bus,) in `buses[b].servos` order."""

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
        # Per bus, in servo order: figure index, sign·ticks_per_rad, zero ticks.
        self._index, self._scale, self._zero = [], [], []
        for b, bus in enumerate(buses):
            js = [next(j for j in joints if j.bus == b and j.id == s.id) for s in bus.servos]
            self._index.append(np.array([j.index for j in js], dtype=np.int64))
            self._scale.append(np.array([j.sign * j.model.ticks_per_rad for j in js]))
            self._zero.append(np.array([j.model.centre_ticks + j.zero_offset_ticks for j in js], float))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def bus_joint_index(self, b: int) -> np.ndarray:
        """(n_servos_on_bus,) figure joint index of each servo on bus b."""
        return self._index[b]

    def to_ticks(self, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """Joint angles q (n_joints,) rad → per bus (n_servos,) int64 goal ticks. No clipping: limits are
        checked by the caller (`out_of_limits`) before anything is sent."""
        q = np.asarray(q, dtype=float)
        return tuple(np.rint(z + s * q[i]).astype(np.int64) for i, s, z in zip(self._index, self._scale, self._zero))

    def to_radians(self, ticks) -> np.ndarray:
        """Per-bus tick arrays (as from `to_ticks` or Driver.read_present) → q (n_joints,) rad; NaN for
        virtual joints."""
        q = np.full(self.n_joints, np.nan)
        for i, s, z, t in zip(self._index, self._scale, self._zero, ticks):
            q[i] = (np.asarray(t, dtype=float) - z) / s
        return q

    def out_of_limits(self, q: np.ndarray) -> np.ndarray:
        """(n_joints,) bool: driven joints whose angle lies outside the rig's limits."""
        q = np.asarray(q, dtype=float)
        return self.driven & ((q < self.lower_rad) | (q > self.upper_rad))

    def calibration_path(self) -> Path:
        return calibration_path(self.path)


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


class _Loader:
    def __init__(self, src: Source, path: Path, calibration: bool):
        self.src, self.path, self.use_calibration = src, path, calibration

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
        cal = calibration_path(self.path)
        loaded_cal = None
        if self.use_calibration and cal.exists():
            offsets = read_calibration(cal, {j["name"] for j in joints}, figure.joint_names)
            for j in joints:
                if j["name"] in offsets:
                    j["zero_offset_ticks"] = offsets[j["name"]]
                    j["offset_from"] = cal.name
            loaded_cal = cal
        self._check_ranges(joints)
        specs = self._bus_specs(buses, joints)
        self._driver_checks(buses, specs)
        src.raise_if_any()
        rig_joints = [RigJoint(j["name"], j["index"], j["bus"], j["id"], j["model"], j["sign"],
                               int(j["zero_offset_ticks"]), j["lower"], j["upper"], j["max_speed"])
                      for j in joints]
        return Rig(self.path, figure, tuple(specs), rig_joints, on_fault, loaded_cal)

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
    def _buses(self, root: Table) -> list[dict]:
        t = root.table("buses")
        if t is None:
            return []
        out = []
        if not t.keys():
            t.problem(None, "a rig needs at least one bus")
        for name in t.keys():
            bt = t.table(name)
            if bt is None:
                continue
            b = {"name": name, "table": bt, "ok": True}
            driver = bt.text("driver")
            b["cls"] = None
            if driver is not None:
                try:
                    b["cls"] = load_driver(driver)
                except PodaError as e:
                    bt.problem("driver", str(e))
            b["driver"] = driver
            b["port"] = bt.text("port")
            b["baud"] = bt.integer("baud", 1_000_000, lo=1)
            proto = bt.text("protocol", None)
            if proto is not None and proto not in PROTOCOL_ALIASES:
                bt.problem("protocol", f"must be one of 2.0, 1.0, sts, scs; got '{proto}'")
                proto = None
            b["protocol"] = PROTOCOL_ALIASES.get(proto) if proto else None
            cls = b["cls"]
            if cls is not None:
                if cls.protocols is not None and b["protocol"] is None and "protocol" not in bt:
                    bt.problem(None, f"missing required key 'protocol' (driver {driver} speaks "
                                     f"{', '.join(cls.protocols)})")
                elif cls.protocols is not None and b["protocol"] not in cls.protocols and b["protocol"]:
                    bt.problem("protocol", f"driver {driver} speaks {', '.join(cls.protocols)}, "
                                           f"not {b['protocol']}")
                    b["protocol"] = None  # reported: no model checks against it
                if cls.bauds is not None and b["baud"] is not None and b["baud"] not in cls.bauds:
                    bt.problem("baud", f"{b['baud']} is not a baud rate driver {driver} supports "
                                       f"({', '.join(str(x) for x in cls.bauds)})")
            b["model"] = self._model(bt, "model", None)
            b["return_delay_us"] = bt.integer("return_delay_us", 0, lo=0, hi=508)
            b["watchdog_ms"] = bt.integer("watchdog_ms", 0, lo=0, hi=2540)
            b["latency_timer_ms"] = bt.integer("latency_timer_ms", 16, lo=1, hi=255)
            bt.done()
            out.append(b)
        t.done()
        return out

    def _model(self, t: Table, key: str, default) -> ServoModel | None:
        name = t.text(key, default)
        if name is None:
            return None
        if name not in MODELS:
            t.problem(key, f"unknown servo model '{name}'; known: {', '.join(MODELS)}")
            return None
        return MODELS[name]

    # -- joints --------------------------------------------------------------------------------
    def _joints(self, root: Table, figure: Figure, buses: list[dict]) -> list[dict]:
        names = figure.joint_names
        index = {n: i for i, n in enumerate(names)}
        chains = {n.split(".", 1)[0] for n in names}
        bus_by_name = {b["name"]: (i, b) for i, b in enumerate(buses)}
        t = root.table("joints")
        if t is None:
            return []
        seen, out, used_ids = set(), [], {}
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
                j = self._joint(jt, name, index[name], figure, buses, bus_by_name, used_ids)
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

    def _joint(self, jt: Table, name: str, i: int, figure: Figure, buses, bus_by_name, used_ids) -> dict | None:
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
        bus_name = jt.text("bus", buses[0]["name"] if len(buses) == 1 else None)
        if bus_name is None and "bus" not in jt:
            jt.problem(None, "missing required key 'bus' (the rig has several buses)")
        b_index, bus = bus_by_name.get(bus_name, (None, None))
        if bus_name is not None and bus is None:
            jt.problem("bus", f"no bus '{bus_name}'; buses: {', '.join(bus_by_name)}")
        sid = jt.integer("id", lo=0, hi=MAX_ID)
        model = self._model(jt, "model", None) if "model" in jt else (bus["model"] if bus else None)
        if model is None and "model" not in jt and bus is not None and bus["table"] is not None and \
                "model" not in bus["table"]:
            jt.problem(None, f"missing required key 'model' (or a default 'model' on bus '{bus_name}')")
        sign = jt.integer("sign", 1)
        if sign not in (1, -1, None):
            jt.problem("sign", f"must be 1 or -1, got {sign}")
            sign = None
        if "zero_offset_ticks" in jt and "zero_offset_deg" in jt:
            jt.problem("zero_offset_deg", "give zero_offset_ticks or zero_offset_deg, not both")
        off_deg = jt.num("zero_offset_deg", None)
        off_ticks = jt.integer("zero_offset_ticks", None)
        limits = jt.vec("limits_deg", 2, None)
        if limits is not None and not limits[0] < limits[1]:
            jt.problem("limits_deg", f"lower limit must be below the upper, got {limits}")
            limits = None
        max_speed = jt.num("max_speed_rad_s", None, lo=0.0, lo_open=True)
        jt.done()
        if None in (bus, sid, model, sign):
            return None
        if bus["protocol"] is not None and model.protocol != bus["protocol"]:
            msg = f"{model.name} speaks protocol {model.protocol}, but bus '{bus_name}' is {bus['protocol']}"
            if "model" in jt:
                jt.problem("model", msg)
            elif not bus.get("model_reported"):  # the bus's default model: say it once, there
                bus["table"].problem("model", msg)
                bus["model_reported"] = True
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
        if limits is None:
            lower, upper = float(figure.lower[i]), float(figure.upper[i])
            if not (math.isfinite(lower) and math.isfinite(upper)):
                jt.problem(None, "the figure gives this joint no finite limits: set limits_deg")
                return None
        else:
            lower, upper = math.radians(limits[0]), math.radians(limits[1])
        if off_deg is not None:
            zero = int(round(math.radians(off_deg) * model.ticks_per_rad))
        else:
            zero = off_ticks or 0
        if not ok:
            return None
        return {"name": name, "index": i, "bus": b_index, "id": sid, "model": model, "sign": sign,
                "zero_offset_ticks": zero, "lower": lower, "upper": upper, "table": jt,
                "limits_given": limits is not None, "offset_from": None,
                "max_speed": max_speed if max_speed is not None else model.max_speed_rad_s}

    def _check_ranges(self, joints: list[dict]) -> None:
        for j in joints:
            lo, hi = tick_range(j["model"], j["sign"], j["zero_offset_ticks"], j["lower"], j["upper"])
            why = range_problem(j["model"], lo, hi)
            if why:
                where = "limits_deg" if j["limits_given"] else None
                src = "" if j["limits_given"] else " (the figure's limits)"
                cal = f" with the zero offset from {j['offset_from']}" if j["offset_from"] else ""
                lim = f"[{math.degrees(j['lower']):g}, {math.degrees(j['upper']):g}] deg{src}"
                j["table"].problem(where, f"limits {lim}{cal}: {why}")
            j["ticks"] = (lo, hi)

    def _bus_specs(self, buses: list[dict], joints: list[dict]) -> list[BusSpec]:
        specs = []
        for b, bus in enumerate(buses):
            mine = sorted((j for j in joints if j["bus"] == b), key=lambda j: j["id"])
            servos = tuple(ServoSpec(j["id"], j["model"], *j["ticks"], joint=j["name"]) for j in mine)
            if bus["watchdog_ms"] and any(j["model"].bus_watchdog is None for j in mine):
                bus["table"].problem("watchdog_ms", "these servos have no bus watchdog")
            specs.append(BusSpec(bus["name"], bus["driver"] or "", bus["port"] or "", bus["baud"] or 0,
                                 bus["protocol"], servos, bus["return_delay_us"] or 0, bus["watchdog_ms"] or 0,
                                 bus["latency_timer_ms"] or 16))
        return specs

    def _driver_checks(self, buses: list[dict], specs: list[BusSpec]) -> None:
        """Each driver's constraints across all the rig's buses it drives (e.g. Feetech byte order)."""
        by_cls: dict[type, list[int]] = {}
        for i, b in enumerate(buses):
            if b["cls"] is not None:
                by_cls.setdefault(b["cls"], []).append(i)
        for cls, idx in by_cls.items():
            for k, msg in cls.check_buses([specs[i] for i in idx]):
                buses[idx[k]]["table"].problem("protocol", msg)


def read_calibration(path: Path, driven: set[str], names: list[str]) -> dict[str, int]:
    """Zero offsets {joint: ticks} from a calibration file; ConfigError naming file, line and key."""
    text = path.read_text(encoding="utf-8")
    name = str(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError([Problem(name, e.lineno, "", f"not valid JSON: {e.msg}")]) from None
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
        else:
            out[joint] = v
    if problems:
        raise ConfigError(problems)
    return out
