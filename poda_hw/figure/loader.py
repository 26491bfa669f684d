"""Loading a figure from TOML (`configs/figures/*.toml`; every key documented in docs/config.md).

Config units are in the key names (`_m`, `_deg`, `_kg`); degrees convert to radians here, once.
Every problem found is reported — file, line and key path — and nothing is built from a file that
did not validate.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..config.schema import Source, Table
from ..limb.ik import solve_ik
from ..limb.kinematics import Chain, pose
from ..locomotion.dynamics import Dynamics
from ..locomotion.step import KeyPosition
from .model import Figure, Locomotion, Section

#: the residual (m) above which a reference leg position counts as out of reach
REFERENCE_TOL_M = 1e-4
#: the sagittal mirror y → −y
_S = np.diag([1.0, -1.0, 1.0, 1.0])


def shipped(kind: str) -> list[Path]:
    """Paths of the shipped configs of a kind ("figures", "rigs", "paths") in configs/."""
    return sorted((Path(str(resources.files("poda_hw.configs"))) / kind).glob("*.toml"))


def resolve_shipped(arg: str | Path, kind: str) -> Path:
    """A path as given if it exists, else a shipped config of that kind by name (`servo_quadruped`);
    a name that matches nothing comes back as given (the loader reports "no such file")."""
    p = Path(arg)
    if p.exists():
        return p
    return next((f for f in shipped(kind) if f.stem == str(arg) or f.name == str(arg)), p)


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
    root = src.root()
    head = root.table("figure")
    name = head.text("name") if head else None
    description = head.text("description", "") if head else ""
    if head:
        head.done()

    sections = _sections(root)
    section_names = [s.name for s in sections if s.name is not None]
    chains, all_built = _chains(root, section_names)
    # whole-figure checks run only on a complete model, so that one mistake is reported once
    complete = all_built and len(section_names) == len(sections)

    locomotion = _locomotion(root.table("locomotion", {}))
    dynamics = _dynamics(root.table("dynamics", {}))
    gait_tables = root.table("gaits", {})
    root.done()
    if complete:
        _connectivity(src, sections, chains)
    if complete and not any(c.is_leg for c, _ in chains):
        src.problem(("chain",), "the figure has no leg (a chain with kind = \"leg\")")
    src.raise_if_any()

    figure = Figure(name=name, sections=sections, chains=[c for c, _ in chains], source=src.name,
                    text=src.text, description=description)
    figure.reference_q = _reference_pose(src, figure, dict((c.name, path) for c, path in chains))
    src.raise_if_any()
    figure.locomotion = locomotion
    figure.dynamics = dynamics
    figure.gaits = _gaits(gait_tables, figure)
    src.raise_if_any()
    return figure


# -- sections -----------------------------------------------------------------------------------
def _sections(root: Table) -> list[Section]:
    out, seen = [], set()
    tables = root.tables("section", [])
    if not tables:
        root.problem("section", "at least one [[section]] (the body) is required")
    for t in tables:
        name = t.text("name")
        mass = t.num("mass_kg", lo=0.0, lo_open=True)
        size = t.vec("size_m", 3, [0.1, 0.1, 0.05])
        if size is not None and min(size) <= 0:
            t.problem("size_m", f"every size must be > 0, got {size}")
        t.done()
        if name in seen:
            t.problem("name", f"duplicate section name '{name}'")
        seen.add(name)
        out.append(Section(name=name, mass_kg=mass, size_m=np.array(size or [0.1] * 3)))
    return out


# -- chains -------------------------------------------------------------------------------------
_CHAIN_KEYS_COPYABLE = ("joints", "reference_from_hip_m", "kind")


def _chains(root: Table, section_names: list[str]) -> tuple[list[tuple[Chain, tuple]], bool]:
    """The chains that validated, with their key paths, and whether every [[chain]] did."""
    out: list[tuple[Chain, tuple]] = []
    all_built = True
    raw_by_name: dict[str, dict] = {}
    for t in root.tables("chain"):
        name = t.text("name")
        if name in raw_by_name:
            t.problem("name", f"duplicate chain name '{name}'")
        like = t.text("like", None)
        mirror = t.text("mirror", None)
        if like and mirror:
            t.problem("mirror", "give either 'like' or 'mirror', not both")
        proto = like or mirror
        if proto is not None and proto not in raw_by_name:
            t.problem("mirror" if mirror else "like", f"no earlier chain named '{proto}' to copy")
            chain = None
        elif proto is not None and raw_by_name[proto]["chain"] is None:
            chain = None   # the prototype's own problems are reported where it is defined
        else:
            chain = _chain(t, name, section_names, raw_by_name.get(proto), mirrored=bool(mirror))
        raw_by_name[name] = {"table": t, "chain": chain}
        if chain is not None:
            out.append((chain, t.path))
        else:
            all_built = False
    return out, all_built


def _chain(t: Table, name: str, section_names: list[str], proto: dict | None, mirrored: bool) -> Chain | None:
    base_chain: Chain | None = proto["chain"] if proto else None
    kind = t.text("kind", base_chain and ("leg" if base_chain.is_leg else "chain") or "chain",
                  choices=("leg", "chain"))
    parent = t.text("parent", base_chain.parent if base_chain is not None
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
    child_in_end = pose(t.vec("child_xyz_m", 3, [0.0, 0.0, 0.0]) or [0.0] * 3,
                        np.radians(t.vec("child_rpy_deg", 3, [0.0, 0.0, 0.0]) or [0.0] * 3))
    # a copy starts from the prototype's mount (mirrored for a mirror); hip keys it gives replace the
    # position or the rotation, as written
    base = np.eye(4) if base_chain is None else (_S @ base_chain.base @ _S if mirrored else base_chain.base.copy())
    xyz = t.vec("hip_xyz_m", 3, None)
    rpy = t.vec("hip_rpy_deg", 3, None)
    if xyz is not None:
        base[:3, 3] = xyz
    if rpy is not None:
        base[:3, :3] = pose((0.0, 0.0, 0.0), np.radians(rpy))[:3, :3]

    if base_chain is not None and "joints" not in t:
        dh, kinds, names = base_chain.dh.copy(), base_chain.kinds, list(base_chain.joint_names)
        lower, upper, center, gain = (base_chain.lower.copy(), base_chain.upper.copy(),
                                      base_chain.center.copy(), base_chain.gain.copy())
        masses = list(base_chain.link_mass_kg)
        if mirrored:   # S·A(θ, d, a, α)·S = A(−θ, d, a, −α): rotary variables change sign
            rot = ~base_chain.prismatic
            dh[:, 1] *= -1.0
            dh[:, 3] *= -1.0
            lower[rot], upper[rot], center[rot] = -upper[rot], -lower[rot], -center[rot]
        ok = True
    else:
        dh, kinds, names, lower, upper, center, gain, masses, ok = _joints(t)
    t.used.add("joints")

    ref = None
    if kind == "leg":
        default_ref = None
        if base_chain is not None and base_chain.is_leg:
            r = base_chain.reference_in_parent - base_chain.base[:3, 3]
            default_ref = list(r * [1.0, -1.0, 1.0] if mirrored else r)
        if default_ref is None and "reference_from_hip_m" not in t:
            t.problem(None, "missing required key 'reference_from_hip_m' (a leg's mid-stance foot position)")
        r = t.vec("reference_from_hip_m", 3, default_ref)
        ref = None if r is None else base[:3, 3] + np.array(r)
    elif kind is not None and "reference_from_hip_m" in t:
        t.problem("reference_from_hip_m", "only a leg (kind = \"leg\") has a reference position")
        ok_place = False
    t.used.add("reference_from_hip_m")
    foot_radius = t.num("foot_radius_m", base_chain.foot_radius_m if base_chain is not None else 0.01, lo=0.0)
    step_keys = _step_keys(t, dh.shape[0] if ok else 0, kinds if ok else "",
                           base_chain.step_keys if base_chain is not None else None, mirrored)
    t.done()
    if not ok or not ok_place or name is None:
        return None
    if kind == "leg" and ref is None:
        return None
    chain = Chain(dh, kinds, base, name=name, joint_names=names, lower=lower, upper=upper, center=center,
                  gain=gain, parent=parent, child=child, reference_in_parent=ref, child_in_end=child_in_end)
    chain.link_mass_kg = np.array(masses, dtype=float)
    chain.foot_radius_m = foot_radius
    chain.step_keys = step_keys
    return chain


def _step_keys(t: Table, n: int, kinds: str, inherited, mirrored: bool):
    """Key leg positions of the chain's step (`step = [{foot_m = [...], ...}, ...]`), or None for the
    default step. Copied chains inherit them (mirrored in y)."""
    if "step" not in t:
        t.used.add("step")
        if inherited is None or not mirrored:
            return inherited
        flip = np.where(np.array([k == "R" for k in kinds]), -1.0, 1.0)
        return [KeyPosition(k.foot_m * [1.0, -1.0, 1.0], None if k.centers is None else k.centers * flip,
                            k.gains) for k in inherited]
    keys = []
    tables = t.tables("step")
    if len(tables) < 2:
        t.problem("step", f"a step needs at least 2 key positions, got {len(tables)}")
    for k in tables:
        foot = k.vec("foot_m", 3)
        centers = k.vec("centers", n, None)
        gains = k.vec("gains", n, None)
        k.done()
        if centers is not None:
            centers = np.array([np.radians(c) if kind == "R" else c for c, kind in zip(centers, kinds)])
        if gains is not None and not all(0.0 <= g <= 1.0 for g in gains):
            k.problem("gains", f"every gain must be in [0, 1], got {gains}")
            gains = None
        if foot is not None:
            keys.append(KeyPosition(np.array(foot), centers, None if gains is None else np.array(gains)))
    return keys if len(keys) == len(tables) and len(keys) >= 2 else None


def _joints(t: Table):
    rows, kinds, names, lower, upper, center, gain, masses = [], "", [], [], [], [], [], []
    joints = t.tables("joints")
    if not joints and "joints" in t:
        t.problem("joints", "a chain needs at least one joint")
    ok = bool(joints)
    for j in joints:
        jname = j.text("name")
        jtype = j.text("type", "R", choices=("R", "P"))
        a = j.num("a_m", 0.0)
        alpha = j.num("alpha_deg", 0.0)
        d = j.num("d_m", 0.0)
        theta = j.num("theta_deg", 0.0)
        unit, conv = ("deg", np.radians) if jtype != "P" else ("m", lambda v: v)
        other = "m" if unit == "deg" else "deg"
        for k in (f"limits_{other}", f"center_{other}"):
            if k in j:
                j.used.add(k)
                j.problem(k, f"a {'rotary' if unit == 'deg' else 'prismatic'} joint takes "
                             f"'{k[:-len(other)] + unit}' ({unit}), not '{k}'")
                ok = False
        if unit == "m" and "limits_m" not in j:
            j.problem(None, "missing required key 'limits_m' (a prismatic joint's travel, m)")
        lim = j.vec(f"limits_{unit}", 2, [-180.0, 180.0] if unit == "deg" else None)
        c = j.num(f"center_{unit}", None)
        g = j.num("gain", 0.0, lo=0.0, hi=1.0)
        mass = j.num("mass_kg", 0.0, lo=0.0)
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
        if None in (jname, jtype, a, alpha, d, theta, lim, c, g, mass):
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
    return (np.array(rows).reshape(-1, 4), kinds, names, np.array(lower), np.array(upper),
            np.array(center), np.array(gain), masses, ok)


# -- locomotion defaults and custom gaits -------------------------------------------------------
def _locomotion(t: Table) -> Locomotion:
    """`[locomotion]`: the walk a figure does when the command line does not say otherwise."""
    d = Locomotion()
    out = Locomotion(
        gait=t.text("gait", d.gait),
        path=t.text("path", d.path),
        speed_mps=t.num("speed_mps", d.speed_mps, lo=0.0),
        period_s=t.num("period_s", d.period_s, lo=0.0, lo_open=True),
        stroke_m=t.num("stroke_m", d.stroke_m, lo=0.0, lo_open=True),
        step_height_m=t.num("step_height_m", d.step_height_m, lo=0.0),
        max_foot_speed_mps=t.num("max_foot_speed_mps", d.max_foot_speed_mps, lo=0.0, lo_open=True),
    )
    if out.speed_mps is not None and out.period_s is not None:
        t.problem("period_s", "give speed_mps or period_s, not both (the stroke and duty fix the other)")
    t.done()
    return out


def _dynamics(t: Table) -> Dynamics:
    """`[dynamics]`: mass, gravity and leg forces of PODA's dynamics (poda_hw.locomotion.dynamics)."""
    d = Dynamics()
    out = Dynamics(
        gravity_mps2=t.num("gravity_mps2", d.gravity_mps2, lo=0.0, lo_open=True),
        mass_kg=t.num("mass_kg", d.mass_kg, lo=0.0, lo_open=True),
        vertical_force_n=t.num("vertical_force_n", d.vertical_force_n, lo=0.0, lo_open=True),
        max_force_n=t.num("max_force_n", d.max_force_n, lo=0.0, lo_open=True),
        max_force_of_weight=t.num("max_force_of_weight", d.max_force_of_weight, lo=0.0, lo_open=True),
        surge_fraction=t.num("surge_fraction", d.surge_fraction, lo=0.0, hi=1.0),
        path_gain_per_s=t.num("path_gain_per_s", d.path_gain_per_s, lo=0.0),
    )
    t.done()
    return out if None not in (out.gravity_mps2, out.max_force_of_weight, out.surge_fraction,
                               out.path_gain_per_s) else d


