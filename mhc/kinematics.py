"""Batched forward kinematics of the mhc humanoid in torch: the hot-path FK, tested against pytorch-kinematics.

Shapes: B batch, J=15 bodies, D=28 DoF. Quaternions are xyzw.

DoF convention (the 28-vector): a ball joint's 3 values are the rotation vector (exp map) of its local rotation;
a hinge's value is its angle about +y. `dof_to_urdf_angles` gives the angles of the kinematic URDF's revolute
triples (intrinsic xyz Euler), which reproduce the same rotation exactly.
"""

from __future__ import annotations

from functools import cache

import torch

from mhc.humanoid import spec
from mhc.rotations import (
    exp_map_to_quat,
    quat_from_axis_angle,
    quat_from_euler_xyz,
    quat_identity,
    quat_rotate,
    quat_to_euler_xyz,
    quat_to_exp_map,
    quat_twist_angle,
)


@cache
def dof_slots() -> tuple[tuple[int, str, int], ...]:
    """(body index, joint kind, first DoF index) for each actuated joint, in DoF order."""
    slots, start = [], 0
    for joint in spec.actuated_joints():
        slots.append((spec.body_index(joint.body), joint.kind, start))
        start += joint.num_dofs
    return tuple(slots)


@cache
def dof_index_groups() -> tuple[list[int], list[list[int]], list[int], list[int]]:
    """(ball-joint bodies, their DoF index triples, hinge bodies, their DoF indices)."""
    ball_bodies, ball_dofs, hinge_bodies, hinge_dofs = [], [], [], []
    for body, kind, start in dof_slots():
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


_FIXED_BODIES = frozenset(spec.body_index(j.body) for j in spec.JOINTS if j.kind == "fixed")
_CHUNK = 8192  # frames per pass: keeps every temporary in cache (2x faster than one pass over 100k frames)


def forward_kinematics(
    root_pos: torch.Tensor, root_quat: torch.Tensor, joint_quat: torch.Tensor, compiled: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """Global body positions (B, J, 3) and rotations (B, J, 4) xyzw.

    root_pos (B, 3), root_quat (B, 4) xyzw: the pelvis frame in the world. joint_quat (B, J, 4): each body's
    rotation relative to its parent (the pelvis entry is ignored). Any leading batch shape works.
    compiled=True runs a torch.compile'd kernel (see `_compiled_fk_chunk`) for long-running hot paths.
    """
    batch = root_pos.shape[:-1]
    flat = (root_pos.reshape(-1, 3), root_quat.reshape(-1, 4), joint_quat.reshape(-1, spec.NUM_BODIES, 4))
    n = flat[0].shape[0]
    kernel = _compiled_fk_chunk() if compiled else _fk_chunk
    parts = [kernel(*(x[i : i + _CHUNK] for x in flat)) for i in range(0, max(n, 1), _CHUNK)]
    pos = torch.cat([p for p, _ in parts]) if len(parts) > 1 else parts[0][0]
    rot = torch.cat([r for _, r in parts]) if len(parts) > 1 else parts[0][1]
    return pos.reshape(*batch, spec.NUM_BODIES, 3), rot.reshape(*batch, spec.NUM_BODIES, 4)


def _fk_chunk(root_pos: torch.Tensor, root_quat: torch.Tensor, joint_quat: torch.Tensor):
    """FK on (B, ...) with each component a separate (B,) tensor: no gather, stack or unbind per body."""
    local = joint_quat.permute(1, 2, 0)  # (J, 4, B)
    rot: list[tuple] = [tuple(root_quat.T)]
    pos: list[tuple] = [tuple(root_pos.T)]
    for j in range(1, spec.NUM_BODIES):
        parent = spec.PARENTS[j]
        step = _rotate_constant(rot[parent], spec.OFFSETS[j])
        pos.append(tuple(a + b for a, b in zip(pos[parent], step)))
        # A fixed joint (the hands) has the identity local rotation: reuse the parent's.
        rot.append(rot[parent] if j in _FIXED_BODIES else _quat_mul_components(rot[parent], tuple(local[j])))
    return torch.stack([torch.stack(p, -1) for p in pos], 1), torch.stack([torch.stack(q, -1) for q in rot], 1)


@cache
def _compiled_fk_chunk():
    """The FK kernel fused by torch.compile: ~1.3 M frames/s per core here against ~0.7 M eager.

    Compiling costs ~40 s the first time and ~6 s from inductor's disk cache, so only processes that run FK for
    minutes (episode sampling, M+ on demand) should ask for it; one-shot commands use the eager kernel.
    """
    return torch.compile(_fk_chunk, dynamic=True)


def _quat_mul_components(a: tuple, b: tuple) -> tuple:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _lin(*terms) -> torch.Tensor | float:
    """Sum of (coefficient, tensor) terms, skipping zero coefficients (most offsets are along one axis)."""
    out = 0.0
    for c, t in terms:
        if c != 0.0:
            out = t * c if isinstance(out, float) else out + t * c
    return out


def _rotate_constant(q: tuple, v: tuple[float, float, float]) -> tuple:
    """Rotate the constant vector v by quaternion components q: v + 2w(u×v) + 2u×(u×v), zero terms skipped."""
    x, y, z, w = q
    vx, vy, vz = v
    # t = 2 (u × v)
    tx, ty, tz = _lin((2 * vz, y), (-2 * vy, z)), _lin((2 * vx, z), (-2 * vz, x)), _lin((2 * vy, x), (-2 * vx, y))
    return (
        _mul_add(vx, w, tx, y, tz, z, ty),
        _mul_add(vy, w, ty, z, tx, x, tz),
        _mul_add(vz, w, tz, x, ty, y, tx),
    )


def _mul_add(v: float, w, t_own, a, t_a, b, t_b):
    """v + w*t_own + (a*t_a - b*t_b), with float-zero t terms skipped."""
    out = v
    for coef, t, sign in ((w, t_own, 1.0), (a, t_a, 1.0), (b, t_b, -1.0)):
        if isinstance(t, torch.Tensor):
            out = coef * t * sign + out if sign < 0 else coef * t + out
    return out


@cache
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
