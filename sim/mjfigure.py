"""A MuJoCo model of a figure with its state: poses in, feet and contacts out, physics by the frame."""

from __future__ import annotations

import numpy as np

from .mj import mujoco
from .mjcf import Layout, ModelOptions, build_model, mat2quat


class MjFigure:
    """A MuJoCo model of a figure with its state: `model`, `data`, `layout` (mjcf.Layout),
    `substeps` physics steps per frame of `frame_dt_s`; its actuators those of `rig` (a
    poda_hw.bridge.rig.Rig driving the figure) where given (sim/actuators.py `actuators_for`)."""

    def __init__(self, figure, options: ModelOptions | None = None, frame_dt_s: float = 0.01, rig=None):
        self.figure = figure
        self.options = options or ModelOptions()
        self.model = build_model(figure, self.options, rig)
        self.data = mujoco.MjData(self.model)
        self.layout = Layout(self.model, figure)
        self.substeps = max(1, int(round(frame_dt_s / self.model.opt.timestep)))

    def set_pose(self, body_in_world: np.ndarray, q: np.ndarray) -> None:
        """Root pose (4, 4) and joint angles (n_joints,), velocities zero, kinematics evaluated."""
        d = self.data
        d.qpos[:3] = body_in_world[:3, 3]
        d.qpos[3:7] = mat2quat(body_in_world[:3, :3])
        d.qpos[self.layout.qpos] = q
        d.qvel[:] = 0.0
        d.ctrl[self.layout.actuators] = q
        mujoco.mj_forward(self.model, d)

    def root_pose(self) -> np.ndarray:
        """(4, 4) the root section's pose in the world."""
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.layout.root_body].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.layout.root_body]
        return T

    def joint_angles(self) -> np.ndarray:
        """(n_joints,) the joints' present positions."""
        return self.data.qpos[self.layout.qpos].copy()

    def feet(self) -> np.ndarray:
        """(n_legs, 3) the foot sites in the world."""
        return self.data.site_xpos[self.layout.feet_site].copy()

    def foot_contacts(self) -> np.ndarray:
        """(n_legs,) bool: the foot (sphere or sole) touches the ground."""
        d, lay = self.data, self.layout
        g = d.contact.geom[: d.ncon]
        other = np.where(g[:, 0] == lay.floor, g[:, 1], np.where(g[:, 1] == lay.floor, g[:, 0], -1))
        return np.isin(lay.feet_geom, other)

    def contact_point_velocity(self) -> np.ndarray:
        """(n_legs, 2) horizontal velocity (m/s) of each foot sphere's lowest material point (zero while
        it rolls without slipping), or of the middle of each sole's bottom face. From the bodies'
        com-based spatial velocities `cvel`."""
        m, d, lay = self.model, self.data, self.layout
        b = lay.feet_body
        w, v = d.cvel[b, :3], d.cvel[b, 3:]
        g = lay.feet_geom
        box = m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        up = np.where(box[:, None], d.geom_xmat[g].reshape(-1, 3, 3)[:, :, 2], [0.0, 0.0, 1.0])
        point = d.geom_xpos[g] - up * np.where(box, m.geom_size[g, 2], m.geom_size[g, 0])[:, None]
        r = point - d.subtree_com[m.body_rootid[b]]
        vel = v + np.stack([w[:, 1] * r[:, 2] - w[:, 2] * r[:, 1], w[:, 2] * r[:, 0] - w[:, 0] * r[:, 2],
                            w[:, 0] * r[:, 1] - w[:, 1] * r[:, 0]], axis=1)
        return vel[:, :2]

    def step_frame(self, q_goal: np.ndarray | None = None, dt_s: float | None = None) -> None:
        """Set the actuators' targets (if given) and advance one frame (or dt_s) of physics."""
        if q_goal is not None:
            self.data.ctrl[self.layout.actuators] = q_goal
        n = self.substeps if dt_s is None else max(1, int(round(dt_s / self.model.opt.timestep)))
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
