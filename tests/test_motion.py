"""Motion channels: consistency with FK, finite-difference velocities, resampling, ground alignment."""

from __future__ import annotations

import pytest
import torch

from mhc.formats import deepmimic
from mhc.kinematics import dof_to_joint_quat, forward_kinematics
from mhc.layout import LAYOUT
from mhc.motion import Motion, compute_frames, lowest_height
from mhc.rotations import quat_mul, quat_rotate, yaw_quat
from tests.conftest import DEEPMIMIC_DIR


@pytest.fixture(scope="module")
def walk() -> Motion:
    return deepmimic.read(DEEPMIMIC_DIR / "humanoid3d_walk.txt")


def test_layout_is_named_and_contiguous():
    assert LAYOUT.size == sum(c.size for c in LAYOUT.channels.values()) == 347
    assert LAYOUT.indices("global_pos", bodies=["torso"]) == list(
        range(LAYOUT.channel("global_pos").start + 3, LAYOUT.channel("global_pos").start + 6)
    )
    with pytest.raises(ValueError, match="valid channels"):
        LAYOUT.channel("nope")


def test_velocities_integrate_back_to_positions(walk):
    pos, vel = walk.channel("root_pos"), walk.channel("root_lin_vel")
    assert torch.allclose(pos[:-1] + vel[:-1] / walk.fps, pos[1:], atol=1e-5)
    quat, ang = walk.channel("root_quat"), walk.channel("root_ang_vel")
    from mhc.rotations import exp_map_to_quat, quat_to_matrix

    stepped = quat_mul(exp_map_to_quat(ang[:-1] / walk.fps), quat[:-1])
    assert torch.allclose(quat_to_matrix(stepped), quat_to_matrix(quat[1:]), atol=1e-4)


def test_local_positions_are_heading_frame_global_positions(walk):
    global_pos, local = walk.channel("global_pos"), walk.channel("local_pos")
    from mhc.rotations import heading_quat

    heading = heading_quat(walk.channel("root_quat"))[:, None].expand(-1, 15, -1)
    rebuilt = walk.channel("root_pos")[:, None] + quat_rotate(heading, local)
    assert torch.allclose(rebuilt, global_pos, atol=1e-5)
    # heading-invariant: a yawed copy has the same local positions
    yaw = yaw_quat(torch.full((walk.num_frames,), 1.2))
    turned = compute_frames(quat_rotate(yaw, walk.channel("root_pos")), quat_mul(yaw, walk.channel("root_quat")),
                            walk.channel("dof_pos"), walk.fps)  # fmt: skip
    assert torch.allclose(LAYOUT.view(turned, "local_pos"), local, atol=1e-5)
    assert torch.allclose(LAYOUT.view(turned, "joint_rot6d"), walk.channel("joint_rot6d"), atol=1e-5)


def test_resampling_keeps_poses_at_shared_times(walk):
    at_60 = walk.resampled(60.0)
    assert at_60.num_frames == 2 * walk.num_frames - 1
    assert torch.allclose(at_60.channel("global_pos")[::2], walk.channel("global_pos"), atol=1e-5)
    back = at_60.resampled(30.0)
    assert torch.allclose(back.channel("global_pos"), walk.channel("global_pos"), atol=1e-5)


def test_ground_alignment_puts_lowest_geometry_at_zero(walk):
    raised = walk.cropped(0)
    raised.frames = compute_frames(walk.channel("root_pos") + torch.tensor([0.0, 0.0, 0.3]), walk.channel("root_quat"),
                                   walk.channel("dof_pos"), walk.fps)  # fmt: skip
    aligned = raised.ground_aligned(quantile=0.0)
    assert lowest_height(aligned).min().item() == pytest.approx(0.0, abs=1e-5)
    assert aligned.meta["ground_shift_m"] == pytest.approx(-0.3 - lowest_height(walk).min().item(), abs=1e-5)


def test_global_positions_come_from_fk(walk):
    pos, _ = forward_kinematics(
        walk.channel("root_pos"), walk.channel("root_quat"), dof_to_joint_quat(walk.channel("dof_pos"))
    )
    assert torch.allclose(pos, walk.channel("global_pos"), atol=1e-6)


def test_non_finite_values_are_named():
    frames = torch.zeros(3, LAYOUT.size)
    frames[1, LAYOUT.channel("dof_vel").start] = float("nan")
    with pytest.raises(ValueError, match="dof_vel at frame 1"):
        Motion(frames).check_finite()


def test_heading_and_world_orientation_channels(walk):
    from mhc.rotations import heading_angle, quat_to_rot6d

    yaw = heading_angle(walk.channel("root_quat"))
    assert torch.allclose(walk.channel("root_heading"), torch.stack((yaw.cos(), yaw.sin()), -1), atol=1e-6)
    assert torch.allclose(walk.channel("global_rot6d")[:, 0], walk.channel("root_rot6d"), atol=1e-6)
    _, body_quat = forward_kinematics(walk.channel("root_pos"), walk.channel("root_quat"), walk.joint_quat())
    assert torch.allclose(walk.channel("global_rot6d"), quat_to_rot6d(body_quat), atol=1e-6)
