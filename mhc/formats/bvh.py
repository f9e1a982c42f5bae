"""BVH: any hierarchy, channel order and unit; retargeted onto the mhc humanoid with a joint map from retarget/maps.

Rotation channels compose intrinsically in the order listed (e.g. "Zrotation Xrotation Yrotation" is
R = Rz Rx Ry), in degrees. A joint with position channels uses them as its local translation instead of OFFSET.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch

from mhc.formats.base import MotionFormatError, require_finite
from mhc.motion import TARGET_FPS, Motion
from mhc.rotations import quat_from_axis_angle, quat_identity, quat_mul
from retarget import retarget_motion
from retarget.skeleton import SourceMotion, SourceSkeleton

_AXES = {"X": 0, "Y": 1, "Z": 2}


@dataclass
class BvhJoint:
    """One joint of the hierarchy (an End Site is a joint with no channels)."""

    name: str
    parent: int
    offset: tuple[float, float, float]
    channels: list[str] = field(default_factory=list)


@dataclass
class BvhFile:
    """A parsed BVH: joints in file order, the frame table (T, C) and the frame time (s)."""

    joints: list[BvhJoint]
    values: torch.Tensor
    frame_time: float


def parse(path: str | Path) -> BvhFile:
    """Parse a BVH file; a malformed one raises MotionFormatError naming the problem."""
    try:
        tokens = Path(path).read_text(errors="strict").split()
    except (OSError, UnicodeDecodeError) as exc:
        raise MotionFormatError(path, f"cannot read BVH ({exc})") from None
    if not tokens or tokens[0] != "HIERARCHY":
        raise MotionFormatError(path, "not a BVH file (no HIERARCHY)")
    try:
        joints, pos = _parse_hierarchy(tokens, 1)
        return _parse_motion(path, tokens, pos, joints)
    except MotionFormatError:
        raise
    except IndexError:
        raise MotionFormatError(path, "malformed BVH (the file ends inside the HIERARCHY or MOTION header)") from None
    except ValueError as exc:
        raise MotionFormatError(path, f"malformed BVH ({exc})") from None


def _parse_hierarchy(tokens: list[str], pos: int) -> tuple[list[BvhJoint], int]:
    joints: list[BvhJoint] = []
    stack: list[int] = []
    while tokens[pos] != "MOTION":
        tok = tokens[pos]
        if tok in ("ROOT", "JOINT"):
            joints.append(BvhJoint(tokens[pos + 1], stack[-1] if stack else -1, (0.0, 0.0, 0.0)))
            pos += 2
        elif tok == "End":
            joints.append(BvhJoint(f"{joints[stack[-1]].name}_end", stack[-1], (0.0, 0.0, 0.0)))
            pos += 2
        elif tok == "{":
            stack.append(len(joints) - 1)
            pos += 1
        elif tok == "}":
            stack.pop()
            pos += 1
        elif tok == "OFFSET":
            joints[stack[-1]].offset = tuple(float(v) for v in tokens[pos + 1 : pos + 4])
            pos += 4
        elif tok == "CHANNELS":
            count = int(tokens[pos + 1])
            joints[stack[-1]].channels = tokens[pos + 2 : pos + 2 + count]
            pos += 2 + count
        else:
            raise ValueError(f"unexpected token {tok!r}")
    if stack or not joints:
        raise ValueError("unbalanced braces in HIERARCHY")
    return joints, pos


def _parse_motion(path, tokens: list[str], pos: int, joints: list[BvhJoint]) -> BvhFile:
    if tokens[pos + 1] != "Frames:" or tokens[pos + 3 : pos + 5] != ["Frame", "Time:"]:
        raise ValueError("MOTION header must be 'Frames: N' then 'Frame Time: dt'")
    num_frames, frame_time = int(tokens[pos + 2]), float(tokens[pos + 5])
    width = sum(len(j.channels) for j in joints)
    data = tokens[pos + 6 :]
    if num_frames <= 0:
        raise MotionFormatError(path, "zero frames")
    if frame_time <= 0:
        raise MotionFormatError(path, f"frame time {frame_time} is not positive")
    if len(data) < num_frames * width:
        raise MotionFormatError(
            path,
            f"truncated: {len(data)} values for {num_frames} frames x {width} channels ({len(data) // width} full frames)",
        )
    values = torch.tensor([float(v) for v in data[: num_frames * width]], dtype=torch.float64).reshape(
        num_frames, width
    )
    require_finite(path, "channel values", values)
    return BvhFile(joints, values, frame_time)


def to_source_motion(bvh: BvhFile, up_axis: str = "y", target_fps: float | None = TARGET_FPS) -> SourceMotion:
    """Joint positions (T, J, 3) in file units by FK over the BVH hierarchy, resampled to target_fps first."""
    num_frames = bvh.values.shape[0]
    skeleton = SourceSkeleton(
        [j.name for j in bvh.joints],
        [j.parent for j in bvh.joints],
        torch.tensor([j.offset for j in bvh.joints], dtype=torch.float64),
    )
    local_quat = quat_identity((num_frames, len(bvh.joints)), dtype=torch.float64)
    local_trans = skeleton.offsets.expand(num_frames, -1, -1).clone()
    col = 0
    eye = torch.eye(3, dtype=torch.float64)
    for j, joint in enumerate(bvh.joints):
        for channel in joint.channels:
            axis, kind = _AXES[channel[0].upper()], channel[1:].lower()
            if kind == "position":
                local_trans[:, j, axis] = bvh.values[:, col]
            elif kind == "rotation":
                step = quat_from_axis_angle(eye[axis].expand(num_frames, 3), torch.deg2rad(bvh.values[:, col]))
                local_quat[:, j] = quat_mul(local_quat[:, j], step)
            else:
                raise ValueError(f"unknown channel {channel!r}")
            col += 1
    positions, fps = skeleton.pose(local_trans[:, 0], local_quat, 1.0 / bvh.frame_time, target_fps, local_trans)
    return SourceMotion(skeleton.names, positions, fps, up_axis=up_axis, skeleton=skeleton)


def read(path: str | Path, retarget_map: str | None = None, up_axis: str = "y") -> Motion:
    """Read a BVH and retarget it onto the mhc humanoid (map picked by joint names unless given)."""
    bvh = parse(path)
    try:
        source = to_source_motion(bvh, up_axis)
    except ValueError as exc:
        raise MotionFormatError(path, str(exc)) from None
    motion = retarget_motion(source, retarget_map, path=path)
    motion.name, motion.source = Path(path).stem, str(path)
    motion.meta.update({"format": "bvh", "source_fps": 1.0 / bvh.frame_time})
    return motion
