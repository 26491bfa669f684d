"""The physics model's actuators, one per joint: a servo profile, a figure's declared stall torque and
speed, or sized from the figure's mass and leg lengths (docs/mujoco.md "Actuators").

Every actuator is the DC-motor model of a position servo: a P term `kp` saturating at the stall torque
(`forcerange`), back-EMF damping stall / no-load speed (the torque falls linearly to zero at the
no-load speed), the rotor's inertia through the gearbox (`armature`) and the gearbox's dry friction.
Which one a joint gets (`actuators_for`), first that applies: a servo profile named for every joint
(`poda preview --servo`); the rig's servo of that joint (its model's profile); the figure's
`[actuators]` (a profile, or stall torque and no-load speed); else derived (`derived_torques_nm`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import PodaError

#: the error (rad) at which a sized actuator's P term saturates: the XL430-W250's at its default
#: Position P gain (12.5°; kp = 1.5 N·m / 0.218 rad = 6.9 N·m/rad, below)
SATURATION_RAD = np.radians(12.5)
#: a sized actuator's mechanical time constant (s), armature / back-EMF damping, and its dry friction
#: per N·m of stall torque: the XL430-W250's (armature 0.008 kg·m², damping 1.5 N·m / 6.39 rad/s;
#: friction 0.02 N·m at 1.5 N·m): a motor of the XL430's build scaled in torque and speed
MECHANICAL_TIME_CONSTANT_S = 0.008 / (1.5 / (61 * 2 * np.pi / 60))
FRICTION_OF_STALL = 0.02 / 1.5
#: the error (rad) at which a derived actuator's P term saturates: a third of the XL430's default band
#: (its Position P gain 2400 instead of 800): at the static load it is sized for (stall / margin)
#: a joint gives 2.1° at margin 2. A figure's many joints in series (PODA's 9-joint legs, 18-joint
#: spine) add their compliance; at the XL430's default band the PODA animal sags and tips over.
DERIVED_SATURATION_RAD = SATURATION_RAD / 3
#: a derived actuator's no-load speed (rad/s): `margin` × the fastest its joint moves in the figure's
#: default walk, at least 60 rpm (the XL430-W250 / AX-12A class)
DERIVED_MIN_NO_LOAD_SPEED_RAD_S = 2 * np.pi
#: derived torque of the joints that carry little static load (yaw, twist, roll): at least this
#: fraction of the largest derived torque of their chain
DERIVED_FLOOR_OF_CHAIN = 0.25
#: derived: how far (fraction of the leg's hip-to-foot length at the standing pose) the supporting
#: foot may stand from its reference position, in any horizontal direction (a stroke's end)
DERIVED_REACH_OF_LEG = 0.25
GRAVITY_MPS2 = 9.81
#: derived: a spine or a neck holds what lies beyond it at this many g (its weight, and as much again
#: for the body's accelerations: the gaits' bounce reaches ~1 g, and a head swung on a neck of
#: servos sized for its weight alone saturates them most of a walk and topples the PODA animal)
CHAIN_LOAD_G = 2.0


@dataclass(frozen=True)
class ServoProfile:
    """A position servo as MuJoCo sees it.

    `stall_torque_nm` bounds the actuator's force; `kp_nm_per_rad` is the position gain (the torque per
    radian of error below saturation); damping (`Actuator.damping_nm_s`) is the back-EMF, stall torque
    / no-load speed; `armature_kg_m2` the rotor inertia reflected through the gearbox (rotor inertia ×
    ratio²); `frictionloss_nm` the gearbox's dry friction.
    """

    name: str
    stall_torque_nm: float
    no_load_speed_rad_s: float
    kp_nm_per_rad: float
    armature_kg_m2: float
    frictionloss_nm: float


_RPM = 2.0 * np.pi / 60.0
#: XL430-W250 (ROBOTIS e-manual, 12 V): 1.5 N·m stall, 61 rpm no load, gear ratio 258.5. The default
#: Position P gain 800 is KPP = 800/128 = 6.25 PWM counts per tick; full PWM (885) is stall torque, so
#: kp = 6.25 · (4096 / 2π) / 885 · 1.5 N·m = 6.9 N·m/rad. Rotor ~1.2e-7 kg·m² → armature 0.008.
#: STS3215 (Feetech, 7.4 V): 1.9 N·m (19.5 kg·cm) stall, 0.222 s/60° no load, ratio 1:345; the
#: gain saturates at the same 12.5° of error as the XL430's default. AX-12A (12 V): 1.5 N·m, 59 rpm,
#: ratio 254; the default compliance slope 32 ramps to full torque over 32 ticks (9.4°): kp = 9.1.
#: MG996R (TowerPro datasheet, 4.8 V): 9.4 kg·cm = 0.92 N·m stall, 0.17 s/60° no load; an analog
#: servo's proportional band is not published: the XL430's 12.5° is assumed, armature and friction
#: scaled from the XL430 by torque.
SERVOS = {
    "XL430-W250": ServoProfile("XL430-W250", 1.5, 61 * _RPM, 6.9, 0.008, 0.02),
    "STS3215": ServoProfile("STS3215", 1.9, np.pi / 3 / 0.222, 8.7, 0.012, 0.03),
    "AX-12A": ServoProfile("AX-12A", 1.5, 59 * _RPM, 9.1, 0.008, 0.02),
    "MG996R": ServoProfile("MG996R", 0.92, np.pi / 3 / 0.17, 0.92 / SATURATION_RAD,
                           MECHANICAL_TIME_CONSTANT_S * 0.92 / (np.pi / 3 / 0.17), 0.92 * FRICTION_OF_STALL),
}


@dataclass(frozen=True)
class Actuator:
    """One joint's actuator (module doc): `source` says where it came from (a profile's name,
    "declared" or "derived")."""

    source: str
    stall_torque_nm: float
    no_load_speed_rad_s: float
    kp_nm_per_rad: float
    armature_kg_m2: float
    frictionloss_nm: float
    #: the D term on the joint's velocity (N·m·s/rad), within the same torque limit as the P term;
    #: 0 (no servo profile here sets one: the XL430's Position D gain ships at 0)
    kv_nm_s_per_rad: float = 0.0

    @property
    def damping_nm_s(self) -> float:
        return self.stall_torque_nm / self.no_load_speed_rad_s

    @classmethod
    def of_profile(cls, p: ServoProfile) -> Actuator:
        return cls(p.name, p.stall_torque_nm, p.no_load_speed_rad_s, p.kp_nm_per_rad, p.armature_kg_m2,
                   p.frictionloss_nm)

    @classmethod
    def sized(cls, stall_torque_nm: float, no_load_speed_rad_s: float, source: str,
              saturation_rad: float = SATURATION_RAD) -> Actuator:
        """A servo of this stall torque and speed, built like the XL430 scaled: the P term saturating
        at `saturation_rad`, the XL430's mechanical time constant, its friction per N·m."""
        return cls(source, stall_torque_nm, no_load_speed_rad_s, stall_torque_nm / saturation_rad,
                   MECHANICAL_TIME_CONSTANT_S * stall_torque_nm / no_load_speed_rad_s,
                   stall_torque_nm * FRICTION_OF_STALL)

    def scaled_gain(self, gain_scale: float) -> Actuator:
        """The same servo with its P gain multiplied (a gain raised from its default), its D gain in
        the same ratio to it."""
        return replace(self, kp_nm_per_rad=self.kp_nm_per_rad * gain_scale,
                       kv_nm_s_per_rad=self.kv_nm_s_per_rad * gain_scale)

    def with_d_gain(self, d_gain_s: float) -> Actuator:
        """The same servo with a D gain of `d_gain_s` × its P gain (kv = d_gain_s · kp: the error's
        rate, in s, that the D term weighs as much as the error itself)."""
        return replace(self, kv_nm_s_per_rad=d_gain_s * self.kp_nm_per_rad)


