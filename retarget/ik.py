"""Inverse kinematics onto the mhc humanoid: fit root pose and the 28 DoF to target body positions, all frames at once.

Ball joints are optimised as rotation vectors (no gimbal lock, unlike Euler triples) through the batched FK of
`mhc.kinematics`, which the tests check against pytorch-kinematics on the URDF. Hinges get a soft limit
penalty so knees and elbows bend the human way; small DoF and smoothness terms settle what positions leave free
(e.g. the twist of a straight arm).

The fit weighs bone directions above absolute positions: a source joint rarely sits where ours does (CMU's Spine1 is
higher than our abdomen joint), and matching directions keeps the pose's shape whatever the bone lengths, while
the position term keeps the root trajectory and the end effectors where the source put them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mhc.humanoid import spec
from mhc.kinematics import body_offsets, dof_index_groups, dof_to_joint_quat, forward_kinematics
from mhc.rotations import exp_map_to_quat, matrix_to_quat, quat_mul, quat_rotate


@dataclass
class IkResult:
    """root_pos (T, 3), root_quat (T, 4) xyzw, dof_pos (T, D), and the mean / max body error in metres."""

    root_pos: torch.Tensor
    root_quat: torch.Tensor
    dof_pos: torch.Tensor
    mean_error: float
    max_error: float


def initial_root_quat(body_targets: torch.Tensor) -> torch.Tensor:
    """Root rotations (T, 4) facing the way the targets (T, J, 3) face: y = left hip - right hip, z = up the spine."""
    left = body_targets[:, spec.body_index("left_thigh")] - body_targets[:, spec.body_index("right_thigh")]
    up = body_targets[:, spec.body_index("torso")] - body_targets[:, spec.body_index("pelvis")]
    y = left / left.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    z = up - (up * y).sum(-1, keepdim=True) * y
    z = z / z.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return matrix_to_quat(torch.stack((torch.cross(y, z, dim=-1), y, z), dim=-1))


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def _hinge_limits() -> tuple[list[int], torch.Tensor, torch.Tensor]:
    _, _, _, hinge_dofs = dof_index_groups()
    hinges = [j for j in spec.actuated_joints() if j.kind == "hinge"]
    return hinge_dofs, torch.tensor([j.lower[0] for j in hinges]), torch.tensor([j.upper[0] for j in hinges])


def solve_ik(
    body_targets: torch.Tensor,
    body_weights: torch.Tensor,
    point_targets: torch.Tensor | None = None,
    point_bodies: list[int] | None = None,
    point_offsets: torch.Tensor | None = None,
    point_weights: torch.Tensor | None = None,
    iterations: int = 300,
    lr: float = 0.05,
    position_weight: float = 0.2,
) -> IkResult:
    """Fit the humanoid to body_targets (T, J, 3) with weights (J,), plus optional point targets (T, P, 3)."""
    num_frames = body_targets.shape[0]
    root_init = initial_root_quat(body_targets)
    root_pos = body_targets[:, 0].clone().requires_grad_(True)
    root_delta = torch.zeros(num_frames, 3, requires_grad=True)
    dof = torch.zeros(num_frames, spec.NUM_DOFS, requires_grad=True)
    hinge_dofs, lower, upper = _hinge_limits()
    optimiser = torch.optim.Adam([root_pos, root_delta, dof], lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, iterations, eta_min=lr * 0.02)
    total_weight = (
        body_weights.sum() + spec.NUM_BODIES + 2 * (point_weights.sum() if point_weights is not None else 0.0)
    )

    parents = list(spec.PARENTS[1:])
    bone_length = body_offsets().norm(dim=-1)[1:]
    target_dirs = _unit(body_targets[:, 1:] - body_targets[:, parents])
    if point_targets is not None:
        point_dirs = _unit(point_targets - body_targets[:, point_bodies])

    def pose_errors():
        root_quat = quat_mul(exp_map_to_quat(root_delta), root_init)
        body_pos, body_quat = forward_kinematics(root_pos, root_quat, dof_to_joint_quat(dof))
        pos_err = (body_pos - body_targets).square().sum(-1) * body_weights
        dir_err = (_unit(body_pos[:, 1:] - body_pos[:, parents]) - target_dirs).square().sum(-1) * bone_length**2
        errors = [position_weight * pos_err, dir_err]
        if point_targets is not None:
            offsets = quat_rotate(body_quat[:, point_bodies], point_offsets.expand(num_frames, -1, -1))
            pts = body_pos[:, point_bodies] + offsets
            errors.append(position_weight * (pts - point_targets).square().sum(-1) * point_weights)
            errors.append(
                (_unit(offsets) - point_dirs).square().sum(-1) * point_offsets.norm(dim=-1) ** 2 * point_weights
            )
        return torch.cat(errors, dim=1), body_pos, root_quat

    for _ in range(iterations):
        optimiser.zero_grad()
        sq_err, _, _ = pose_errors()
        hinge = dof[:, hinge_dofs]
        limit = (lower - hinge).clamp_min(0).square().sum() + (hinge - upper).clamp_min(0).square().sum()
        smooth = (dof[1:] - dof[:-1]).square().sum() if num_frames > 1 else dof.sum() * 0
        loss = sq_err.sum() / total_weight + 1e-4 * dof.square().sum() + 10.0 * limit + 1e-3 * smooth
        (loss / num_frames).backward()
        optimiser.step()
        schedule.step()
    with torch.no_grad():
        _, body_pos, root_quat = pose_errors()
        err = (body_pos - body_targets).norm(dim=-1)[:, body_weights > 0]
        return IkResult(root_pos.detach(), root_quat, dof.detach().clone(), float(err.mean()), float(err.max()))
