"""The mhc humanoid loaded in a PyBullet client: joint indices by body, and setting a kinematic pose."""

from __future__ import annotations

import numpy as np
import pybullet as p

from mhc.humanoid import spec
from mhc.humanoid.urdf import sim_urdf_path


def hinge_angle(q: np.ndarray) -> np.ndarray:
    """Angles (rad) of hinge local rotations q (..., 4) xyzw about the hinge axis (their twist), shape (...)."""
    return 2.0 * np.arctan2(q[..., :3] @ np.asarray(spec.HINGE_AXIS), q[..., 3])


class BulletHumanoid:
    """The simulation model in `client`; link frames are at the joints, as in the spec."""

    def __init__(self, client: int, fixed_base: bool = False, inertia_scale: float = 1.0):
        self.client = client
        # Our inertias come from the exact shapes; without the flag Bullet would recompute them from bounding boxes.
        flags = p.URDF_MAINTAIN_LINK_ORDER | p.URDF_USE_INERTIA_FROM_FILE
        self.id = p.loadURDF(
            str(sim_urdf_path(inertia_scale)), useFixedBase=fixed_base, flags=flags, physicsClientId=client
        )
        self.base_com = np.asarray(p.getDynamicsInfo(self.id, -1, physicsClientId=client)[3])
        self.joint_of_body: dict[int, int] = {}
        self.kind_of_body: dict[int, int] = {}
        for j in range(p.getNumJoints(self.id, physicsClientId=client)):
            info = p.getJointInfo(self.id, j, physicsClientId=client)
            body = spec.body_index(info[12].decode())
            self.joint_of_body[body] = j
            self.kind_of_body[body] = info[2]
        self.body_of_link = {j: b for b, j in self.joint_of_body.items()}

    def set_pose(self, root_pos: np.ndarray, root_quat: np.ndarray, joint_quat: np.ndarray) -> None:
        """Place the humanoid at root_pos (3,), root_quat (4,) xyzw, local rotations (J, 4); velocities zero."""
        rot = np.asarray(p.getMatrixFromQuaternion(root_quat.tolist())).reshape(3, 3)
        # PyBullet places the base by its inertial frame, which sits at the pelvis COM.
        base = np.asarray(root_pos) + rot @ self.base_com
        p.resetBasePositionAndOrientation(self.id, base.tolist(), root_quat.tolist(), physicsClientId=self.client)
        for body, joint in self.joint_of_body.items():
            kind = self.kind_of_body[body]
            if kind == p.JOINT_SPHERICAL:
                p.resetJointStateMultiDof(self.id, joint, joint_quat[body].tolist(), physicsClientId=self.client)
            elif kind == p.JOINT_REVOLUTE:
                p.resetJointState(self.id, joint, float(hinge_angle(joint_quat[body])), physicsClientId=self.client)

    def link_frame_orientations(self) -> np.ndarray:
        """World orientations (J, 4) xyzw of every body's link frame."""
        out = np.zeros((spec.NUM_BODIES, 4))
        out[0] = p.getBasePositionAndOrientation(self.id, physicsClientId=self.client)[1]
        for body, joint in self.joint_of_body.items():
            out[body] = p.getLinkState(self.id, joint, physicsClientId=self.client)[5]
        return out

    def link_frame_positions(self) -> np.ndarray:
        """World positions (J, 3) of every body's link frame (the pelvis: the base link frame)."""
        out = np.zeros((spec.NUM_BODIES, 3))
        pos, orn = p.getBasePositionAndOrientation(self.id, physicsClientId=self.client)
        rot = np.asarray(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        out[0] = np.asarray(pos) - rot @ self.base_com
        for body, joint in self.joint_of_body.items():
            out[body] = p.getLinkState(self.id, joint, physicsClientId=self.client)[4]
        return out