def _gaits(t: Table, figure: Figure) -> dict:
    """`[gaits.NAME]` tables: custom gaits (poda_hw.locomotion.gait.gait_from_table)."""
    from ..locomotion.gait import gait_from_table
    out = {}
    for name in t.keys():
        sub = t.table(name)
        if sub is None:
            continue
        g = gait_from_table(sub, figure.leg_names, figure.hips_in_body(), name=name)
        if g is not None:
            out[name] = g
    t.done()
    return out


# -- whole-figure checks ------------------------------------------------------------------------
def _connectivity(src: Source, sections: list[Section], chains: list[tuple[Chain, tuple]]) -> None:
    carriers: dict[str, Chain] = {}
    for c, path in chains:
        if c.child is None:
            continue
        if c.child in carriers:
            src.problem(path + ("child",), f"section '{c.child}' is already carried by chain '{carriers[c.child].name}'")
        elif sections and c.child == sections[0].name:
            src.problem(path + ("child",), f"section '{c.child}' is the root and cannot be carried")
        else:
            carriers[c.child] = c
    reached = {sections[0].name} if sections else set()
    changed = True
    while changed:
        changed = False
        for child, c in carriers.items():
            if child not in reached and c.parent in reached:
                reached.add(child)
                changed = True
    for i, s in enumerate(sections):
        s.carried_by = carriers[s.name].name if s.name in carriers else None
        if s.name not in reached and s.name is not None:
            src.problem(("section", i, "name"), f"section '{s.name}' is not joined to the root "
                                                 f"'{sections[0].name}' by any chain (give a chain child = \"{s.name}\")")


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

