"""The MJCF generated from a figure: it loads, its frames are the figure's DH frames, its names and
physical quantities are the figure's."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError
from poda_hw.figure.loader import shipped_figures
from poda_hw.limb.kinematics import pose
from poda_hw.sim.actuators import SERVOS
from poda_hw.sim.mjcf import Layout, ModelOptions, build_model, figure_mjcf, mat2quat
from tests.conftest import needs

pytestmark = pytest.mark.sim
mujoco = needs("sim")

FIGURES = [p.stem for p in shipped_figures()]


def random_q(fig, rng):
    lo = np.where(np.isfinite(fig.lower), fig.lower, -1.0)
    hi = np.where(np.isfinite(fig.upper), fig.upper, 1.0)
    return rng.uniform(lo, hi)


@pytest.mark.parametrize("name", FIGURES)
def test_every_shipped_figure_loads_with_its_joints_feet_and_actuators(name):
    fig = load_figure(name)
    m = build_model(fig)
    assert m.nu == fig.n_joints
    assert m.nq == fig.n_joints + 7                       # the free root + one per joint
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, m.njnt)]
    assert sorted(names) == sorted(fig.joint_names)       # tree order may differ from figure order
    actuators = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(m.nu)]
    assert actuators == fig.joint_names                   # ctrl is in figure order
    lay = Layout(m, fig)
    assert (lay.feet_site >= 0).all() and len(lay.feet_site) == len(fig.legs)
    assert (lay.feet_geom >= 0).all()
    # limits: the figure's, in radians
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in fig.joint_names]
    assert np.allclose(m.jnt_range[jid, 0], fig.lower) and np.allclose(m.jnt_range[jid, 1], fig.upper)


@pytest.mark.parametrize("name", FIGURES)
def test_foot_sites_sit_where_forward_kinematics_puts_them(name):
    """At random joint angles and a random root pose, every foot site in the root's frame is the
    engine's FK foot position (≤ 1e-6 m); so is every section's pose."""
    fig = load_figure(name)
    m = build_model(fig)
    d = mujoco.MjData(m)
    lay = Layout(m, fig)
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = random_q(fig, rng)
        d.qpos[lay.qpos] = q
        d.qpos[:3] = rng.normal(size=3)
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        mujoco.mj_kinematics(m, d)
        R, p = d.xmat[lay.root_body].reshape(3, 3), d.xpos[lay.root_body]
        feet_in_body = (d.site_xpos[lay.feet_site] - p) @ R
        assert np.abs(feet_in_body - fig.feet_in_body(q)).max() <= 1e-6
        for sec, T in fig.section_poses(q).items():
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, sec)
            assert np.abs((d.xpos[b] - p) @ R - T[:3, 3]).max() <= 1e-6
            assert np.abs(R.T @ d.xmat[b].reshape(3, 3) - T[:3, :3]).max() <= 1e-6


def test_joint_axes_are_the_dh_z_axes_and_bodies_the_dh_frames():
    """Each joint turns about its parent DH frame's z axis through that frame's origin."""
    fig = load_figure("servo_quadruped")
    m = build_model(fig)
    d = mujoco.MjData(m)
    lay = Layout(m, fig)
    q = random_q(fig, np.random.default_rng(1))
    d.qpos[lay.qpos] = q
    d.qpos[3:7] = [1, 0, 0, 0]
    mujoco.mj_kinematics(m, d)
    c = fig.legs[0]
    F = c.frames(fig.q_of(q, c.name))                     # (n + 1, 4, 4) in the body frame
    for i, jname in enumerate(c.joint_names):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{c.name}.{jname}")
        assert np.allclose(d.xaxis[j], F[i, :3, 2], atol=1e-9)
        assert np.allclose(d.xanchor[j] - d.xpos[lay.root_body], F[i, :3, 3], atol=1e-9)


def test_a_prismatic_joint_becomes_a_slide_along_the_dh_z_axis():
    from poda_hw.figure.model import Figure, Section
    from poda_hw.limb.kinematics import Chain
    leg = Chain([[0.0, 0.0, 0.05, 0.0], [0.1, 0.0, 0.0, 0.0]], "PR", pose(rpy=(np.pi, 0, 0)), name="leg",
                joint_names=["slide", "turn"], lower=[-0.02, -1], upper=[0.02, 1], parent="body",
                reference_in_parent=[0.1, 0, -0.05])
    fig = Figure("slider", [Section("body", 1.0, np.array([0.2, 0.1, 0.05]))], [leg])
    m = build_model(fig)
    d = mujoco.MjData(m)
    lay = Layout(m, fig)
    assert m.jnt_type[1] == mujoco.mjtJoint.mjJNT_SLIDE
    for q in ([0.013, 0.4], [-0.02, -0.9]):
        d.qpos[lay.qpos] = q
        d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
        mujoco.mj_kinematics(m, d)
        assert np.allclose(d.site_xpos[lay.feet_site[0]], fig.feet_in_body(np.array(q))[0], atol=1e-9)


def test_sections_are_boxes_with_the_figures_masses():
    fig = load_figure("poda_quadruped")
    m = build_model(fig)
    for s in fig.sections:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, s.name)
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        assert np.allclose(m.geom_size[g], 0.5 * s.size_m)
        b = m.geom_bodyid[g]
        assert m.body_mass[b] == pytest.approx(s.mass_kg)
        # uniform box: I_xx = m (y² + z²) / 12
        x, y, z = s.size_m
        assert m.body_inertia[b][0] == pytest.approx(s.mass_kg * (y * y + z * z) / 12, rel=1e-6)
    # the rear section hangs below the spine's last frame (the body tree follows the chain)
    rear = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "rear")
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.body_parentid[rear]) == "spine/18"
    total = sum(s.mass_kg for s in fig.sections) + sum(np.maximum(c.link_mass_kg, 0.002).sum() for c in fig.chains)
    assert m.body_subtreemass[1] == pytest.approx(total + 0.002 * len(fig.legs), rel=1e-9)


def test_actuators_carry_the_servo_profile():
    fig = load_figure("servo_quadruped")
    sts = SERVOS["STS3215"]
    m = build_model(fig, ModelOptions(servo="STS3215", gain_scale=2.0))
    assert np.allclose(m.actuator_gainprm[:, 0], 2.0 * sts.kp_nm_per_rad)
    assert np.allclose(m.actuator_biasprm[:, 1], -2.0 * sts.kp_nm_per_rad)
    assert np.allclose(m.actuator_forcerange, [-sts.stall_torque_nm, sts.stall_torque_nm])
    assert np.allclose(m.dof_damping[6:], sts.stall_torque_nm / sts.no_load_speed_rad_s)
    assert np.allclose(m.dof_armature[6:], sts.armature_kg_m2)
    with pytest.raises(PodaError, match="--servo: no physics profile for servo 'SCS0009'"):
        figure_mjcf(fig, ModelOptions(servo="SCS0009"))


def test_a_d_gain_damps_the_joints_velocity_within_the_torque_limit():
    """`d_gain_s`: kv = d_gain_s · kp on every actuator (with the P gain's scale), inside the position
    actuator, so its torque -kv · q̇ at zero error is clamped to the stall torque like the P term's; at
    0 the model is the servos' own (no kv: the same MJCF text)."""
    fig = load_figure("servo_quadruped")
    sts = SERVOS["STS3215"]
    plain = figure_mjcf(fig, ModelOptions(servo="STS3215"))
    assert figure_mjcf(fig, ModelOptions(servo="STS3215", d_gain_s=0.0)) == plain and " kv=" not in plain
    m = build_model(fig, ModelOptions(servo="STS3215", gain_scale=2.0, d_gain_s=0.03))
    assert np.allclose(m.actuator_biasprm[:, 2], -0.03 * 2.0 * sts.kp_nm_per_rad)
    d = mujoco.MjData(m)
    lay = Layout(m, fig)
    d.ctrl[lay.actuators] = d.qpos[lay.qpos]                    # at the target: no P term
    for v, want in ((0.5, -0.03 * 2.0 * sts.kp_nm_per_rad * 0.5), (200.0, -sts.stall_torque_nm)):
        d.qvel[lay.qvel] = v
        mujoco.mj_forward(m, d)
        assert np.allclose(d.actuator_force[lay.actuators], want)


def test_mat2quat_inverts_mujocos_quat2mat():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, q)
        back = mat2quat(R.reshape(3, 3))
        assert np.allclose(back, q * np.sign(q[0]), atol=1e-12)


def test_export_writes_loadable_mjcf(tmp_path):
    from poda_hw.cli import main
    out = tmp_path / "hexapod.xml"
    assert main(["export", "hexapod", "--mjcf", str(out)]) == 0
    root = ET.parse(out).getroot()
    assert root.tag == "mujoco" and root.get("model") == "hexapod"
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nsite >= 6 and m.nu == 18


def test_a_model_without_a_foot_site_is_refused_not_read_at_the_last_site():
    """A foot without its site was mj_name2id's −1, which indexes the model's last site (the biped's
    soles had none: its derived actuators' levers came from another site)."""
    fig = load_figure("servo_quadruped")
    xml = figure_mjcf(fig).replace(f'<site name="{fig.leg_names[0]}"', '<site name="elsewhere"')
    with pytest.raises(PodaError, match=r"lacks a joint, actuator or foot of the figure \(legs \['front_left'\]\)"):
        Layout(mujoco.MjModel.from_xml_string(xml), fig)
