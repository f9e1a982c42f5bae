"""SMPL parameters: AMASS-style .npz (poses, trans, mocap_framerate; z-up) and AIST++ .pkl (smpl_poses,
smpl_trans, smpl_scaling; y-up, trans / scaling = metres).

No SMPL model file can be shipped, so the body is the mean-shape rest skeleton in retarget/maps/smpl24.yaml
(its joint offsets); shape parameters (betas) are ignored. The posed joints are retargeted like BVH.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import torch

from mhc.formats.base import MotionFormatError, require_finite
from mhc.motion import TARGET_FPS, Motion
from mhc.rotations import exp_map_to_quat
from retarget import retarget_motion
from retarget.maps import get_map
from retarget.skeleton import SourceMotion, SourceSkeleton

NUM_SMPL_JOINTS = 24
AISTPP_FPS = 60.0


def _load_params(path: Path) -> tuple[np.ndarray, np.ndarray, float, str]:
    """(poses (T, >=72) axis-angle, trans (T, 3) metres, fps, up axis) from an AMASS npz or AIST++ pkl."""
    try:
        if path.suffix == ".pkl":
            with open(path, "rb") as f:
                doc = pickle.load(f)
            keys = ("smpl_poses", "smpl_trans")
        else:
            doc = dict(np.load(path, allow_pickle=False))
            keys = ("poses", "trans")
    except Exception as exc:  # pickle and zip raise many types for a corrupt file
        raise MotionFormatError(path, f"not an SMPL parameter file ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict) or any(k not in doc for k in keys):
        raise MotionFormatError(
            path,
            f"missing SMPL keys {list(keys)} (found {sorted(doc) if isinstance(doc, dict) else type(doc).__name__})",
        )
    poses, trans = np.asarray(doc[keys[0]], dtype=np.float64), np.asarray(doc[keys[1]], dtype=np.float64)
    if path.suffix == ".pkl":
        return poses, trans / float(np.ravel(doc.get("smpl_scaling", [1.0]))[0]), AISTPP_FPS, "y"
    return poses, trans, float(doc.get("mocap_framerate", doc.get("mocap_frame_rate", 30.0))), "z"


def to_source_motion(path: str | Path, target_fps: float | None = TARGET_FPS) -> SourceMotion:
    """Posed SMPL-24 joints (T, 24, 3) in metres from a parameter file."""
    path = Path(path)
    poses, trans, fps, up = _load_params(path)
    if poses.ndim != 2 or poses.shape[1] < NUM_SMPL_JOINTS * 3 or trans.shape != (poses.shape[0], 3):
        raise MotionFormatError(path, f"poses {poses.shape} / trans {trans.shape}: expected (T, >=72) and (T, 3)")
    if poses.shape[0] == 0:
        raise MotionFormatError(path, "zero frames")
    skeleton_doc = get_map("smpl24").skeleton
    units = get_map("smpl24").units_to_m
    skeleton = SourceSkeleton(list(skeleton_doc["names"]), list(skeleton_doc["parents"]),
                              torch.tensor(skeleton_doc["offsets"], dtype=torch.float64) * units)  # fmt: skip
    local_quat = exp_map_to_quat(torch.from_numpy(poses[:, : NUM_SMPL_JOINTS * 3]).reshape(-1, NUM_SMPL_JOINTS, 3))
    root = torch.from_numpy(trans) + skeleton.offsets[0]
    require_finite(path, "poses", local_quat)
    require_finite(path, "trans", root)
    positions, fps = skeleton.pose(root, local_quat, fps, target_fps)
    return SourceMotion(skeleton.names, positions, fps, up_axis=up, skeleton=skeleton, units_to_m=1.0)


def read(path: str | Path) -> Motion:
    """Read SMPL parameters and retarget them onto the mhc humanoid."""
    source = to_source_motion(path)
    motion = retarget_motion(source, "smpl24", path=path)
    motion.name, motion.source = Path(path).stem, str(path)
    motion.meta.update({"format": "smpl"})
    return motion
