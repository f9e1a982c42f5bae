"""Batched rotation helpers in torch. Quaternions are xyzw (PyBullet's order) everywhere; shapes are (..., 4).

6D rotation = the first two columns of the rotation matrix, stored column-major as (c0x, c0y, c0z, c1x, c1y, c1z).
Euler "xyz" means intrinsic x, then y, then z: R = Rx(a) @ Ry(b) @ Rz(c), the order of the URDF's revolute triples.
"""

from __future__ import annotations

import torch

_EPS = 1e-9


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (..., 4)."""
    return q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)


def quat_identity(shape: tuple[int, ...], dtype: torch.dtype = torch.float32, device: torch.device | None = None):
    """Identity quaternions of shape (*shape, 4)."""
    q = torch.zeros(*shape, 4, dtype=dtype, device=device)
    q[..., 3] = 1.0
    return q


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a ⊗ b of xyzw quaternions (..., 4); applies b first, then a."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        dim=-1,
    )


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    """Inverse of a unit quaternion (..., 4)."""
    return torch.cat((-q[..., :3], q[..., 3:]), dim=-1)


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    xyz, w = q[..., :3], q[..., 3:]
    t = 2.0 * torch.cross(xyz, v, dim=-1)
    return v + w * t + torch.cross(xyz, t, dim=-1)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4)."""
    x, y, z, w = q.unbind(-1)
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    rows = (
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    )  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4), w >= 0, from rotation matrices (..., 3, 3); stable for every rotation."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate solutions; take the one with the largest denominator for numerical stability.
    cands = torch.stack(
        (
            torch.stack((1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]), -1),
            torch.stack((m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]), -1),
            torch.stack((m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22, m[..., 1, 0] - m[..., 0, 1]), -1),
            torch.stack((m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1], 1 + m00 + m11 + m22), -1),
        ),
        dim=-2,
    )  # fmt: skip
    diag = torch.stack((m00 - m11 - m22, -m00 + m11 - m22, -m00 - m11 + m22, m00 + m11 + m22), dim=-1)
    best = diag.argmax(dim=-1, keepdim=True)
    q = torch.gather(cands, -2, best[..., None].expand(*best.shape, 4)).squeeze(-2)
    q = quat_normalize(q)
    return torch.where(q[..., 3:] < 0, -q, q)


def matrix_to_rot6d(m: torch.Tensor) -> torch.Tensor:
    """6D rotation (..., 6): the first two columns of m (..., 3, 3)."""
    return torch.cat((m[..., :, 0], m[..., :, 1]), dim=-1)


def rot6d_to_matrix(r: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) from 6D (..., 6) by Gram-Schmidt."""
    a = r[..., :3] / r[..., :3].norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b = r[..., 3:] - (a * r[..., 3:]).sum(-1, keepdim=True) * a
    b = b / b.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    return torch.stack((a, b, torch.cross(a, b, dim=-1)), dim=-1)


def quat_to_rot6d(q: torch.Tensor) -> torch.Tensor:
    """6D rotation (..., 6) from unit quaternions (..., 4)."""
    return matrix_to_rot6d(quat_to_matrix(q))


def quat_from_axis_angle(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) for unit axes (..., 3) and angles (...) in radians."""
    half = angle[..., None] / 2.0
    return torch.cat((axis * torch.sin(half), torch.cos(half)), dim=-1)


def exp_map_to_quat(v: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) from rotation vectors (..., 3) (axis times angle)."""
    angle = v.norm(dim=-1, keepdim=True)
    # sin(θ/2)/θ, with its Taylor series near zero so the gradient stays finite.
    small = angle < 1e-4
    safe = torch.where(small, torch.ones_like(angle), angle)
    scale = torch.where(small, 0.5 - angle**2 / 48.0, torch.sin(safe / 2.0) / safe)
    return torch.cat((v * scale, torch.cos(angle / 2.0)), dim=-1)


def quat_to_exp_map(q: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (..., 3), angle in [0, π], from unit quaternions (..., 4)."""
    q = torch.where(q[..., 3:] < 0, -q, q)
    sin_half = q[..., :3].norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(sin_half, q[..., 3:])
    small = sin_half < 1e-6
    scale = torch.where(small, 2.0 / q[..., 3:].clamp_min(_EPS), angle / sin_half.clamp_min(_EPS))
    return q[..., :3] * scale


def quat_from_euler_xyz(e: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) from intrinsic xyz Euler angles (..., 3): R = Rx(e0) Ry(e1) Rz(e2)."""
    shape = e.shape[:-1]
    axes = torch.eye(3, dtype=e.dtype, device=e.device).expand(*shape, 3, 3)
    qx = quat_from_axis_angle(axes[..., 0, :], e[..., 0])
    qy = quat_from_axis_angle(axes[..., 1, :], e[..., 1])
    qz = quat_from_axis_angle(axes[..., 2, :], e[..., 2])
    return quat_mul(quat_mul(qx, qy), qz)


def quat_to_euler_xyz(q: torch.Tensor) -> torch.Tensor:
    """Intrinsic xyz Euler angles (..., 3) of unit quaternions (..., 4); exact up to the gimbal lock at |e1| = π/2."""
    m = quat_to_matrix(q)
    b = torch.asin(m[..., 0, 2].clamp(-1.0, 1.0))
    a = torch.atan2(-m[..., 1, 2], m[..., 2, 2])
    c = torch.atan2(-m[..., 0, 1], m[..., 0, 0])
    # At the lock only a - c (or a + c) is defined; recover it from the lower-left block and set c = 0.
    locked = m[..., 0, 2].abs() > 1.0 - 1e-7
    a_locked = torch.atan2(m[..., 2, 1], m[..., 1, 1])
    a = torch.where(locked, a_locked, a)
    c = torch.where(locked, torch.zeros_like(c), c)
    return torch.stack((a, b, c), dim=-1)


def quat_twist_angle(q: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """Angle (...) of the twist of q (..., 4) about a unit axis (3,) (swing-twist decomposition)."""
    proj = (q[..., :3] * axis).sum(-1)
    return 2.0 * torch.atan2(proj, q[..., 3])


def quat_slerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation between unit quaternions a, b (..., 4) at fractions t (...) in [0, 1]."""
    dot = (a * b).sum(-1, keepdim=True)
    b = torch.where(dot < 0, -b, b)
    dot = dot.abs().clamp(max=1.0)
    t = t[..., None]
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = sin_theta < 1e-6
    safe = torch.where(near, torch.ones_like(sin_theta), sin_theta)
    wa = torch.where(near, 1.0 - t, torch.sin((1.0 - t) * theta) / safe)
    wb = torch.where(near, t, torch.sin(t * theta) / safe)
    return quat_normalize(wa * a + wb * b)


def heading_angle(q: torch.Tensor) -> torch.Tensor:
    """Yaw (...) of each rotation: the angle of its rotated x axis projected onto the ground plane."""
    x_axis = quat_rotate(q, torch.tensor([1.0, 0.0, 0.0], dtype=q.dtype, device=q.device).expand(q.shape[:-1] + (3,)))
    return torch.atan2(x_axis[..., 1], x_axis[..., 0])


def yaw_quat(angle: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) of rotations by `angle` (...) about +z."""
    zeros = torch.zeros_like(angle)
    return torch.stack((zeros, zeros, torch.sin(angle / 2.0), torch.cos(angle / 2.0)), dim=-1)


def heading_quat(q: torch.Tensor) -> torch.Tensor:
    """The yaw-only part (..., 4) of each rotation q (..., 4)."""
    return yaw_quat(heading_angle(q))
