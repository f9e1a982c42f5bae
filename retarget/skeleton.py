"""A source skeleton of any hierarchy, and its motion as joint positions: what retargeting starts from."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mhc.formats.base import Y_UP_TO_Z_UP
from mhc.motion import TARGET_FPS, lerp_frames, resample_weights, slerp_frames
from mhc.rotations import quat_mul, quat_rotate

UP_TO_Z_UP = {"z": torch.eye(3), "y": Y_UP_TO_Z_UP}


@dataclass
class SourceSkeleton:
    """Joint names (J,), parent indices (J,) with -1 for the root, and rest offsets (J, 3) in file units."""

    names: list[str]
    parents: list[int]
    offsets: torch.Tensor

    def index(self, name: str) -> int:
        """Index of a joint by name."""
        return self.names.index(name)

    def forward_kinematics(
        self, root_pos: torch.Tensor, local_quat: torch.Tensor, local_trans: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Global joint positions (T, J, 3) from root positions (T, 3) and local rotations (T, J, 4) xyzw.

        local_trans (T, J, 3), if given, replaces the rest offsets (BVH joints with position channels).
        Parents must come before their children.
        """
        num_frames = root_pos.shape[0]
        trans = self.offsets.to(root_pos.dtype).expand(num_frames, -1, -1) if local_trans is None else local_trans
        pos: list[torch.Tensor] = []
        rot: list[torch.Tensor] = []
        for j, parent in enumerate(self.parents):
            if parent < 0:
                pos.append(root_pos)
                rot.append(local_quat[:, j])
            else:
                pos.append(pos[parent] + quat_rotate(rot[parent], trans[:, j]))
                rot.append(quat_mul(rot[parent], local_quat[:, j]))
        return torch.stack(pos, dim=1)

    def pose(
        self, root_pos: torch.Tensor, local_quat: torch.Tensor, fps: float, target_fps: float | None = TARGET_FPS,
        local_trans: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, float]:  # fmt: skip
        """Joint positions (T', J, 3) and their rate: rotations slerped and translations lerped from fps to
        target_fps (None keeps the rate), then FK. A single frame is kept as it is."""
        if target_fps is not None and root_pos.shape[0] > 1:
            i0, w = resample_weights(root_pos.shape[0], fps, target_fps)
            root_pos, local_quat = lerp_frames(root_pos, i0, w), slerp_frames(local_quat, i0, w)
            local_trans = None if local_trans is None else lerp_frames(local_trans, i0, w)
            fps = target_fps
        return self.forward_kinematics(root_pos, local_quat, local_trans), fps


@dataclass
class SourceMotion:
    """A source motion as joint positions: names (J,), positions (T, J, 3) in file units and axes, at fps."""

    names: list[str]
    positions: torch.Tensor
    fps: float
    up_axis: str = "y"
    skeleton: SourceSkeleton | None = None
    units_to_m: float | None = None

    def to_z_up_metres(self, default_units_to_m: float) -> torch.Tensor:
        """Positions (T, J, 3) in metres, z-up; the file's own unit wins over the joint map's default."""
        units_to_m = self.units_to_m if self.units_to_m is not None else default_units_to_m
        if self.up_axis not in UP_TO_Z_UP:
            raise ValueError(f"unknown up axis {self.up_axis!r}; valid: {', '.join(UP_TO_Z_UP)}")
        return self.positions @ UP_TO_Z_UP[self.up_axis].to(self.positions.dtype).T * units_to_m
