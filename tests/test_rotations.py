"""Rotation helpers against scipy's independent implementation."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from mhc import rotations as R


def _quats(n=200, seed=0):
    return R.quat_normalize(torch.randn(n, 4, generator=torch.Generator().manual_seed(seed), dtype=torch.float64))


def test_matrix_euler_exp_map_and_product_match_scipy():
    q = _quats()
    ref = Rotation.from_quat(q.numpy())  # scipy uses xyzw too
    assert np.allclose(R.quat_to_matrix(q).numpy(), ref.as_matrix(), atol=1e-12)
    assert np.allclose(R.quat_to_exp_map(q).numpy(), ref.as_rotvec(), atol=1e-9)
    from_euler = R.quat_from_euler_xyz(torch.from_numpy(ref.as_euler("XYZ")))  # scipy "XYZ" = intrinsic x, y, z
    assert np.allclose(R.quat_to_matrix(from_euler).numpy(), ref.as_matrix(), atol=1e-9)
    q2 = _quats(seed=1)
    assert np.allclose(
        R.quat_to_matrix(R.quat_mul(q, q2)).numpy(), (ref * Rotation.from_quat(q2.numpy())).as_matrix(), atol=1e-12
    )


def test_matrix_to_quat_and_6d_round_trip():
    q = _quats()
    back = R.matrix_to_quat(R.quat_to_matrix(q))
    assert torch.allclose(back * torch.sign(back[:, 3:]), q * torch.sign(q[:, 3:]), atol=1e-9)
    m = R.quat_to_matrix(q)
    assert torch.allclose(R.rot6d_to_matrix(R.matrix_to_rot6d(m)), m, atol=1e-9)
    assert torch.allclose(R.quat_to_rot6d(q)[:, :3], m[:, :, 0])  # 6D = first two columns


def test_euler_at_gimbal_lock_is_still_the_same_rotation():
    e = torch.tensor([[0.3, np.pi / 2, -0.4], [1.0, -np.pi / 2, 0.5]], dtype=torch.float64)
    q = R.quat_from_euler_xyz(e)
    again = R.quat_from_euler_xyz(R.quat_to_euler_xyz(q))
    assert torch.allclose(R.quat_to_matrix(again), R.quat_to_matrix(q), atol=1e-6)


def test_slerp_midpoint_and_heading():
    a = R.yaw_quat(torch.tensor([0.0], dtype=torch.float64))
    b = R.yaw_quat(torch.tensor([1.0], dtype=torch.float64))
    mid = R.quat_slerp(a, b, torch.tensor([0.5], dtype=torch.float64))
    assert torch.allclose(R.heading_angle(mid), torch.tensor([0.5], dtype=torch.float64))
