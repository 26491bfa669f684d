"""MJCF (MuJoCo's XML) generated from a Figure: the model the previews, the twin and the driver share.

The body tree follows the figure's chains: the root section is a free body; every chain mounted on a
section is a run of nested bodies, one per DH frame (frame 0 = the chain's base, fixed to the section;
body i = frame i). Joint i turns (or slides) body i about (along) frame i−1's z axis through frame
i−1's origin, exactly as the DH link transform ^{i-1}T_i(q) = Rz(θ+q) Tz(d+q) Tx(a) Rx(α) does (paper,
after eq. 1), so MuJoCo's qpos of a joint is the figure's joint variable. A connector chain (the PODA
spine) carries its child section at its end; that section's own chains hang below it.

Geometry: each section a box of its size and mass (uniform-box inertia); each link a capsule from
joint origin i−1 to joint origin i carrying the link's mass (a small sphere where the two coincide);
each foot a sphere of the leg's foot radius at the chain's end, with a site named after the leg — or,
for a leg with a sole (`sole_m`), a box of the sole's length and width, `foot_radius_m` thick, its top
at the end point, level and along the section's x at the standing pose (as the engine holds it,
poda_hw.locomotion.soles). Only
the ground collides with the figure (no self-collision). Each joint has a position actuator of the
same name, with servo-like gain, torque limit, damping and armature, per joint (sim/actuators.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PodaError
from ..figure.model import Figure
from ..limb.kinematics import Chain
from .actuators import Actuator, actuators_for

#: a body with degrees of freedom needs some mass in MuJoCo: a DH frame that carries none (a joint
#: stacked on another with no link between) gets this much (kg), the mass of a screw or two
MIN_LINK_MASS_KG = 0.002


@dataclass(frozen=True)
class ModelOptions:
    """Simulation settings: `timestep_s`; foot `friction` (sliding, torsional, rolling: rubber on a
    floor); `servo` (a key of actuators.SERVOS) for every joint, None: each joint's own (sim/actuators.py
    `actuators_for`); `gain_scale` multiplies kp (a servo's P gain raised from its default, e.g. 2 for
    XL430 P gain 1600); `d_gain_s` a D gain on every joint, kv = d_gain_s · kp (0: none, the servos'
    default; docs/mujoco.md *The bound's legs given a D gain*); `floor_size_m` half-extent of the ground."""

    timestep_s: float = 0.002
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    servo: str | None = None
    gain_scale: float = 1.0
    d_gain_s: float = 0.0
    floor_size_m: float = 10.0
    impratio: float = 1.0
    cone: str = "pyramidal"
    contact_timeconst_s: float = 0.02


def mat2quat(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q) * (1.0 if q[0] >= 0 else -1.0)


def _f(x) -> str:
    return repr(float(x))


def _v(x) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(x, dtype=float).ravel())


def _pose_attrs(T: np.ndarray) -> str:
    return f'pos="{_v(T[:3, 3])}" quat="{_v(mat2quat(T[:3, :3]))}"'


def _inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def body_name(chain: str, frame: int) -> str:
    """The MJCF body of DH frame `frame` of chain `chain` (frame 0: the chain's base)."""
    return f"{chain}/{frame}"


def figure_scale_m(figure: Figure) -> float:
    """A length that says how big the figure is (m): its root box's largest side, or its hip spread."""
    hips = figure.hips_in_body()
    spread = float(np.ptp(hips[:, :2], axis=0).max()) if len(hips) else 0.0
    return max(float(np.max(figure.root.size_m)), spread, 0.05)