def profile(name: str, where: str) -> ServoProfile:
    """The servo profile `name`; PodaError naming `where` it was asked for if there is none."""
    if name not in SERVOS:
        raise PodaError(f"{where}: no physics profile for servo '{name}'; known: {', '.join(SERVOS)}")
    return SERVOS[name]


def derived_torques_nm(figure, margin: float, compile_model) -> np.ndarray:
    """(n_joints,) stall torques (N·m) sized to hold the figure: `margin` × the static torque.

    Legs: the body's whole weight on the fewest legs any gait stands on (half of them, at least one),
    each foot pushed up by its share; the torque about each joint of that force at the standing pose
    with the foot moved DERIVED_REACH_OF_LEG of the leg's length horizontally (the worst direction),
    plus the weight of the leg below the joint. Other chains (a spine, a neck): the weight of
    everything beyond the joint at CHAIN_LOAD_G, held unsupported (a spine carrying the rear section
    whose legs are lifted, as in a bound) at its whole distance from the joint's axis (the body's
    motion swings it any way); every joint of such a chain gets the chain's largest (its joints in
    series also carry the twist between the sections it joins: a spine's roll joints hold a section
    standing on one leg). A leg's joints that carry little (a yaw, a twist) get at least
    DERIVED_FLOOR_OF_CHAIN of the leg's largest. From the MuJoCo model at the standing pose:
    `compile_model(actuators)` → (MjModel, mjcf.Layout) of the figure with these actuators
    (mjcf.compiled_with)."""
    from .mj import mujoco
    n = figure.n_joints
    model, lay = compile_model([Actuator.of_profile(SERVOS["XL430-W250"])] * n)
    data = mujoco.MjData(model)
    data.qpos[lay.qpos] = figure.reference_q
    mujoco.mj_forward(model, data)
    weight_n = float(model.body_mass.sum()) * GRAVITY_MPS2
    legs = figure.legs
    share_n = weight_n / max(1, len(legs) // 2)
    z = np.array([0.0, 0.0, 1.0])
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in figure.joint_names]
    parent = model.body_parentid
    out = np.zeros(n)
    for c in figure.chains:
        sl = figure.slices[c.name]
        foot = data.site_xpos[lay.feet_site[figure.leg_names.index(c.name)]] if c.is_leg else None
        for j in range(sl.start, sl.stop):
            body = model.jnt_bodyid[jid[j]]
            p, u = data.xanchor[jid[j]], data.xaxis[jid[j]]
            beyond = [b for b in range(model.nbody) if _descends(parent, b, body)]
            # the weight beyond the joint: its lever the horizontal one for a leg (standing); for a
            # spine or a neck, which the body's motion swings any way, the whole distance from the axis
            arm = [np.cross(data.xipos[b] - p, z) @ u if foot is not None else
                   np.linalg.norm(np.cross(data.xipos[b] - p, u)) for b in beyond]
            own = sum(float(model.body_mass[b]) * GRAVITY_MPS2 * abs(float(r))
                      for b, r in zip(beyond, arm, strict=True))
            if foot is not None:
                hip = data.xanchor[jid[sl.start]]
                reach = DERIVED_REACH_OF_LEG * float(np.linalg.norm(foot - hip))
                lever = abs(float(np.cross(foot - p, z) @ u)) + reach * float(np.linalg.norm(np.cross(z, u)))
                support = share_n * lever
                out[j] = support + own
            else:
                out[j] = CHAIN_LOAD_G * own
        if c.is_leg:
            out[sl] = np.maximum(out[sl], DERIVED_FLOOR_OF_CHAIN * out[sl].max())
        else:  # its joints in series: each also carries the twist of the sections it joins
            out[sl] = out[sl].max()
    return margin * out


