"""ASE/poselib `SkeletonMotion` .npy: a pickled dict of plain arrays that numpy alone reads.

Keys used: rotation.arr (T, J, 4) local xyzw quaternions, root_translation.arr (T, 3) metres z-up, fps, and
skeleton_tree (node_names, parent_indices.arr, local_translation.arr). The 15-body AMP humanoid maps 1:1 onto ours;
the 17-body sword-and-shield variant adds `sword` and `shield`, which are dropped (with the right hand's wrist
rotation, which our humanoid does not have). Other skeletons (e.g. ASE's CMU T-pose) are retargeted by joint map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mhc.formats.base import MotionFormatError, require_finite
from mhc.humanoid import spec
from mhc.motion import Motion
from mhc.rotations import quat_normalize
from retarget import retarget_motion
from retarget.skeleton import SourceMotion, SourceSkeleton

EXTRA_NODES = ("sword", "shield")
SKELETON_TOLERANCE_M = 1e-3


def load_dict(path: str | Path) -> dict:
    """The pickled SkeletonMotion dict, validated to have the keys we read."""
    try:
        data = np.load(path, allow_pickle=True)
        data = data.item() if isinstance(data, np.ndarray) and data.dtype == object and data.shape == () else data
    except Exception as exc:  # numpy/pickle raise many types for a corrupt file
        raise MotionFormatError(path, f"not a poselib .npy file ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise MotionFormatError(path, "not a poselib SkeletonMotion (expected a pickled dict)")
    for key in ("rotation", "root_translation", "skeleton_tree"):
        if key not in data:
            raise MotionFormatError(path, f"missing key {key!r} (a SkeletonState without motion, or not poselib)")
    return data


def _arr(path, value, name) -> np.ndarray:
    arr = value["arr"] if isinstance(value, dict) else value
    try:
        return np.asarray(arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise MotionFormatError(path, f"{name} is not numeric") from None


def read(path: str | Path, retarget_map: str | None = None) -> Motion:
    """Read a poselib SkeletonMotion (or a one-pose SkeletonState) into a 30 Hz Motion.

    The AMP humanoid (15 or 17 bodies) converts exactly; any other skeleton is retarget with a joint map.
    """
    data = load_dict(path)
    tree = data["skeleton_tree"]
    names = [str(n) for n in tree["node_names"]]
    rotation = _arr(path, data["rotation"], "rotation")
    root_translation = _arr(path, data["root_translation"], "root_translation")
    if rotation.ndim == 2:  # a SkeletonState: one pose
        rotation, root_translation = rotation[None], root_translation.reshape(1, 3)
    if rotation.ndim != 3 or rotation.shape[1:] != (len(names), 4):
        raise MotionFormatError(path, f"rotation has shape {rotation.shape}, expected (T, {len(names)}, 4)")
    if rotation.shape[0] == 0:
        raise MotionFormatError(path, "zero frames")
    if root_translation.shape != (rotation.shape[0], 3):
        raise MotionFormatError(
            path, f"root_translation has shape {root_translation.shape}, expected ({rotation.shape[0]}, 3)"
        )
    local_quat = quat_normalize(torch.from_numpy(rotation))
    root_pos = torch.from_numpy(root_translation)
    require_finite(path, "rotation", local_quat)
    require_finite(path, "root_translation", root_pos)
    fps = float(data.get("fps", 30) or 30)
    if fps <= 0:
        raise MotionFormatError(path, f"fps {fps} is not positive")
    offsets = _arr(path, tree["local_translation"], "local_translation")
    meta = {"format": "poselib", "source_fps": fps}
    info = {"name": Path(path).stem, "source": str(path)}
    if _is_amp_humanoid(names) and retarget_map is None:
        keep = _our_body_columns(path, names, offsets)
        meta["dropped_nodes"] = [n for n in names if n in EXTRA_NODES]
        return Motion.from_pose(root_pos, local_quat[:, keep[0]], local_quat[:, keep], fps=fps, meta=meta, **info)
    parents = [int(p) for p in _arr(path, tree["parent_indices"], "parent_indices")]
    skeleton = SourceSkeleton(names, parents, torch.from_numpy(offsets))
    positions, source_fps = skeleton.pose(root_pos, local_quat, fps)
    source = SourceMotion(names, positions, source_fps, up_axis="z", skeleton=skeleton)
    motion = retarget_motion(source, retarget_map, path=path)
    motion.name, motion.source = info["name"], info["source"]
    motion.meta.update(meta)
    return motion


def _is_amp_humanoid(names: list[str]) -> bool:
    return set(spec.BODY_NAMES) <= set(names) and set(names) <= set(spec.BODY_NAMES) | set(EXTRA_NODES)


def _our_body_columns(path, names: list[str], local_translation: np.ndarray) -> list[int]:
    """Columns of the file's nodes in our body order, after checking the skeleton is ours."""
    keep = [names.index(b) for b in spec.BODY_NAMES]
    offsets = local_translation[keep]
    diff = np.abs(offsets[1:] - np.asarray(spec.OFFSETS)[1:]).max()
    if diff > SKELETON_TOLERANCE_M:
        raise MotionFormatError(path, f"bone offsets differ from the mhc humanoid by {diff * 1000:.1f} mm")
    return keep
