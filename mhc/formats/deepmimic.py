"""DeepMimic motion text (pybullet_data/data/motions/humanoid3d_*.txt), the embedded default.

JSON with "Loop" and "Frames"; each frame is [duration, root pos (3), root quat (wxyz), then per joint in file
order a quaternion (wxyz) for ball joints or an angle for hinges]. Axes are y-up; hinges turn about local z.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from mhc.formats.base import MotionFormatError, require_finite, y_up_quats_to_z_up, y_up_vectors_to_z_up
from mhc.humanoid import spec
from mhc.motion import Motion
from mhc.rotations import quat_from_axis_angle, quat_identity, quat_normalize

# (our body, DoF count in the file) in DeepMimic's frame order after the root.
FILE_JOINTS: tuple[tuple[str, int], ...] = (
    ("torso", 4), ("head", 4),
    ("right_thigh", 4), ("right_shin", 1), ("right_foot", 4), ("right_upper_arm", 4), ("right_lower_arm", 1),
    ("left_thigh", 4), ("left_shin", 1), ("left_foot", 4), ("left_upper_arm", 4), ("left_lower_arm", 1),
)  # fmt: skip
FRAME_WIDTH = 1 + 3 + 4 + sum(n for _, n in FILE_JOINTS)


def _wxyz_to_xyzw(q: torch.Tensor) -> torch.Tensor:
    return torch.cat((q[..., 1:], q[..., :1]), dim=-1)


def parse_frames(path: str | Path) -> tuple[torch.Tensor, bool]:
    """The frame table (T, 44) as float64 and the loop flag, validated."""
    try:
        doc = json.loads(Path(path).read_text().rstrip("\x00"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MotionFormatError(path, f"not a DeepMimic motion file ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict) or "Frames" not in doc:
        raise MotionFormatError(path, "no 'Frames' list (not a DeepMimic motion file)")
    rows = doc["Frames"]
    if not isinstance(rows, list) or not rows:
        raise MotionFormatError(path, "zero frames")
    bad = next((i for i, r in enumerate(rows) if not isinstance(r, list) or len(r) != FRAME_WIDTH), None)
    if bad is not None:
        width = len(rows[bad]) if isinstance(rows[bad], list) else "?"
        raise MotionFormatError(
            path, f"frame {bad} has {width} values, expected {FRAME_WIDTH} for the 15-body humanoid"
        )
    try:
        table = torch.tensor(rows, dtype=torch.float64)
    except (TypeError, ValueError) as exc:
        raise MotionFormatError(path, f"non-numeric frame values ({exc})") from None
    require_finite(path, "frame values", table)
    return table, str(doc.get("Loop", "none")).lower() == "wrap"


def read(path: str | Path) -> Motion:
    """Read a DeepMimic clip into a 30 Hz Motion (z-up)."""
    table, loop = parse_frames(path)
    durations = table[:, 0]
    dt = float(durations[:-1].median()) if len(table) > 1 else float(durations[0])
    if dt <= 0:
        raise MotionFormatError(path, f"frame duration {dt} is not positive")
    root_pos, root_quat, joint_quat = pose_from_frames(table)
    return Motion.from_pose(
        root_pos, root_quat, joint_quat, fps=1.0 / dt, name=Path(path).stem, source=str(path), loop=loop,
        meta={"format": "deepmimic", "source_fps": 1.0 / dt},
    )  # fmt: skip


def pose_from_frames(table: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Root positions (T, 3), root rotations (T, 4) and local rotations (T, J, 4), z-up xyzw, from (T, 44)."""
    root_pos = y_up_vectors_to_z_up(table[:, 1:4])
    root_quat = y_up_quats_to_z_up(quat_normalize(_wxyz_to_xyzw(table[:, 4:8])))
    joint_quat = quat_identity((table.shape[0], spec.NUM_BODIES), dtype=table.dtype)
    col = 8
    z_axis = torch.tensor([0.0, 0.0, 1.0], dtype=table.dtype)
    for body, width in FILE_JOINTS:
        values = table[:, col : col + width]
        if width == 4:
            local = quat_normalize(_wxyz_to_xyzw(values))
        else:
            local = quat_from_axis_angle(z_axis.expand(len(table), 3), values[:, 0])
        joint_quat[:, spec.body_index(body)] = y_up_quats_to_z_up(local)
        col += width
    return root_pos, root_quat, joint_quat