class _Builder:
    def __init__(self, figure: Figure, opts: ModelOptions, actuators: list[Actuator]):
        self.fig, self.opts = figure, opts
        self.act = dict(zip(figure.joint_names, actuators, strict=True))
        self.lines: list[str] = []
        self.link_radius = 0.2 * min(float(np.min(s.size_m)) for s in figure.sections)
        self.legs = {c.name for c in figure.legs}

    def emit(self, depth: int, text: str) -> None:
        self.lines.append("  " * depth + text)

    def section(self, name: str, depth: int, placement: str) -> None:
        s = self.fig.section(name)
        self.emit(depth, f'<body name="{name}" {placement}>')
        if s.carried_by is None:
            self.emit(depth + 1, '<freejoint name="root"/>')
            self.emit(depth + 1, f'<camera name="track" mode="track" pos="{_v(self.camera_offset())}" '
                                 f'xyaxes="{_v(self.camera_axes())}"/>')
        self.emit(depth + 1, f'<geom name="{name}" type="box" size="{_v(0.5 * s.size_m)}" mass="{_f(s.mass_kg)}" '
                             f'class="body"/>')
        self.emit(depth + 1, f'<site name="{name}" size="0.005"/>')
        for c in self.fig.chains:
            if c.parent == name:
                self.chain(c, depth + 1)
        self.emit(depth, "</body>")

    def chain(self, c: Chain, depth: int) -> None:
        A = c.link_transforms(np.zeros(c.n))          # (n, 4, 4) at q = 0
        self.emit(depth, f'<body name="{body_name(c.name, 0)}" {_pose_attrs(c.base)}>')
        for i in range(c.n):
            d = depth + 1 + i
            inv = _inv(A[i])                               # frame i−1 seen from frame i
            axis, origin = inv[:3, 2], inv[:3, 3]
            self.emit(d, f'<body name="{body_name(c.name, i + 1)}" {_pose_attrs(A[i])}>')
            kind = "slide" if c.prismatic[i] else "hinge"
            name = f"{c.name}.{c.joint_names[i]}"
            lim = ""
            if np.isfinite(c.lower[i]) and np.isfinite(c.upper[i]):
                lim = f' limited="true" range="{_f(c.lower[i])} {_f(c.upper[i])}"'
            a = self.act[name]
            self.emit(d + 1, f'<joint name="{name}" type="{kind}" pos="{_v(origin)}" axis="{_v(axis)}"{lim} '
                             f'damping="{_f(a.damping_nm_s)}" armature="{_f(a.armature_kg_m2)}" '
                             f'frictionloss="{_f(a.frictionloss_nm)}"/>')
            mass = max(float(c.link_mass_kg[i]), MIN_LINK_MASS_KG)
            radius = min(self.link_radius, 0.8 * c.foot_radius_m) if c.name in self.legs else self.link_radius
            if np.linalg.norm(origin) > 1e-9:
                self.emit(d + 1, f'<geom type="capsule" fromto="{_v(origin)} 0 0 0" size="{_f(radius)}" '
                                 f'mass="{_f(mass)}" class="link"/>')
            else:
                self.emit(d + 1, f'<geom type="sphere" size="{_f(radius)}" mass="{_f(mass)}" class="link"/>')
        d = depth + 1 + c.n
        if c.name in self.legs:     # the foot: a sole's box or a sphere, and its site at the end point (FK's foot)
            self.emit(d, self.sole(c) if c.sole_m is not None else
                      f'<geom name="{c.name}" type="sphere" size="{_f(c.foot_radius_m)}" class="foot"/>')
            self.emit(d, f'<site name="{c.name}" size="{_f(0.5 * c.foot_radius_m)}"/>')
        if c.child is not None:
            self.section(c.child, d, _pose_attrs(c.child_in_end))
        for i in range(c.n, -1, -1):
            self.emit(depth + i, "</body>")

    def sole(self, c: Chain) -> str:
        """The box geom of leg c's sole (its length, width, foot_radius_m thick) in its end frame: level
        and along its section's x at the figure's standing pose, its bottom foot_radius_m below the end
        point, where the engine plants that point."""
        f = self.fig
        end = c.forward(f.q_of(f.reference_q, c.name))
        R = (f.section_poses(f.reference_q)[c.parent][:3, :3] @ end[:3, :3]).T     # the sole's axes in the end frame
        r = c.foot_radius_m
        size = [0.5 * c.sole_m[0], 0.5 * c.sole_m[1], 0.5 * r]
        return (f'<geom name="{c.name}" type="box" size="{_v(size)}" pos="{_v(R @ [0.0, 0.0, -0.5 * r])}" '
                f'quat="{_v(mat2quat(R))}" class="foot"/>')

    def camera_offset(self) -> np.ndarray:
        L = figure_scale_m(self.fig)
        return np.array([-1.2, -3.2, 1.6]) * L

    def camera_axes(self) -> np.ndarray:
        back = -self.camera_offset() / np.linalg.norm(self.camera_offset())  # looks at the body
        x = np.cross(back, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(x, back)
        return np.concatenate([x, y])

    def xml(self) -> str:
        f, o = self.fig, self.opts
        fr = _v(o.friction)
        L = figure_scale_m(f)
        self.lines = []
        self.emit(0, f'<mujoco model="{f.name}">')
        self.emit(1, '<compiler angle="radian" autolimits="true"/>')
        self.emit(1, f'<option timestep="{_f(o.timestep_s)}" integrator="implicitfast" '
                     f'cone="{o.cone}" impratio="{_f(o.impratio)}"/>')
        self.emit(1, '<visual><quality shadowsize="0" offsamples="0"/>'
                     '<global offwidth="1280" offheight="960"/></visual>')
        self.emit(1, "<asset>")
        self.emit(2, '<texture name="grid" type="2d" builtin="checker" rgb1=".82 .84 .86" rgb2=".70 .72 .75" '
                     'width="256" height="256"/>')
        self.emit(2, f'<material name="grid" texture="grid" texrepeat="{_f(1.0 / (2 * L))} {_f(1.0 / (2 * L))}" '
                     'texuniform="true"/>')
        self.emit(1, "</asset>")
        self.emit(1, "<default>")
        self.emit(2, '<default class="body"><geom contype="1" conaffinity="0" rgba=".25 .45 .75 1"/></default>')
        self.emit(2, '<default class="link"><geom contype="1" conaffinity="0" rgba=".85 .55 .2 1"/></default>')
        self.emit(2, f'<default class="foot"><geom contype="1" conaffinity="0" condim="6" friction="{fr}" '
                     f'solref="{_f(o.contact_timeconst_s)} 1" '
                     'mass="0.002" rgba=".15 .15 .15 1"/></default>')
        self.emit(1, "</default>")
        self.emit(1, "<worldbody>")
        self.emit(2, f'<light name="sun" pos="0 0 {_f(10 * L)}" dir="0 0 -1" directional="true"/>')
        self.emit(2, f'<geom name="floor" type="plane" size="{_f(o.floor_size_m)} {_f(o.floor_size_m)} 0.1" '
                     f'material="grid" contype="1" conaffinity="1" friction="{fr}"/>')
        self.section(f.root.name, 2, 'pos="0 0 1"')
        self.emit(1, "</worldbody>")
        self.emit(1, "<actuator>")
        for name in f.joint_names:
            a = self.act[name]
            kv = f' kv="{_f(a.kv_nm_s_per_rad)}"' if a.kv_nm_s_per_rad > 0 else ""
            self.emit(2, f'<position name="{name}" joint="{name}" kp="{_f(a.kp_nm_per_rad)}"{kv} '
                         f'forcerange="{_f(-a.stall_torque_nm)} {_f(a.stall_torque_nm)}"/>')
        self.emit(1, "</actuator>")
        self.emit(0, "</mujoco>")
        return "\n".join(self.lines) + "\n"


def figure_mjcf(figure: Figure, options: ModelOptions | None = None, rig=None,
                actuators: list[Actuator] | None = None) -> str:
    """The MJCF text of `figure` (see the module docstring): its joints' `actuators` (n_joints,), by
    default `actuators_for(figure, ..., options.servo, rig, options.gain_scale, options.d_gain_s)`."""
    opts = options or ModelOptions()
    if actuators is None:
        actuators = actuators_for(figure, lambda a: compiled_with(figure, a, opts), opts.servo, rig,
                                  opts.gain_scale, opts.d_gain_s)
    return _Builder(figure, opts, actuators).xml()


def build_model(figure: Figure, options: ModelOptions | None = None, rig=None):
    """A compiled `mujoco.MjModel` of `figure` (actuators as `figure_mjcf`)."""
    from .mj import mujoco
    return mujoco.MjModel.from_xml_string(figure_mjcf(figure, options, rig))


def compiled_with(figure: Figure, actuators: list[Actuator], options: ModelOptions | None = None):
    """(MjModel, Layout) of `figure` with these `actuators` (n_joints,)."""
    from .mj import mujoco
    model = mujoco.MjModel.from_xml_string(figure_mjcf(figure, options, actuators=actuators))
    return model, Layout(model, figure)


class Layout:
    """Where the figure's quantities live in a MuJoCo model of it.

    `qpos` (n_joints,) and `qvel` (n_joints,) addresses of the figure's joints in figure order;
    `actuators` (n_joints,) actuator ids; `feet_site` (n_legs,) site ids; `feet_geom` (n_legs,) geom
    ids; `feet_body` (n_legs,) their bodies; `root_body` the root section's body id; `floor` the ground geom id.
    """

    def __init__(self, model, figure: Figure):
        from .mj import mujoco
        obj = mujoco.mjtObj
        jid = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, n) for n in figure.joint_names]
        self.qpos = np.array([model.jnt_qposadr[j] for j in jid], dtype=np.int64)
        self.qvel = np.array([model.jnt_dofadr[j] for j in jid], dtype=np.int64)
        self.actuators = np.array([mujoco.mj_name2id(model, obj.mjOBJ_ACTUATOR, n) for n in figure.joint_names])
        self.feet_site = np.array([mujoco.mj_name2id(model, obj.mjOBJ_SITE, n) for n in figure.leg_names],
                                  dtype=np.int64)
        self.feet_geom = np.array([mujoco.mj_name2id(model, obj.mjOBJ_GEOM, n) for n in figure.leg_names],
                                  dtype=np.int64)
        missing = [n for n, s, g in zip(figure.leg_names, self.feet_site, self.feet_geom) if s < 0 or g < 0]
        if missing or min(jid, default=0) < 0 or (self.actuators < 0).any():   # −1 would index the last one
            raise PodaError(f"the MuJoCo model of {figure.name} lacks a joint, actuator or foot of the figure "
                            f"(legs {missing}): not a model figure_mjcf made of it")
        self.feet_body = model.geom_bodyid[self.feet_geom].astype(np.int64)
        self.root_body = mujoco.mj_name2id(model, obj.mjOBJ_BODY, figure.root.name)
        self.floor = mujoco.mj_name2id(model, obj.mjOBJ_GEOM, "floor")
