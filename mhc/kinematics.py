"""Batched forward kinematics of the mhc humanoid in torch: the hot-path FK, tested against pytorch-kinematics.

Shapes: B batch, J=15 bodies, D=28 DoF. Quaternions are xyzw.

DoF convention (the 28-vector): a ball joint's 3 values are the rotation vector (exp map) of its local rotation;
a hinge's value is its angle about +y. `dof_to_urdf_angles` gives the angles of the kinematic URDF's revolute
triples (intrinsic xyz Euler), which reproduce the same rotation exactly.
"""

from __future__ import annotations

from functools import lru_cache

import torch

from mhc.humanoid import spec
from mhc.rotations import (
    exp_map_to_quat,
    quat_from_axis_angle,
    quat_from_euler_xyz,
    quat_identity,
    quat_mul,
    quat_rotate,
    quat_to_euler_xyz,
    quat_to_exp_map,
    quat_twist_angle,
)


@lru_cache(maxsize=None)
def _tree_levels() -> tuple[tuple[int, ...], ...]:
    """Bodies grouped by depth in the tree (root excluded), so FK runs one batched step per level."""
    depth = [0] * spec.NUM_BODIES
    for j in range(1, spec.NUM_BODIES):
        depth[j] = depth[spec.PARENTS[j]] + 1
    return tuple(tuple(j for j in range(spec.NUM_BODIES) if depth[j] == d) for d in range(1, max(depth) + 1))


@lru_cache(maxsize=None)
def _dof_slots() -> tuple[tuple[int, str, int], ...]:
    """(body index, joint kind, first DoF index) for each actuated joint, in DoF order."""
    slots, start = [], 0
    for joint in spec.actuated_joints():
        slots.append((spec.body_index(joint.body), joint.kind, start))
        start += joint.num_dofs
    return tuple(slots)


@lru_cache(maxsize=None)
def dof_index_groups() -> tuple[list[int], list[list[int]], list[int], list[int]]:
    """(ball-joint bodies, their DoF index triples, hinge bodies, their DoF indices)."""
    ball_bodies, ball_dofs, hinge_bodies, hinge_dofs = [], [], [], []
    for body, kind, start in _dof_slots():
        if kind == "ball":
            ball_bodies.append(body)
            ball_dofs.append([start, start + 1, start + 2])
        else:
            hinge_bodies.append(body)
            hinge_dofs.append(start)
    return ball_bodies, ball_dofs, hinge_bodies, hinge_dofs


def body_offsets(dtype: torch.dtype = torch.float32, device: torch.device | None = None) -> torch.Tensor:
    """Joint offsets (J, 3) of each body in its parent's frame."""
    return torch.tensor(spec.OFFSETS, dtype=dtype, device=device)


def dof_to_joint_quat(dof_pos: torch.Tensor) -> torch.Tensor:
    """Local body rotations (..., J, 4) from DoF positions (..., D); pelvis and hands get the identity."""
    ball_bodies, ball_dofs, hinge_bodies, hinge_dofs = dof_index_groups()
    quat = quat_identity((*dof_pos.shape[:-1], spec.NUM_BODIES), dtype=dof_pos.dtype, device=dof_pos.device)
    quat[..., ball_bodies, :] = exp_map_to_quat(dof_pos[..., ball_dofs])
    axis = torch.tensor(spec.HINGE_AXIS, dtype=dof_pos.dtype, device=dof_pos.device)
    quat[..., hinge_bodies, :] = quat_from_axis_angle(axis.expand(len(hinge_bodies), 3), dof_pos[..., hinge_dofs])
    return quat


def joint_quat_to_dof(joint_quat: torch.Tensor) -> torch.Tensor:
    """DoF positions (..., D) from local body rotations (..., J, 4).

    Ball joints convert exactly; a hinge keeps the twist of its rotation about +y (exact when the rotation is a
    pure y rotation, the closest hinge angle otherwise).
    """
    ball_bodies, ball_dofs, hinge_bodies, hinge_dofs = dof_index_groups()
    dof = torch.zeros(*joint_quat.shape[:-2], spec.NUM_DOFS, dtype=joint_quat.dtype, device=joint_quat.device)
    dof[..., ball_dofs] = quat_to_exp_map(joint_quat[..., ball_bodies, :])
    axis = torch.tensor(spec.HINGE_AXIS, dtype=joint_quat.dtype, device=joint_quat.device)
    angle = quat_twist_angle(joint_quat[..., hinge_bodies, :], axis)
    dof[..., hinge_dofs] = torch.remainder(angle + torch.pi, 2 * torch.pi) - torch.pi
    return dof


