"""FK against two independent references: pytorch-kinematics on the URDF, and PyBullet's link frames."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import pytorch_kinematics as pk
import torch
import yourdfpy

from mhc import kinematics as K
from mhc.humanoid import spec
from mhc.humanoid.urdf import build_kinematic_urdf, kinematic_urdf_path, sim_urdf_path
from mhc.rotations import quat_normalize, quat_rotate
from mhc.sim.humanoid import BulletHumanoid


def _random_pose(batch: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    dof = (torch.rand(batch, spec.NUM_DOFS, generator=g, dtype=torch.float64) * 2 - 1) * 1.7  # |rotvec| < π
    root_pos = torch.randn(batch, 3, generator=g, dtype=torch.float64)
    root_quat = quat_normalize(torch.randn(batch, 4, generator=g, dtype=torch.float64))
    return root_pos, root_quat, dof


def _urdf_world_positions(root_pos, root_quat, dof) -> torch.Tensor:
    """Body positions (B, J, 3) by pytorch-kinematics on the kinematic URDF, placed at the root pose."""
    chain = pk.build_chain_from_urdf(build_kinematic_urdf()).to(dtype=torch.float64)
    assert chain.get_joint_parameter_names() == list(spec.dof_names())
    frames = chain.forward_kinematics(K.dof_to_urdf_angles(dof))
    local = torch.stack([frames[b].get_matrix()[:, :3, 3] for b in spec.BODY_NAMES], dim=1)
    return root_pos[:, None] + quat_rotate(root_quat[:, None].expand(-1, spec.NUM_BODIES, -1), local)


def _bullet_link_frames(root_pos, root_quat, joint_quat) -> tuple[np.ndarray, np.ndarray]:
    """Link-frame positions (B, J, 3) and orientations (B, J, 4) of the PyBullet model posed at each row."""
    client = p.connect(p.DIRECT)
    try:
        humanoid = BulletHumanoid(client)
        positions, orientations = [], []
        for i in range(len(root_pos)):
            humanoid.set_pose(root_pos[i].numpy(), root_quat[i].numpy(), joint_quat[i].numpy())
            positions.append(humanoid.link_frame_positions())
            orientations.append(humanoid.link_frame_orientations())
        return np.stack(positions), np.stack(orientations)
    finally:
        p.disconnect(client)


def test_fk_matches_pytorch_kinematics_on_the_urdf():
    root_pos, root_quat, dof = _random_pose(64, seed=1)
    ours, _ = K.forward_kinematics(root_pos, root_quat, K.dof_to_joint_quat(dof))
    assert (ours - _urdf_world_positions(root_pos, root_quat, dof)).abs().max() < 1e-4


def test_fk_matches_pybullet_link_frames_of_the_sim_model():
    root_pos, root_quat, dof = _random_pose(16, seed=2)
    joint_quat = K.dof_to_joint_quat(dof)
    ours, ours_rot = K.forward_kinematics(root_pos, root_quat, joint_quat)
    positions, orientations = _bullet_link_frames(root_pos, root_quat, joint_quat)
    assert np.abs(positions - ours.numpy()).max() < 1e-4
    assert np.abs((orientations * ours_rot.numpy()).sum(-1)).min() > 1 - 1e-6  # equal up to the quaternion sign


def test_sim_model_has_spherical_joints_and_the_spec_masses():
    client = p.connect(p.DIRECT)
    try:
        humanoid = BulletHumanoid(client)
        kinds = {spec.BODY_NAMES[b]: k for b, k in humanoid.kind_of_body.items()}
        assert kinds["torso"] == p.JOINT_SPHERICAL and kinds["right_shin"] == p.JOINT_REVOLUTE
        assert kinds["right_hand"] == p.JOINT_FIXED
        masses = [p.getDynamicsInfo(humanoid.id, -1, physicsClientId=client)[0]]
        masses += [
            p.getDynamicsInfo(humanoid.id, j, physicsClientId=client)[0]
            for j in sorted(humanoid.joint_of_body.values())
        ]
        assert sum(masses) == pytest.approx(spec.total_mass(), rel=1e-6)
    finally:
        p.disconnect(client)


def test_kinematic_urdf_loads_in_yourdfpy_with_only_standard_shapes():
    robot = yourdfpy.URDF.load(str(kinematic_urdf_path()))
    assert robot.actuated_joint_names == list(spec.dof_names())
    kinds = {type(g).__name__ for link in robot.robot.links for c in link.collisions for g in [c.geometry]}
    shapes = {name for c in robot.robot.links for col in c.collisions
              for name in ("box", "cylinder", "sphere", "mesh", "capsule") if getattr(col.geometry, name, None) is not None}  # fmt: skip
    assert kinds == {"Geometry"} and shapes == {"box", "cylinder", "sphere"}
    assert "capsule" in sim_urdf_path().read_text() and "spherical" in sim_urdf_path().read_text()


def test_dof_round_trips_through_quaternions_and_urdf_angles():
    _, _, dof = _random_pose(256, seed=3)
    assert (K.joint_quat_to_dof(K.dof_to_joint_quat(dof)) - dof).abs().max() < 1e-9
    assert (K.urdf_angles_to_dof(K.dof_to_urdf_angles(dof)) - dof).abs().max() < 1e-9


def test_zero_pose_places_bodies_at_summed_offsets():
    """Hand-computed: at the zero pose every body sits at the sum of the offsets down its chain."""
    pos, _ = K.forward_kinematics(
        torch.zeros(1, 3), torch.tensor([[0.0, 0, 0, 1]]), K.dof_to_joint_quat(torch.zeros(1, 28))
    )
    right_hand = np.array([-0.02405, -0.18311, 0.236151 + 0.2435 - 0.274788 - 0.258947])
    left_foot = np.array([0.0, 0.084887, -0.421546 - 0.40987])
    assert np.allclose(pos[0, spec.body_index("right_hand")].numpy(), right_hand, atol=1e-6)
    assert np.allclose(pos[0, spec.body_index("left_foot")].numpy(), left_foot, atol=1e-6)


def test_lowest_geometry_height_of_the_zero_pose():
    """Hand-computed: standing at the zero pose, the foot box bottom is 0.0225 + 0.0275 below the ankle."""
    pos, quat = K.forward_kinematics(
        torch.zeros(1, 3), torch.tensor([[0.0, 0, 0, 1]]), K.dof_to_joint_quat(torch.zeros(1, 28))
    )
    expected = -(0.421546 + 0.40987) - 0.0225 - 0.0275
    assert K.lowest_geometry_height(pos, quat).item() == pytest.approx(expected, abs=1e-6)


def test_pytorch_kinematics_on_the_urdf_matches_pybullet_on_the_sim_model():
    """The two models agree directly: revolute-triple URDF (pytorch-kinematics) vs spherical joints (PyBullet)."""
    root_pos, root_quat, dof = _random_pose(8, seed=4)
    positions, _ = _bullet_link_frames(root_pos, root_quat, K.dof_to_joint_quat(dof))
    assert np.abs(positions - _urdf_world_positions(root_pos, root_quat, dof).numpy()).max() < 1e-4
