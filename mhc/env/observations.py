"""Observations: the humanoid's current pose, heading-local, and the directive's next H frames in that frame.

pose (N, POSE_SIZE): root height, root 6D rotation, root linear and angular velocity (all in the heading frame),
joint 6D rotations, local body positions (the layout's local_pos is already heading-local), DoF velocities.

lookahead (N, H · (LOOK_SIZE + MASK_BITS)): for each of the H frames the directive channels below, moved into the
current humanoid's heading frame (positions relative to its root in the plane, heights kept), masked entries
zeroed, followed by the frame's mask bits (1 = given): one per root value, and one per body of each per-body
channel (a body's 6D rotation or position is given or hidden as a whole by every preset, joint mask and converter;
a partly given body counts as given, its hidden values zero). Per-value bits (197 a frame) made the observation
4,116 values instead of 2,766, and the controller's and critic's first layers, the learner's largest, grow with
it. Masks may change per frame (video occlusion), so each frame carries its own.
"""

from __future__ import annotations

import numpy as np
import torch

from mhc.augment import yaw_frames
from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.rotations import heading_angle

LOOK_CHANNELS = ("root_pos", "root_rot6d", "root_lin_vel", "root_ang_vel", "root_heading",
                 "joint_rot6d", "local_pos", "global_pos")  # fmt: skip
LOOK_INDEX = torch.tensor([i for name in LOOK_CHANNELS for i in LAYOUT.indices(name)])
LOOK_SIZE = len(LOOK_INDEX)


def _mask_blocks() -> tuple[tuple[int, int, int], ...]:
    """(start, count, width) runs of LOOK_INDEX whose mask collapses to `count` bits of `width` values each:
    width 1 for the root channels' values, the per-body width for per-body channels."""
    blocks, start = [], 0
    for name in LOOK_CHANNELS:
        shape = LAYOUT.channel(name).shape
        count, width = (shape[0], shape[1]) if len(shape) == 2 else (int(np.prod(shape)), 1)
        blocks.append((start, count, width))
        start += count * width
    return tuple(blocks)


MASK_BLOCKS = _mask_blocks()
MASK_BITS = sum(count for _, count, _ in MASK_BLOCKS)
POSE_SIZE = 1 + 6 + 3 + 3 + LAYOUT.channel("joint_rot6d").size + LAYOUT.channel("local_pos").size + 28


def pose_feature_indices(bodies: tuple[str, ...], root: bool) -> list[int]:
    """Indices into pose_features of the root block (height, rotation, velocities; when `root`) and of the
    named bodies' joint rotation, local position and joint DoF velocities."""
    j = spec.NUM_BODIES
    rot, pos, dof = 13, 13 + 6 * j, 13 + 9 * j  # block starts, in the order pose_features writes them
    out = list(range(13)) if root else []
    starts = np.cumsum([0] + [joint.num_dofs for joint in spec.actuated_joints()])
    dof_start = {joint.body: int(s) for joint, s in zip(spec.actuated_joints(), starts, strict=False)}
    for body in bodies:
        b = spec.body_index(body)
        out += list(range(rot + 6 * b, rot + 6 * b + 6)) + list(range(pos + 3 * b, pos + 3 * b + 3))
        if body in dof_start:
            out += list(range(dof + dof_start[body], dof + dof_start[body] + spec.joint_of_body(body).num_dofs))
    return sorted(out)


def lookahead_size(horizon: int) -> int:
    """Length of the lookahead part for H = horizon frames."""
    return horizon * (LOOK_SIZE + MASK_BITS)


def mask_bits(given: torch.Tensor) -> torch.Tensor:
    """Mask bits (..., MASK_BITS) of a LOOK_INDEX mask (..., LOOK_SIZE): a bit is set when any of its values is."""
    lead = given.shape[:-1]
    return torch.cat([given[..., s : s + c * w].reshape(*lead, c, w).any(-1) for s, c, w in MASK_BLOCKS], dim=-1)


def _rotate_xy(v: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate the x, y of vectors (..., 3) by the angle whose cos, sin broadcast against v[..., 0]."""
    x, y = v[..., 0], v[..., 1]
    return torch.stack((cos * x - sin * y, sin * x + cos * y, v[..., 2]), dim=-1)


class HeadingFrame:
    """The heading (yaw) frame of the current root: turn by -yaw about +z, centred on the root's ground point."""

    def __init__(self, frames: torch.Tensor):
        yaw = heading_angle(LAYOUT.view(frames, "root_quat"))
        self.cos, self.sin = torch.cos(-yaw), torch.sin(-yaw)
        self.origin = LAYOUT.view(frames, "root_pos").clone()
        self.origin[..., 2] = 0.0

    def vectors(self, v: torch.Tensor) -> torch.Tensor:
        """Directions (N, ..., 3) expressed in the frame."""
        shape = (-1,) + (1,) * (v.ndim - 2)
        return _rotate_xy(v, self.cos.view(shape), self.sin.view(shape))

    def points(self, v: torch.Tensor) -> torch.Tensor:
        """Points (N, ..., 3) expressed in the frame."""
        shape = (-1,) + (1,) * (v.ndim - 2) + (3,)
        return self.vectors(v - self.origin.view(shape))

    def rot6d(self, r: torch.Tensor) -> torch.Tensor:
        """6D rotations (N, ..., 6) expressed in the frame (both columns turned)."""
        return torch.cat((self.vectors(r[..., :3]), self.vectors(r[..., 3:])), dim=-1)


def pose_features(frames: torch.Tensor) -> torch.Tensor:
    """Current-pose observation (N, POSE_SIZE) from simulated frames (N, F)."""
    frame = HeadingFrame(frames)
    v = lambda name: LAYOUT.view(frames, name)
    n = frames.shape[0]
    return torch.cat((
        v("root_pos")[:, 2:3],
        frame.rot6d(v("root_rot6d")),
        frame.vectors(v("root_lin_vel")),
        frame.vectors(v("root_ang_vel")),
        v("joint_rot6d").reshape(n, -1),
        v("local_pos").reshape(n, -1),
        v("dof_vel"),
    ), dim=-1)  # fmt: skip


def lookahead_features(current: torch.Tensor, window: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Lookahead observation (N, H · (LOOK_SIZE + MASK_BITS)) of directive frames window (N, H, F) with masks (N, H, F),
    relative to the current simulated frames (N, F). Masked values are never read.

    The turn into the heading frame is the augmentation's yaw_frames (every world-frame x, y pair gathered into
    two columns and turned at once): at N = 64, H = 10 it costs ~1 ms against ~3 ms channel by channel."""
    n, h, f = window.shape
    yaw = heading_angle(LAYOUT.view(current, "root_quat"))
    origin = LAYOUT.view(current, "root_pos")[:, :2]
    values = torch.where(mask, window, torch.zeros((), dtype=window.dtype)).reshape(n * h, f)
    yaw_frames(values, (-yaw).repeat_interleave(h), origin.repeat_interleave(h, 0), torch.zeros(n * h, 2),
               inplace=True)  # fmt: skip
    picked = values[:, LOOK_INDEX].reshape(n, h, -1)
    given = mask[..., LOOK_INDEX]
    picked = torch.where(given, picked, torch.zeros((), dtype=picked.dtype))  # turned zeros stay zero
    return torch.cat((picked, mask_bits(given).to(picked.dtype)), dim=-1).reshape(n, -1)
