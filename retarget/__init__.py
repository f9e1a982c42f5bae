"""Retargeting other skeletons onto the mhc humanoid: joint maps (maps/*.yaml) and an IK fit on body positions."""

from __future__ import annotations

from pathlib import Path

import torch

from mhc.formats.base import MotionFormatError
from mhc.humanoid import spec
from mhc.motion import Motion
from mhc.kinematics import dof_to_joint_quat
from retarget.ik import solve_ik
from retarget.maps import JointMap, detect_map, get_map
from retarget.skeleton import SourceMotion

# The pelvis sets the whole trajectory: weigh it above the limbs.
BODY_WEIGHTS = {"pelvis": 4.0}


def _leg_length(positions: torch.Tensor, hip: int, knee: int, ankle: int) -> torch.Tensor:
    return (
        (positions[:, hip] - positions[:, knee]).norm(dim=-1) + (positions[:, knee] - positions[:, ankle]).norm(dim=-1)
    ).median()


def body_scale(source_m: torch.Tensor, names: list[str], joint_map: JointMap) -> float:
    """Ratio of our leg length to the source's (hip → knee → ankle, both sides), so strides keep their proportion."""
    ours = abs(spec.OFFSETS[spec.body_index("left_shin")][2]) + abs(spec.OFFSETS[spec.body_index("left_foot")][2])
    lengths = []
    for side in ("left", "right"):
        idx = [names.index(joint_map.joints[f"{side}_{b}"]) for b in ("thigh", "shin", "foot")]
        lengths.append(_leg_length(source_m, *idx))
    return float(ours / torch.stack(lengths).mean().clamp_min(1e-6))


def retarget_motion(source: SourceMotion, map_name: str | None = None, path: str | Path = "<motion>") -> Motion:
    """Retarget a SourceMotion onto the humanoid with a joint map (detected from joint names unless named)."""
    joint_map = get_map(map_name) if map_name else detect_map(source.names)
    if joint_map is None:
        raise MotionFormatError(
            path, f"no joint map in retarget/maps fits its {len(source.names)} joints ({', '.join(source.names[:6])}, ...); "
            "add one or pass --retarget-map",
        )  # fmt: skip
    if not joint_map.fits(source.names):
        missing = sorted(joint_map.source_names() - set(source.names))
        raise MotionFormatError(path, f"joint map {joint_map.name!r} needs joints the file lacks: {missing}")
    positions = source.to_z_up_metres(joint_map.units_to_m).float()
    scale = body_scale(positions, source.names, joint_map)
    positions = positions * scale
    idx = [source.names.index(joint_map.joints[b]) for b in spec.BODY_NAMES]
    weights = torch.tensor([BODY_WEIGHTS.get(b, 1.0) for b in spec.BODY_NAMES])
    points = joint_map.points
    result = solve_ik(
        positions[:, idx], weights,
        point_targets=positions[:, [source.names.index(p.source) for p in points]] if points else None,
        point_bodies=[spec.body_index(p.body) for p in points],
        point_offsets=torch.tensor([p.offset for p in points]) if points else None,
        point_weights=torch.tensor([p.weight for p in points]) if points else None,
    )  # fmt: skip
    motion = Motion.from_pose(
        result.root_pos, result.root_quat, dof_to_joint_quat(result.dof_pos), fps=source.fps, target_fps=None
    )
    motion.meta.update(
        {"retarget_map": joint_map.name, "retarget_scale": scale, "retarget_error_mm": result.mean_error * 1000,
         "retarget_max_error_mm": result.max_error * 1000}
    )  # fmt: skip
    return motion
