"""Loading a figure from TOML (`configs/figures/*.toml`; every key documented in docs/config.md).

Config units are in the key names (`_m`, `_deg`, `_kg`); degrees convert to radians here, once.
Every problem found is reported — file, line and key path — and nothing is built from a file that
did not validate.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..config import bounds
from ..config.schema import Source, Table
from ..errors import PodaError
from ..figure.model import Dynamics
from ..limb.ik import solve_ik
from ..limb.kinematics import Chain, pose
from ..locomotion.step import KeyPosition
from .model import ActuatorSpec, Figure, Locomotion, Posture, Section, SwaySpec

#: the body sway's gain at most (poda_hw.locomotion.sway: 1 puts the zero-moment point on the support centroid)
MAX_SWAY_GAIN = 2.0

#: the residual (m) above which a reference leg position counts as out of reach
REFERENCE_TOL_M = 1e-4
#: (lo, hi) of a length (m) and an angle (deg) key
_LENGTH = (-bounds.MAX_LENGTH_M, bounds.MAX_LENGTH_M)
_ANGLE = (-bounds.MAX_ANGLE_DEG, bounds.MAX_ANGLE_DEG)
#: the sagittal mirror y → −y
_S = np.diag([1.0, -1.0, 1.0, 1.0])


def shipped(kind: str) -> list[Path]:
    """Paths of the shipped configs of a kind ("figures", "rigs", "paths") in configs/."""
    return sorted((Path(str(resources.files("poda_hw.configs"))) / kind).glob("*.toml"))


def resolve_shipped(arg: str | Path, kind: str) -> Path:
    """A path as given if it exists, else a shipped config of that kind by name (`servo_quadruped`);
    a name that matches nothing comes back as given (the loader reports "no such file")."""
    p = Path(arg)
    if exists(p):
        return p
    return next((f for f in shipped(kind) if f.stem == str(arg) or f.name == str(arg)), p)


def exists(path: str | Path) -> bool:
    """Whether `path` names something; False (not an exception) for a name too long or with a NUL."""
    try:
        os.stat(path)
    except (OSError, ValueError):
        return False
    return True


def shipped_figures() -> list[Path]:
    """Paths of the figures shipped in configs/figures/."""
    return shipped("figures")


def resolve_figure(arg: str | Path) -> Path:
    """A path as given if it exists, else a shipped figure by name (`servo_quadruped`)."""
    return resolve_shipped(arg, "figures")


def load_figure(path: str | Path) -> Figure:
    """Load and validate a figure file (or a shipped figure's name); raises ConfigError."""
    src = Source.load(resolve_figure(path))
    return figure_from_source(src)


def figure_from_source(src: Source) -> Figure:
    """The figure of a parsed file: its validated parts, the standing pose solved, then its gaits; raises
    ConfigError listing every problem of the stage that found one."""
    parts = src.valid(_read(src))
    for s in parts.sections:
        s.carried_by = parts.carried_by.get(s.name)
    figure = Figure(name=parts.name, sections=parts.sections, chains=[c for c, _ in parts.chains],
                    source=src.name, text=src.text, description=parts.description,
                    clearance_m=parts.clearance_m)
    figure.reference_q = _reference_pose(src, figure, dict((c.name, path) for c, path in parts.chains))
    src.raise_if_any()
    figure.locomotion = parts.locomotion
    figure.dynamics = parts.dynamics
    figure.gaits, figure.gait_walks = _gaits(parts.gaits, figure)
    figure.postures = _postures(parts.postures, figure)
    figure.actuators = _actuators(parts.actuators, figure)
    figure.sway = _sway(parts.sway, figure)
    src.raise_if_any()
    return figure


@dataclass(frozen=True)
class _Parts:
    """A figure file's parts, each validated, before the standing pose is solved: the sections, the
    chains with their key paths, which chain carries each carried section, and the tables read later."""

    name: str
    description: str
    clearance_m: float
    sections: list[Section]
    chains: list[tuple[Chain, tuple]]
    carried_by: dict[str, str]
    locomotion: Locomotion
    dynamics: Dynamics
    gaits: Table
    postures: Table
    actuators: Table
    sway: Table


def _read(src: Source) -> _Parts | None:
    """Every part of the file, every problem reported; None when a part did not validate."""
    root = src.root()
    head = root.table("figure")
    name = head.text("name") if head else None
    description = head.text("description", "") if head else ""
    clearance = (head.num("clearance_m", Figure.clearance_m, lo=0.0, hi=bounds.MAX_LENGTH_M) if head
                 else Figure.clearance_m)
    if head:
        head.done()

    names, sections = _sections(root)
    section_names = [n for n in names if n is not None]
    specs, all_placed = _chains(root, section_names)
    # whole-figure checks run only on a complete model, so that one mistake is reported once
    complete = all_placed and len(section_names) == len(names)

    locomotion = _locomotion(root.table("locomotion", {}))
    dynamics = _dynamics(root.table("dynamics", {}))
    gait_tables = root.table("gaits", {})
    posture_tables = root.table("postures", {})
    actuator_table = root.table("actuators", {})
    sway_table = root.table("sway", {})
    root.done()
    carried_by = _connectivity(src, section_names, specs) if complete else {}
    if complete and not any(s.leg for s in specs):
        src.problem(("chain",), "the figure has no leg (a chain with kind = \"leg\")")
    chains = [(c, s.path) for s in specs if (c := s.build()) is not None]
    if (name is None or description is None or clearance is None or locomotion is None or dynamics is None
            or gait_tables is None or posture_tables is None or actuator_table is None or sway_table is None
            or not complete or len(sections) != len(names) or len(chains) != len(specs)):
        return None
    return _Parts(name, description, clearance, sections, chains, carried_by, locomotion, dynamics, gait_tables,
                  posture_tables, actuator_table, sway_table)


# -- sections -----------------------------------------------------------------------------------
def _sections(root: Table) -> tuple[list[str | None], list[Section]]:
    """Each [[section]]'s name (None where it did not validate), and the sections that validated."""
    names: list[str | None] = []
    out: list[Section] = []
    seen: set[str | None] = set()
    tables = root.tables("section", [])
    if not tables:
        root.problem("section", "at least one [[section]] (the body) is required")
    for t in tables:
        name = t.text("name")
        mass = t.num("mass_kg", lo=0.0, lo_open=True, hi=bounds.MAX_MASS_KG)
        size = t.vec("size_m", 3, [0.1, 0.1, 0.05], hi=bounds.MAX_LENGTH_M)
        size_ok = size is not None and min(size) > 0
        if size is not None and not size_ok:
            t.problem("size_m", f"every size must be > 0, got {size}")
        t.done()
        if name is not None and name in seen:
            t.problem("name", f"duplicate section name '{name}'")
        seen.add(name)
        names.append(name)
        if name is not None and mass is not None and size is not None and size_ok:
            out.append(Section(name=name, mass_kg=mass, size_m=np.array(size)))
    return names, out


# -- chains -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Joints:
    """A chain's joints as validated: `dh` (n, 4) rows (a m, α rad, d m, θ rad), `kinds` one letter
    per joint, `names` (n,), and (n,) `lower`, `upper`, `center` (rad or m), `gain`, `mass_kg`."""

    dh: np.ndarray
    kinds: str
    names: list[str]
    lower: np.ndarray
    upper: np.ndarray
    center: np.ndarray
    gain: np.ndarray
    mass_kg: np.ndarray

    def mirrored(self) -> _Joints:
        """The sagittal mirror image: S·A(θ, d, a, α)·S = A(−θ, d, a, −α), rotary variables change sign."""
        rot = np.array([k != "P" for k in self.kinds], dtype=bool)
        dh, lower, upper, center = self.dh.copy(), self.lower.copy(), self.upper.copy(), self.center.copy()
        dh[:, 1] *= -1.0
        dh[:, 3] *= -1.0
        lower[rot], upper[rot], center[rot] = -self.upper[rot], -self.lower[rot], -self.center[rot]
        return _Joints(dh, self.kinds, self.names, lower, upper, center, self.gain, self.mass_kg)


@dataclass(frozen=True)
class _ChainSpec:
    """A [[chain]] whose joints and place in the figure validated. `parent`, `foot_radius_m` and the
    step keys may still have failed (each reported): None / `steps_ok` False, and no chain is built;
    a copy (`like`, `mirror`) starts from the spec as read. `base`, `child_in_end` (4, 4);
    `reference_in_parent` (3,) for a leg."""

    name: str
    path: tuple
    leg: bool
    parent: str | None
    child: str | None
    base: np.ndarray
    child_in_end: np.ndarray
    joints: _Joints
    reference_in_parent: np.ndarray | None
    foot_radius_m: float | None
    link_radius_m: float | None
    sole_m: np.ndarray | None
    step_keys: list[KeyPosition] | None
    steps_ok: bool

    def build(self) -> Chain | None:
        """The chain, when every key validated."""
        if self.parent is None or self.foot_radius_m is None or not self.steps_ok:
            return None
        j = self.joints
        chain = Chain(j.dh, j.kinds, self.base, name=self.name, joint_names=j.names, lower=j.lower,
                      upper=j.upper, center=j.center, gain=j.gain, parent=self.parent, child=self.child,
                      reference_in_parent=self.reference_in_parent, child_in_end=self.child_in_end)
        chain.link_mass_kg = np.array(j.mass_kg, dtype=float)
        chain.foot_radius_m = self.foot_radius_m
        chain.link_radius_m = self.link_radius_m
        chain.sole_m = self.sole_m
        chain.step_keys = self.step_keys
        return chain


def _chains(root: Table, section_names: list[str]) -> tuple[list[_ChainSpec], bool]:
    """The chains whose joints and place validated, and whether every [[chain]]'s did."""
    out: list[_ChainSpec] = []
    all_placed = True
    by_name: dict[str | None, _ChainSpec | None] = {}
    for t in root.tables("chain"):
        name = t.text("name")
        if name is not None and name in by_name:
            t.problem("name", f"duplicate chain name '{name}'")
        like = t.text("like", None)
        mirror = t.text("mirror", None)
        if like and mirror:
            t.problem("mirror", "give either 'like' or 'mirror', not both")
        proto = like or mirror
        spec: _ChainSpec | None
        if proto is not None and proto not in by_name:
            t.problem("mirror" if mirror else "like", f"no earlier chain named '{proto}' to copy")
            spec = None
        elif proto is not None and by_name[proto] is None:
            spec = None   # the prototype's own problems are reported where it is defined
        else:
            spec = _chain(t, name, section_names, by_name[proto] if proto is not None else None,
                          mirrored=bool(mirror))
        by_name[name] = spec
        if spec is not None:
            out.append(spec)
        else:
            all_placed = False
    return out, all_placed


def _chain(t: Table, name: str | None, section_names: list[str], proto: _ChainSpec | None,
           mirrored: bool) -> _ChainSpec | None:
    kind = t.text("kind", proto and ("leg" if proto.leg else "chain") or "chain", choices=("leg", "chain"))
    parent = t.text("parent", proto.parent if proto is not None
                    else section_names[0] if section_names else "body")
    ok_place = kind is not None
    if parent is not None and section_names and parent not in section_names:
        t.problem("parent", f"no section named '{parent}' (sections: {', '.join(section_names)})")
        ok_place = False
    child = t.text("child", None)
    if child is not None and section_names and child not in section_names:
        t.problem("child", f"no section named '{child}' (sections: {', '.join(section_names)})")
        ok_place = False
    if child is not None and kind == "leg":
        t.problem("child", "a leg cannot carry a section; use kind = \"chain\" for a connector")
    child_in_end = pose(t.vec("child_xyz_m", 3, [0.0, 0.0, 0.0], *_LENGTH) or [0.0] * 3,
                        np.radians(t.vec("child_rpy_deg", 3, [0.0, 0.0, 0.0], *_ANGLE) or [0.0] * 3))
    # a copy starts from the prototype's mount (mirrored for a mirror); hip keys it gives replace the
    # position or the rotation, as written
    base = np.eye(4) if proto is None else (_S @ proto.base @ _S if mirrored else proto.base.copy())
    xyz = t.vec("hip_xyz_m", 3, None, *_LENGTH)
    rpy = t.vec("hip_rpy_deg", 3, None, *_ANGLE)
    if xyz is not None:
        base[:3, 3] = xyz
    if rpy is not None:
        base[:3, :3] = pose((0.0, 0.0, 0.0), np.radians(rpy))[:3, :3]

    joints: _Joints | None
    if proto is not None and "joints" not in t:
        joints = proto.joints.mirrored() if mirrored else proto.joints
    else:
        joints = _joints(t)
    t.used.add("joints")

    ref = None
    if kind == "leg":
        default_ref = None
        if proto is not None and proto.reference_in_parent is not None:
            r = proto.reference_in_parent - proto.base[:3, 3]
            default_ref = list(r * [1.0, -1.0, 1.0] if mirrored else r)
        if default_ref is None and "reference_from_hip_m" not in t:
            t.problem(None, "missing required key 'reference_from_hip_m' (a leg's mid-stance foot position)")
        given = t.vec("reference_from_hip_m", 3, default_ref, *_LENGTH)
        ref = None if given is None else base[:3, 3] + np.array(given)
    elif kind is not None and "reference_from_hip_m" in t:
        t.problem("reference_from_hip_m", "only a leg (kind = \"leg\") has a reference position")
        ok_place = False
    t.used.add("reference_from_hip_m")
    foot_radius = t.num("foot_radius_m", proto.foot_radius_m if proto is not None else 0.01, lo=0.0,
                        hi=bounds.MAX_LENGTH_M)
    link_radius = t.num("link_radius_m", proto.link_radius_m if proto is not None else None, lo=0.0,
                        hi=bounds.MAX_LENGTH_M)
    sole = _sole(t, kind, proto, foot_radius)
    step_keys, steps_ok = _step_keys(t, joints, proto.step_keys if proto is not None else None, mirrored)
    t.done()
    if joints is None or not ok_place or name is None or kind is None:
        return None
    if kind == "leg" and ref is None:
        return None
    return _ChainSpec(name, t.path, kind == "leg", parent, child, base, child_in_end, joints, ref,
                      foot_radius, link_radius, sole, step_keys, steps_ok)


def _sole(t: Table, kind: str | None, proto: _ChainSpec | None, foot_radius_m: float | None) -> np.ndarray | None:
    """A leg's flat sole `sole_m = [length, width]` (m, each > 0; a copy: the prototype's), None for a
    point foot. The sole is level and its length along the section's x at the standing pose, its
    bottom `foot_radius_m` below the foot's end point (poda_hw.limb.sole, sim/mjcf.py)."""
    inherited = None if proto is None or proto.sole_m is None else proto.sole_m.tolist()
    if kind != "leg":
        if "sole_m" in t:
            t.problem("sole_m", "only a leg (kind = \"leg\") has a sole")
        t.used.add("sole_m")
        return None
    given = t.vec("sole_m", 2, inherited, 1e-3, bounds.MAX_LENGTH_M)
    if given is not None and foot_radius_m == 0.0:
        t.problem("sole_m", "a sole needs foot_radius_m > 0 (the end point's height above the sole's bottom)")
        return None
    return None if given is None else np.array(given, dtype=float)


def _step_keys(t: Table, joints: _Joints | None, inherited: list[KeyPosition] | None,
               mirrored: bool) -> tuple[list[KeyPosition] | None, bool]:
    """Key leg positions of the chain's step (`step = [{foot_m = [...], ...}, ...]`), None for the
    default step, and whether they validated. Copied chains inherit them (mirrored in y)."""
    kinds = joints.kinds if joints is not None else ""
    if "step" not in t:
        t.used.add("step")
        if inherited is None or not mirrored:
            return inherited, True
        flip = np.where(np.array([k == "R" for k in kinds]), -1.0, 1.0)
        return [KeyPosition(k.foot_m * [1.0, -1.0, 1.0], None if k.centers is None else k.centers * flip,
                            k.gains) for k in inherited], True
    keys = []
    tables = t.tables("step")
    if len(tables) < 2:
        t.problem("step", f"a step needs at least 2 key positions, got {len(tables)}")
    for k in tables:
        foot = k.vec("foot_m", 3, lo=-bounds.MAX_LENGTH_M, hi=bounds.MAX_LENGTH_M)
        centers = k.vec("centers", len(kinds), None, *_ANGLE)
        gains = k.vec("gains", len(kinds), None)
        k.done()
        centers_q = None if centers is None else np.array(
            [np.radians(c) if kind == "R" else c for c, kind in zip(centers, kinds)])
        if gains is not None and not all(0.0 <= g <= 1.0 for g in gains):
            k.problem("gains", f"every gain must be in [0, 1], got {gains}")
            gains = None
        if foot is not None:
            keys.append(KeyPosition(np.array(foot), centers_q, None if gains is None else np.array(gains)))
    if len(keys) == len(tables) and len(keys) >= 2:
        return keys, True
    return None, False


def _joints(t: Table) -> _Joints | None:
    """The chain's [[joints]], None unless every one validated."""
    rows: list[list[float]] = []
    kinds = ""
    names: list[str] = []
    lower: list[float] = []
    upper: list[float] = []
    center: list[float] = []
    gain: list[float] = []
    masses: list[float] = []
    joints = t.tables("joints")
    if not joints and "joints" in t:
        t.problem("joints", "a chain needs at least one joint")
    ok = bool(joints)
    for j in joints:
        jname = j.text("name")
        jtype = j.text("type", "R", choices=("R", "P"))
        a = j.num("a_m", 0.0, *_LENGTH)
        alpha = j.num("alpha_deg", 0.0, *_ANGLE)
        d = j.num("d_m", 0.0, *_LENGTH)
        theta = j.num("theta_deg", 0.0, *_ANGLE)
        unit, conv = ("deg", np.radians) if jtype != "P" else ("m", _metres)
        other = "m" if unit == "deg" else "deg"
        for k in (f"limits_{other}", f"center_{other}"):
            if k in j:
                j.used.add(k)
                j.problem(k, f"a {'rotary' if unit == 'deg' else 'prismatic'} joint takes "
                             f"'{k[:-len(other)] + unit}' ({unit}), not '{k}'")
                ok = False
        if unit == "m" and "limits_m" not in j:
            j.problem(None, "missing required key 'limits_m' (a prismatic joint's travel, m)")
        bound = _ANGLE if unit == "deg" else _LENGTH
        lim = j.vec(f"limits_{unit}", 2, [-180.0, 180.0] if unit == "deg" else None, *bound)
        c = j.num(f"center_{unit}", None, *bound)
        g = j.num("gain", 0.0, lo=0.0, hi=1.0)
        mass = j.num("mass_kg", 0.0, lo=0.0, hi=bounds.MAX_MASS_KG)
        j.done()
        if lim is not None and lim[0] >= lim[1]:
            j.problem(f"limits_{unit}", f"min must be below max, got [{lim[0]}, {lim[1]}]")
            lim = None
        if c is None and lim is not None:
            c = 0.0 if lim[0] <= 0.0 <= lim[1] else 0.5 * (lim[0] + lim[1])
        elif c is not None and lim is not None and not lim[0] <= c <= lim[1]:
            j.problem(f"center_{unit}", f"centre {c} lies outside the limits [{lim[0]}, {lim[1]}]")
            ok = False
        if jname in names:
            j.problem("name", f"duplicate joint name '{jname}' in this chain")
            ok = False
        if (jname is None or jtype is None or a is None or alpha is None or d is None or theta is None
                or lim is None or c is None or g is None or mass is None):
            ok = False
            continue
        rows.append([a, np.radians(alpha), d, np.radians(theta)])
        kinds += jtype
        names.append(jname)
        lower.append(conv(lim[0]))
        upper.append(conv(lim[1]))
        center.append(conv(c))
        gain.append(g)
        masses.append(mass)
    if not ok:
        return None
    return _Joints(np.array(rows).reshape(-1, 4), kinds, names, np.array(lower), np.array(upper),
                   np.array(center), np.array(gain), np.array(masses, dtype=float))


def _metres(v: float) -> float:
    """A prismatic joint's values stay in metres."""
    return v


# -- locomotion defaults and custom gaits -------------------------------------------------------
def _locomotion(t: Table | None) -> Locomotion | None:
    """`[locomotion]`: the walk a figure does when the command line does not say otherwise."""
    if t is None:
        return None
    d = Locomotion()
    gait = t.text("gait", d.gait)
    path = t.text("path", d.path)
    speed = t.num("speed_mps", d.speed_mps, lo=0.0, hi=bounds.MAX_SPEED_MPS)
    period = t.num("period_s", d.period_s, lo=bounds.MIN_PERIOD_S, hi=bounds.MAX_DURATION_S)
    stroke = t.num("stroke_m", d.stroke_m, lo=0.0, lo_open=True, hi=bounds.MAX_LENGTH_M)
    height = t.num("step_height_m", d.step_height_m, lo=0.0, hi=bounds.MAX_LENGTH_M)
    foot_speed = t.num("max_foot_speed_mps", d.max_foot_speed_mps, lo=0.0, lo_open=True, hi=bounds.MAX_SPEED_MPS)
    if speed is not None and period is not None:
        t.problem("period_s", "give speed_mps or period_s, not both (the stroke and duty fix the other)")
    t.done()
    if gait is None or path is None:
        return None
    return Locomotion(gait=gait, path=path, speed_mps=speed, period_s=period, stroke_m=stroke,
                      step_height_m=height, max_foot_speed_mps=foot_speed)


def _dynamics(t: Table | None) -> Dynamics | None:
    """`[dynamics]`: mass, gravity and leg forces of PODA's dynamics (poda_hw.locomotion.dynamics)."""
    if t is None:
        return None
    d = Dynamics()
    gravity = t.num("gravity_mps2", d.gravity_mps2, lo=0.0, lo_open=True, hi=bounds.MAX_GRAVITY_MPS2)
    mass = t.num("mass_kg", d.mass_kg, lo=0.0, lo_open=True, hi=bounds.MAX_MASS_KG)
    vertical = t.num("vertical_force_n", d.vertical_force_n, lo=0.0, lo_open=True, hi=bounds.MAX_FORCE_N)
    max_force = t.num("max_force_n", d.max_force_n, lo=0.0, lo_open=True, hi=bounds.MAX_FORCE_N)
    of_weight = t.num("max_force_of_weight", d.max_force_of_weight, lo=0.0, lo_open=True, hi=100.0)
    surge = t.num("surge_fraction", d.surge_fraction, lo=0.0, hi=1.0)
    path_gain = t.num("path_gain_per_s", d.path_gain_per_s, lo=0.0, hi=100.0)
    t.done()
    if gravity is None or of_weight is None or surge is None or path_gain is None:
        return None
    return Dynamics(gravity_mps2=gravity, mass_kg=mass, vertical_force_n=vertical, max_force_n=max_force,
                    max_force_of_weight=of_weight, surge_fraction=surge, path_gain_per_s=path_gain)


def _gaits(t: Table, figure: Figure) -> tuple[dict, dict]:
    """`[gaits.NAME]` tables: custom gaits (poda_hw.locomotion.gait.gait_from_table) and the walk
    settings each sets ({name: GaitWalk}, poda_hw.locomotion.gaitwalk)."""
    from ..locomotion.gait import gait_from_table
    from ..locomotion.gaitwalk import walk_from_table
    out, walks = {}, {}
    for name in t.keys():
        sub = t.table(name)
        if sub is None:
            continue
        walk = walk_from_table(sub)
        g = gait_from_table(sub, figure.leg_names, figure.hips_in_body(), name=name)
        if g is not None:
            out[name], walks[name] = g, walk
    t.done()
    return out, walks


def _sway(t: Table, figure: Figure) -> SwaySpec:
    """`[sway]`: the body sway's gain (poda_hw.locomotion.sway), `gain` for every gait and `[sway.gaits]`
    {gait name: gain} for some (the figure's [gaits.NAME] or the library's names)."""
    from ..locomotion.gait import NAMES
    gain = t.num("gain", 0.0, lo=0.0, hi=MAX_SWAY_GAIN)
    out: dict[str, float] = {}
    gaits = t.table("gaits", {})
    if gaits is not None:
        for name in gaits.keys():
            if name not in figure.gaits and name not in NAMES:
                gaits.used.add(name)
                gaits.problem(name, f"no gait '{name}' (the figure's [gaits.NAME] or one of {', '.join(NAMES)})")
                continue
            g = gaits.num(name, None, lo=0.0, hi=MAX_SWAY_GAIN)
            if g is not None:
                out[name] = g
        gaits.done()
    t.done()
    return SwaySpec(gain if gain is not None else 0.0, out)


def _actuator_keys(t: Table, servo: list[str], stall: np.ndarray, speed: np.ndarray, at) -> None:
    """One `[actuators]` entry (the table itself, or one of its `joints` patterns) applied to the joint
    indices `at`: a servo profile's name, or a stall torque and a no-load speed."""
    name = t.text("servo", None)
    torque = t.num("stall_torque_nm", None, lo=0.0, lo_open=True, hi=bounds.MAX_FORCE_N)
    speed_rad_s = t.num("no_load_speed_rad_s", None, lo=0.0, lo_open=True, hi=1000.0)
    if name is not None and (torque is not None or speed_rad_s is not None):
        t.problem("servo", "give a servo profile or stall_torque_nm and no_load_speed_rad_s, not both")
    elif (torque is None) != (speed_rad_s is None) and "servo" not in t:
        t.problem("stall_torque_nm" if torque is None else "no_load_speed_rad_s",
                  "give stall_torque_nm and no_load_speed_rad_s together")
    elif name is not None:
        for j in at:
            servo[j], stall[j], speed[j] = name, np.nan, np.nan
    elif torque is not None and speed_rad_s is not None:
        for j in at:
            servo[j], stall[j], speed[j] = "", torque, speed_rad_s


def _actuators(t: Table, figure: Figure) -> ActuatorSpec:
    """`[actuators]`: the figure's own actuators for physics (docs/mujoco.md "Actuators"): `servo` or
    `stall_torque_nm` + `no_load_speed_rad_s` for every joint, `[actuators.joints]` patterns of joint
    names (fnmatch, later ones win) for some, `margin` for the derived ones."""
    from fnmatch import fnmatchcase
    n = figure.n_joints
    d = ActuatorSpec.none(n)
    margin = t.num("margin", d.margin, lo=1.0, hi=100.0)
    servo, stall, speed = list(d.servo), d.stall_torque_nm.copy(), d.no_load_speed_rad_s.copy()
    _actuator_keys(t, servo, stall, speed, range(n))
    joints = t.table("joints", {})
    if joints is not None:
        for pattern in joints.keys():
            sub = joints.table(pattern)
            at = [j for j, jn in enumerate(figure.joint_names) if fnmatchcase(jn, pattern)]
            if sub is None:
                continue
            if not at:
                joints.problem(pattern, f"matches no joint (joints are named chain.joint, e.g. "
                                        f"'{figure.joint_names[0]}')")
            _actuator_keys(sub, servo, stall, speed, at)
            sub.done()
        joints.done()
    t.done()
    return ActuatorSpec(tuple(servo), stall, speed, d.margin if margin is None else margin)


def _postures(t: Table, figure: Figure) -> dict[str, Posture]:
    """`[postures.NAME]` tables: named poses (poda_hw.locomotion.posture), each checked from the
    standing pose: its joints known and within their limits, the move there reachable with the
    planted feet, no foot under the ground."""
    from ..locomotion.posture import LOAD_SAMPLES, Pose, Poser, loaded_backend
    out = {}
    joint_index = {n: j for j, n in enumerate(figure.joint_names)}
    leg_of = {j: i for i, c in enumerate(figure.legs) for j in range(figure.n_joints)
              if figure.slices[c.name].start <= j < figure.slices[c.name].stop}
    poser = None
    for name in t.keys():
        sub = t.table(name)
        if sub is None:
            continue
        height_m = sub.num("height_m", None, lo=-bounds.MAX_LENGTH_M, hi=bounds.MAX_LENGTH_M)
        rel = sub.num("height", None, lo=0.0, lo_open=True, hi=2.0)
        pitch = sub.num("pitch_deg", 0.0, lo=-90.0, hi=90.0)
        roll = sub.num("roll_deg", 0.0, lo=-90.0, hi=90.0)
        seconds = sub.num("seconds", None, lo=0.0, lo_open=True, hi=bounds.MAX_DURATION_S)
        jt = sub.table("joints", {})
        joints: dict[int, float] = {}
        ok = height_m is not None or "height_m" not in sub
        if height_m is not None and rel is not None:
            sub.problem("height", "give height (of the standing height) or height_m, not both")
            ok = False
        if jt is not None:
            for jn in jt.keys():
                v = jt.num(jn, lo=-bounds.MAX_ANGLE_DEG, hi=bounds.MAX_ANGLE_DEG)
                if jn not in joint_index:
                    some = ", ".join(figure.joint_names[:6])
                    jt.problem(jn, f"unknown joint '{jn}' (joints are chain.joint: {some}, …)")
                    ok = False
                    continue
                if v is None:
                    ok = False
                    continue
                j = joint_index[jn]
                val = v if figure.prismatic[j] else np.radians(v)
                if not figure.lower[j] - 1e-9 <= val <= figure.upper[j] + 1e-9:
                    unit, conv = ("m", 1.0) if figure.prismatic[j] else ("deg", 180 / np.pi)
                    jt.problem(jn, f"{v:g} is outside the joint's limits "
                                   f"[{figure.lower[j] * conv:g}, {figure.upper[j] * conv:g}] {unit}")
                    ok = False
                    continue
                joints[j] = float(val)
            jt.done()
        sub.done()
        if not ok or pitch is None or roll is None or (rel is None and "height" in sub):
            continue
        if poser is None:    # compiled when the process has the kernels, else NumPy's: no numba import for this
            poser = Poser.standing(figure, backend=loaded_backend())
        feet = poser.feet_root
        stand_m = float(-np.mean(feet[:, 2] - [c.foot_radius_m for c in figure.legs]))
        dz = height_m if height_m is not None else ((rel - 1.0) * stand_m if rel is not None else 0.0)
        planted = np.array([not any(leg_of.get(j) == i for j in joints) for i in range(len(figure.legs))])
        p = Posture(name, float(dz), float(np.radians(pitch)), float(np.radians(roll)), joints, seconds, planted)
        stand = Pose(np.zeros(3), figure.reference_q.copy(), np.ones(len(figure.legs), dtype=bool))
        try:
            if dz or pitch or roll or joints:
                poser.check(stand, poser.target(p, stand), name, samples=LOAD_SAMPLES)
        except PodaError as e:
            sub.problem(None, str(e))
            continue
        out[name] = p
    t.done()
    return out


# -- whole-figure checks ------------------------------------------------------------------------
def _connectivity(src: Source, section_names: list[str], chains: list[_ChainSpec]) -> dict[str, str]:
    """Check that each section but the root is carried by one chain joined to the root; returns the
    carrying chain's name of each carried section."""
    carriers: dict[str, _ChainSpec] = {}
    for c in chains:
        if c.child is None:
            continue
        if c.child in carriers:
            src.problem(c.path + ("child",),
                        f"section '{c.child}' is already carried by chain '{carriers[c.child].name}'")
        elif section_names and c.child == section_names[0]:
            src.problem(c.path + ("child",), f"section '{c.child}' is the root and cannot be carried")
        else:
            carriers[c.child] = c
    reached = {section_names[0]} if section_names else set()
    changed = True
    while changed:
        changed = False
        for child, c in carriers.items():
            if child not in reached and c.parent in reached:
                reached.add(child)
                changed = True
    for i, name in enumerate(section_names):
        if name not in reached:
            src.problem(("section", i, "name"), f"section '{name}' is not joined to the root "
                                                 f"'{section_names[0]}' by any chain "
                                                 f"(give a chain child = \"{name}\")")
    return {child: c.name for child, c in carriers.items()}


def _reference_pose(src: Source, figure: Figure, paths: dict[str, tuple]) -> np.ndarray:
    """Solve every leg to its reference position from its centre angles (the standing pose)."""
    q = figure.center.copy()
    for c in figure.legs:
        sl = figure.slices[c.name]
        qc, residual = solve_ik(c, c.reference_in_parent, c.center, tol=1e-9, max_iter=200)
        q[sl] = qc
        if residual > REFERENCE_TOL_M:
            src.problem(paths[c.name] + ("reference_from_hip_m",),
                        f"reference leg position is out of reach within the joint limits "
                        f"(closest {residual * 1000:.1f} mm away)")
    return q

