"""Motion: T frames of the multi-channel pose at a fixed rate, every channel derived from root + DoF by FK.

Build one with `Motion.from_pose(...)` (root pose + local joint rotations at any rate) and every derived channel
(velocities, 6D rotations, local and global body positions) comes from the batched FK in `mhc.kinematics`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from mhc.kinematics import (
    dof_index_groups,
    dof_to_joint_quat,
    forward_kinematics,
    joint_quat_to_dof,
    lowest_geometry_height,
)
from mhc.layout import LAYOUT
from mhc.rotations import (
    heading_angle,
    quat_conjugate,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_to_exp_map,
    quat_to_rot6d,
    yaw_quat,
)

TARGET_FPS = 30.0


@dataclass
class Motion:
    """T frames (T, F) in `LAYOUT`, at `fps` frames per second.

    name/source: what the clip is and where it came from; loop: whether its end joins its start.
    """

    frames: torch.Tensor
    fps: float = TARGET_FPS
    name: str = ""
    source: str = ""
    loop: bool = False
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.frames.ndim != 2 or self.frames.shape[1] != LAYOUT.size:
            raise ValueError(f"motion frames must be (T, {LAYOUT.size}), got {tuple(self.frames.shape)}")

    @property
    def num_frames(self) -> int:
        """T."""
        return self.frames.shape[0]

    @property
    def duration(self) -> float:
        """Length in seconds (T / fps)."""
        return self.num_frames / self.fps

    def channel(self, name: str) -> torch.Tensor:
        """One channel as (T, *shape)."""
        return LAYOUT.view(self.frames, name)

    def joint_quat(self) -> torch.Tensor:
        """Local body rotations (T, J, 4) from the DoF positions."""
        return dof_to_joint_quat(self.channel("dof_pos"))

    @classmethod
    def from_pose(
        cls,
        root_pos: torch.Tensor,
        root_quat: torch.Tensor,
        joint_quat: torch.Tensor,
        fps: float,
        target_fps: float | None = TARGET_FPS,
        **info,
    ) -> Motion:
        """Build every channel from root positions (T, 3), root rotations (T, 4) and local rotations (T, J, 4).

        The input is resampled from `fps` to `target_fps` first (None keeps the rate). Hinge rotations keep
        their twist about the hinge axis.
        """
        root_pos, root_quat, joint_quat = root_pos.float(), quat_normalize(root_quat.float()), joint_quat.float()
        fps = float(fps)
        if target_fps is not None:
            # Rates within 0.01 % (a frame time printed as 0.0333333) count as equal; nothing to resample.
            if abs(fps - target_fps) > 1e-4 * target_fps:
                root_pos, root_quat, joint_quat = resample_pose(root_pos, root_quat, joint_quat, fps, target_fps)
            fps = target_fps
        dof_pos = joint_quat_to_dof(joint_quat)
        return cls(compute_frames(root_pos, root_quat, dof_pos, fps), fps=fps, **info)

    def resampled(self, fps: float) -> Motion:
        """The same motion at another rate (lerp for positions, slerp for rotations), FK recomputed."""
        return Motion.from_pose(
            self.channel("root_pos"), self.channel("root_quat"), self.joint_quat(), self.fps, fps, **self._info()
        )

    def ground_aligned(self, quantile: float = 0.05) -> Motion:
        """The motion shifted vertically so that its lowest collision geometry touches z = 0.

        The ground is the `quantile` of the per-frame lowest heights, not their minimum: one glitched frame
        (DeepMimic's crawl has one 6 cm below the rest) would otherwise leave the whole clip floating.
        quantile=0 takes the strict minimum.
        """
        shift = -torch.quantile(lowest_height(self), quantile)
        root_pos = self.channel("root_pos").clone()
        root_pos[:, 2] += shift
        info = self._info()
        info["meta"] = {**self.meta, "ground_shift_m": float(shift)}
        return Motion(
            compute_frames(root_pos, self.channel("root_quat"), self.channel("dof_pos"), self.fps), self.fps, **info
        )

    def cropped(self, start: int, end: int | None = None) -> Motion:
        """Frames [start, end) as a new motion (velocities recomputed at the new ends)."""
        sub = self.frames[start:end]
        if sub.shape[0] == 0:
            raise ValueError(f"crop [{start}, {end}) of {self.name or 'motion'} ({self.num_frames} frames) is empty")
        pos, quat, dof = (LAYOUT.view(sub, n) for n in ("root_pos", "root_quat", "dof_pos"))
        return Motion(compute_frames(pos, quat, dof, self.fps), self.fps, **{**self._info(), "loop": False})

    def check_finite(self) -> None:
        """Raise ValueError naming the first channel and frame with a NaN or infinity."""
        bad = ~torch.isfinite(self.frames)
        if bad.any():
            frame, col = (int(v) for v in bad.nonzero()[0])
            name = next(c.name for c in LAYOUT.channels.values() if c.start <= col < c.start + c.size)
            raise ValueError(f"non-finite value in channel {name} at frame {frame}")

    def _info(self) -> dict:
        return {"name": self.name, "source": self.source, "loop": self.loop, "meta": dict(self.meta)}


def lowest_height(motion: Motion) -> torch.Tensor:
    """Height (T,) of the lowest collision-geometry point in every frame."""
    return lowest_frame_height(motion.frames)


def lowest_frame_height(frames: torch.Tensor) -> torch.Tensor:
    """Height (N,) of the lowest collision-geometry point of each frame (N, F) in the layout."""
    joint_quat = dof_to_joint_quat(LAYOUT.view(frames, "dof_pos"))
    root_pos, root_quat = LAYOUT.view(frames, "root_pos"), LAYOUT.view(frames, "root_quat")
    body_pos, body_quat = forward_kinematics(root_pos, root_quat, joint_quat)
    return lowest_geometry_height(body_pos, body_quat)


def compute_frames(
    root_pos: torch.Tensor, root_quat: torch.Tensor, dof_pos: torch.Tensor, fps: float,
    velocities: dict[str, torch.Tensor] | None = None,
) -> torch.Tensor:  # fmt: skip
    """Frames (T, F) from root positions (T, 3), root rotations (T, 4) xyzw and DoF positions (T, D).

    Velocities are finite differences over T, unless `velocities` gives root_lin_vel (T, 3), root_ang_vel (T, 3)
    and dof_vel (T, D) (a simulator's state, where T is a batch of humanoids rather than time).
    """
    if root_pos.shape[0] == 0:
        raise ValueError("a motion needs at least one frame")
    joint_quat = dof_to_joint_quat(dof_pos)
    body_pos, body_quat = forward_kinematics(root_pos, root_quat, joint_quat)
    yaw = heading_angle(root_quat)
    heading = yaw_quat(yaw)
    heading_inv = quat_conjugate(heading)[:, None].expand(-1, body_pos.shape[1], -1)
    local_rot = joint_quat.clone()
    local_rot[:, 0] = quat_mul(quat_conjugate(heading), root_quat)
    values = {
        "root_pos": root_pos,
        "root_quat": root_quat,
        "root_rot6d": quat_to_rot6d(root_quat),
        "root_lin_vel": finite_difference(root_pos, fps) if velocities is None else velocities["root_lin_vel"],
        "root_ang_vel": world_angular_velocity(root_quat, fps) if velocities is None else velocities["root_ang_vel"],
        "root_heading": torch.stack((torch.cos(yaw), torch.sin(yaw)), dim=-1),
        "dof_pos": dof_pos,
        "dof_vel": dof_velocity(dof_pos, joint_quat, fps) if velocities is None else velocities["dof_vel"],
        "joint_rot6d": quat_to_rot6d(local_rot),
        "local_pos": quat_rotate(heading_inv, body_pos - root_pos[:, None]),
        "global_pos": body_pos,
        "global_rot6d": quat_to_rot6d(body_quat),
    }
    return LAYOUT.pack(values)


def finite_difference(x: torch.Tensor, fps: float) -> torch.Tensor:
    """Forward differences (T, ...) times fps, so x[t+1] = x[t] + v[t] / fps; the last frame repeats."""
    if x.shape[0] < 2:
        return torch.zeros_like(x)
    v = (x[1:] - x[:-1]) * fps
    return torch.cat((v, v[-1:]), dim=0)


def _repeat_last(v: torch.Tensor) -> torch.Tensor:
    return torch.cat((v, v[-1:]), dim=0)


def world_angular_velocity(quat: torch.Tensor, fps: float) -> torch.Tensor:
    """Angular velocity (T, 3), world frame, from rotations (T, 4): q[t+1] = exp(ω/fps) q[t]."""
    if quat.shape[0] < 2:
        return torch.zeros(*quat.shape[:-1], 3, dtype=quat.dtype)
    delta = quat_mul(quat[1:], quat_conjugate(quat[:-1]))
    return _repeat_last(quat_to_exp_map(delta) * fps)


def local_angular_velocity(quat: torch.Tensor, fps: float) -> torch.Tensor:
    """Angular velocity (T, ..., 3) in the rotated (child) frame: q[t+1] = q[t] exp(ω/fps)."""
    if quat.shape[0] < 2:
        return torch.zeros(*quat.shape[:-1], 3, dtype=quat.dtype)
    delta = quat_mul(quat_conjugate(quat[:-1]), quat[1:])
    return _repeat_last(quat_to_exp_map(delta) * fps)


def dof_velocity(dof_pos: torch.Tensor, joint_quat: torch.Tensor, fps: float) -> torch.Tensor:
    """DoF velocities (T, D): child-frame angular velocity for ball joints, angle rate for hinges."""
    ball_bodies, ball_dofs, _, hinge_dofs = dof_index_groups()
    vel = torch.zeros_like(dof_pos)
    vel[:, ball_dofs] = local_angular_velocity(joint_quat[:, ball_bodies], fps)
    vel[:, hinge_dofs] = finite_difference(dof_pos[:, hinge_dofs], fps)
    return vel


def resample_weights(num_frames: int, fps: float, target_fps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """For resampling num_frames at fps to target_fps over the same span: left indices (T',) and weights (T',)."""
    if num_frames < 2:
        return torch.zeros(num_frames, dtype=torch.long), torch.zeros(num_frames)
    duration = (num_frames - 1) / fps
    t_new = torch.arange(0, int(duration * target_fps + 1e-3) + 1, dtype=torch.float64) / target_fps
    x = (t_new * fps).clamp(max=num_frames - 1)
    i0 = x.floor().long().clamp(max=num_frames - 2)
    return i0, (x - i0).float()


def lerp_frames(x: torch.Tensor, i0: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Linear interpolation of x (T, ...) between frames i0 and i0 + 1 with weights w (T',)."""
    if x.shape[0] < 2:
        return x
    w = w.to(x.dtype).reshape(-1, *([1] * (x.ndim - 1)))
    return x[i0] * (1 - w) + x[i0 + 1] * w


def slerp_frames(q: torch.Tensor, i0: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Slerp of rotations q (T, ..., 4) between frames i0 and i0 + 1 with weights w (T',)."""
    if q.shape[0] < 2:
        return q
    w = w.to(q.dtype).reshape(-1, *([1] * (q.ndim - 2))).expand(-1, *q.shape[1:-1])
    return quat_slerp(q[i0], q[i0 + 1], w)


def resample_pose(root_pos, root_quat, joint_quat, fps: float, target_fps: float):
    """Resample (T, 3), (T, 4), (T, J, 4) from fps to target_fps over the same time span."""
    i0, w = resample_weights(root_pos.shape[0], fps, target_fps)
    return lerp_frames(root_pos, i0, w), slerp_frames(root_quat, i0, w), slerp_frames(joint_quat, i0, w)