def derived_speeds_rad_s(figure, margin: float) -> np.ndarray:
    """(n_joints,) no-load speeds (rad/s): `margin` × each joint's fastest in three periods of the
    figure's default walk (its default gait on a straight path, with the engine's dynamics), at least
    DERIVED_MIN_NO_LOAD_SPEED_RAD_S (which is all a figure without a default walk gets)."""
    from ..locomotion.engine import Engine
    try:
        eng = Engine(figure, path="straight")
    except PodaError:  # no default walk (a figure made for a test, a one-legged rig): the minimum
        return np.full(figure.n_joints, DERIVED_MIN_NO_LOAD_SPEED_RAD_S)
    q = np.array([f.q for f in eng.run(3 * eng.gait.period_s)])
    peak = np.abs(np.diff(q, axis=0)).max(axis=0) * eng.rate_hz if len(q) > 1 else np.zeros(figure.n_joints)
    return np.maximum(margin * peak, DERIVED_MIN_NO_LOAD_SPEED_RAD_S)


def _descends(parent: np.ndarray, b: int, ancestor: int) -> bool:
    while b > 0:
        if b == ancestor:
            return True
        b = int(parent[b])
    return False


def actuators_for(figure, compile_model, servo: str | None = None, rig=None,
                  gain_scale: float = 1.0, d_gain_s: float = 0.0) -> list[Actuator]:
    """(n_joints,) the actuators of `figure`'s joints, in joint order (module doc for the order of
    precedence). `servo` a profile for every joint; `rig` a poda_hw.bridge.rig.Rig driving the figure;
    `compile_model` as derived_torques_nm's (used only when some joint's actuator is derived);
    `gain_scale` multiplies every P gain; `d_gain_s` gives every actuator a D gain of that many
    seconds × its P gain (`Actuator.with_d_gain`; 0: none)."""
    from ..figure.model import ActuatorSpec
    n = figure.n_joints
    spec = figure.actuators if figure.actuators is not None else ActuatorSpec.none(n)
    out: list[Actuator | None] = [None] * n
    if servo is not None:
        out = [Actuator.of_profile(profile(servo, "--servo"))] * n
    if rig is not None and servo is None:
        for rj in rig.joints:
            out[rj.index] = Actuator.of_profile(profile(rj.model.name, f"{rig.path}: joint {rj.name}"))
    where = f"{figure.source or figure.name}: [actuators]"
    for j in range(n):
        if out[j] is not None:
            continue
        if spec.servo[j]:
            out[j] = Actuator.of_profile(profile(spec.servo[j], where))
        elif np.isfinite(spec.stall_torque_nm[j]):
            out[j] = Actuator.sized(float(spec.stall_torque_nm[j]), float(spec.no_load_speed_rad_s[j]), "declared")
    if any(a is None for a in out):
        torque = derived_torques_nm(figure, spec.margin, compile_model)
        speed = derived_speeds_rad_s(figure, spec.margin)
        out = [a if a is not None else Actuator.sized(float(torque[j]), float(speed[j]), "derived",
                                                      DERIVED_SATURATION_RAD)
               for j, a in enumerate(out)]
    return [a.with_d_gain(d_gain_s).scaled_gain(gain_scale) for a in out]  # type: ignore[union-attr]
