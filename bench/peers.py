"""The same legs in the peer libraries (the optional extra `bench`): pinocchio, roboticstoolbox-python,
ikpy — each built from the figure's DH chains, so that they compute the same feet and Jacobians.

A DH joint ^{i−1}T_i = Rz(θ₀ + q)·Tz(d)·Tx(a)·Rx(α) = Rz(q)·C_i with C_i = link_transform(a, α, d, θ₀)
(a prismatic joint: Tz(q)·C_i). So leg joint i is a z-axis joint placed at C_{i−1} (C₀ = the hip
`base`), and the foot is a fixed frame at C_n on the last joint — the form every URDF-style library
takes. Legs are rooted at the world, i.e. in their section frames.
"""

from __future__ import annotations

import numpy as np

from poda_hw.limb.ik import step_batch
from poda_hw.limb.kinematics import link_transform


def placements(chain) -> list[np.ndarray]:
    """[C₀ … C_n] (4, 4): the hip, then each DH row at zero joint value."""
    return [chain.base] + [link_transform(*row) for row in chain.dh]


def _rpy(R) -> np.ndarray:
    """Roll, pitch, yaw with R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), np.arcsin(-np.clip(R[2, 0], -1, 1)), np.arctan2(R[1, 0], R[0, 0])])


class PinocchioLegs:
    """One pinocchio tree model with every leg a branch from the universe; `step` is pinocchio's best
    Python path: one computeJointJacobians (which also places every joint), the feet frames, the
    (3, n) blocks stacked, and one batched NumPy solve of eq. 6 (`ik.step_batch`)."""

    name = "pinocchio"

    def __init__(self, legs, joint_index):
        import pinocchio as pin
        self.pin = pin
        self.model = pin.Model()
        self.feet_id, self.cols = [], []
        for c in legs:
            parent = 0
            C = placements(c)
            start = self.model.nv
            for i in range(c.n):
                jm = pin.JointModelPZ() if c.prismatic[i] else pin.JointModelRZ()
                parent = self.model.addJoint(parent, jm, pin.SE3(C[i][:3, :3], C[i][:3, 3]), f"{c.name}_{i}")
            self.feet_id.append(self.model.addFrame(
                pin.Frame(f"{c.name}_foot", parent, pin.SE3(C[-1][:3, :3], C[-1][:3, 3]), pin.FrameType.OP_FRAME)))
            self.cols.append(np.arange(start, start + c.n))
        self.data = self.model.createData()
        self.joint_index = joint_index                  # (L, n) figure indices of the legs' joints
        self.frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def kinematics(self, q_fig):
        """(feet (L, 3), Jacobians (L, 3, n)) at the figure's joint vector."""
        pin, m, d = self.pin, self.model, self.data
        pin.computeJointJacobians(m, d, q_fig[self.joint_index].ravel())
        pin.updateFramePlacements(m, d)
        feet = np.array([d.oMf[f].translation for f in self.feet_id])
        J = np.array([pin.getFrameJacobian(m, d, f, self.frame)[:3, cols] for f, cols in zip(self.feet_id, self.cols)])
        return feet, J

    def step(self, q_fig, targets, solver_arrays):
        """Eq. 6 with ik_step's damping and limit rules (ik.step_batch)."""
        feet, J = self.kinematics(q_fig)
        ql = q_fig[self.joint_index]
        dq = step_batch(J, ql, targets - feet, *solver_arrays)[0]
        out = q_fig.copy()
        out[self.joint_index] = ql + dq
        return out

    def step_minimal(self, q_fig, targets, centers, gains):
        """Eq. 6 at its leanest: Δθ = J⁺Δx + (I − J⁺J)z with J⁺ = Jᵀ(JJᵀ)⁻¹, one batched solve, no
        damping and no limits — the same answer while no leg is near a singularity or a limit."""
        feet, J = self.kinematics(q_fig)
        ql = q_fig[self.joint_index]
        z = -gains * (ql - centers)
        Jt = J.swapaxes(1, 2)
        v = targets - feet - (J @ z[..., None])[..., 0]
        out = q_fig.copy()
        out[self.joint_index] = ql + z + (Jt @ np.linalg.solve(J @ Jt, v[..., None]))[..., 0]
        return out


class RtbLegs:
    """roboticstoolbox-python: one cached ETS per leg (the C-backed fkine / jacob0 / ik_LM)."""

    name = "roboticstoolbox"

    def __init__(self, legs):
        import roboticstoolbox as rtb
        self.ets = []
        for c in legs:
            C = placements(c)
            items = []
            for i in range(c.n):
                items.append(rtb.ET.SE3(C[i]))
                lim = [c.lower[i], c.upper[i]]
                items.append(rtb.ET.tz(qlim=lim) if c.prismatic[i] else rtb.ET.Rz(qlim=lim))
            items.append(rtb.ET.SE3(C[-1]))
            self.ets.append(rtb.ETS(items))

    def kinematics(self, qs):
        feet = np.array([np.asarray(e.fkine(q))[:3, 3] for e, q in zip(self.ets, qs)])
        J = np.array([e.jacob0(q)[:3] for e, q in zip(self.ets, qs)])
        return feet, J

    def solve(self, qs, targets, tol=1e-10):
        """Each leg by ik_LM from its q (position only: mask 1, 1, 1, 0, 0, 0)."""
        out = []
        mask = np.array([1.0, 1, 1, 0, 0, 0])
        for e, q, t in zip(self.ets, qs, targets):
            T = np.eye(4)
            T[:3, 3] = t
            out.append(e.ik_LM(T, q0=q, mask=mask, tol=tol, ilimit=100, slimit=1)[0])
        return np.array(out)


class IkpyLegs:
    """ikpy: one Chain per leg of URDF-style links (origin C_{i−1}, axis z), the foot a fixed link."""

    name = "ikpy"

    def __init__(self, legs):
        import warnings

        from ikpy.chain import Chain
        from ikpy.link import OriginLink, URDFLink
        self.chains = []
        for c in legs:
            C = placements(c)
            links = [OriginLink()]
            for i in range(c.n):
                kind = (dict(translation=[0, 0, 1], joint_type="prismatic") if c.prismatic[i]
                        else dict(rotation=[0, 0, 1]))
                links.append(URDFLink(f"j{i}", C[i][:3, 3], _rpy(C[i][:3, :3]), bounds=(c.lower[i], c.upper[i]),
                                      **kind))
            links.append(URDFLink("foot", C[-1][:3, 3], _rpy(C[-1][:3, :3]), joint_type="fixed"))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.chains.append(Chain(links, active_links_mask=[False] + [True] * c.n + [False]))

    def feet(self, qs):
        return np.array([ch.forward_kinematics(np.r_[0.0, q, 0.0])[:3, 3] for ch, q in zip(self.chains, qs)])

    def solve(self, qs, targets):
        return np.array([ch.inverse_kinematics(t, initial_position=np.r_[0.0, q, 0.0])[1:-1]
                         for ch, t, q in zip(self.chains, targets, qs)])