def dof_to_urdf_angles(dof_pos: torch.Tensor) -> torch.Tensor:
    """Angles (..., D) of the kinematic URDF's joints (ball joint = revolute x, y, z) for DoF positions (..., D)."""
    ball_bodies, ball_dofs, _, _ = dof_index_groups()
    angles = dof_pos.clone()
    angles[..., ball_dofs] = quat_to_euler_xyz(exp_map_to_quat(dof_pos[..., ball_dofs]))
    return angles


def urdf_angles_to_dof(angles: torch.Tensor) -> torch.Tensor:
    """DoF positions (..., D) from the kinematic URDF's joint angles (..., D)."""
    ball_bodies, ball_dofs, _, _ = dof_index_groups()
    dof = angles.clone()
    dof[..., ball_dofs] = quat_to_exp_map(quat_from_euler_xyz(angles[..., ball_dofs]))
    return dof


def forward_kinematics(
    root_pos: torch.Tensor, root_quat: torch.Tensor, joint_quat: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Global body positions (B, J, 3) and rotations (B, J, 4).

    root_pos (B, 3), root_quat (B, 4) xyzw: the pelvis frame in the world. joint_quat (B, J, 4): each body's
    rotation relative to its parent (the pelvis entry is ignored). Any leading batch shape works.
    """
    batch = root_pos.shape[:-1]
    offsets = body_offsets(root_pos.dtype, root_pos.device)
    parents = torch.tensor(spec.PARENTS)
    pos_t = torch.empty(*batch, spec.NUM_BODIES, 3, dtype=root_pos.dtype, device=root_pos.device)
    rot_t = torch.empty(*batch, spec.NUM_BODIES, 4, dtype=root_pos.dtype, device=root_pos.device)
    pos_t[..., 0, :] = root_pos
    rot_t[..., 0, :] = root_quat
    for level in _tree_levels():
        idx = list(level)
        par = parents[idx].tolist()
        parent_rot = rot_t[..., par, :]
        pos_t[..., idx, :] = pos_t[..., par, :] + quat_rotate(parent_rot, offsets[idx].expand(*batch, len(idx), 3))
        rot_t[..., idx, :] = quat_mul(parent_rot, joint_quat[..., idx, :])
    return pos_t, rot_t


@lru_cache(maxsize=None)
def _support_points() -> tuple[tuple[int, ...], tuple[tuple[float, float, float], ...], tuple[float, ...]]:
    """Every collision shape as points with a radius: sphere = centre, capsule = its two ends, box = 8 corners."""
    bodies, points, radii = [], [], []
    for g in spec.GEOMS:
        b = spec.body_index(g.body)
        if g.kind == "sphere":
            pts, r = [g.a], g.radius
        elif g.kind == "capsule":
            pts, r = [g.a, g.b], g.radius
        else:
            pts = [tuple(c + s * h for c, s, h in zip(g.a, signs, g.half)) for signs in _corner_signs()]
            r = 0.0
        bodies += [b] * len(pts)
        points += pts
        radii += [r] * len(pts)
    return tuple(bodies), tuple(points), tuple(radii)


def _corner_signs():
    return [(sx, sy, sz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]


def lowest_geometry_height(body_pos: torch.Tensor, body_quat: torch.Tensor) -> torch.Tensor:
    """Height (...) of the lowest point of the collision geometry, from body poses (..., J, 3) and (..., J, 4)."""
    bodies, points, radii = _support_points()
    pts = torch.tensor(points, dtype=body_pos.dtype, device=body_pos.device)
    rad = torch.tensor(radii, dtype=body_pos.dtype, device=body_pos.device)
    world = body_pos[..., bodies, :] + quat_rotate(body_quat[..., bodies, :], pts.expand(*body_pos.shape[:-2], -1, 3))
    return (world[..., 2] - rad).min(dim=-1).values
