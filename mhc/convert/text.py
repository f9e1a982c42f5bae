"""Text-to-motion outputs → keypoint directives.

Reads HumanML3D-format joint positions, (T, 22, 3) at 20 fps, y up, facing +z: a plain .npy array (HumanML3D
`new_joints`), a T2M-GPT array (1, T, 22, 3), or an MDM `results.npy` dict (motion (N, 22, 3, T_max), lengths,
text), one directive per sample. Output: global positions of our bodies (the `keypoints` mask).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mhc.convert.common import Y_UP_FACING_Z
from mhc.convert.keypoints import floor_and_scale, keypoint_directive, map_to_bodies
from mhc.directive import Directive

TEXT_FPS = 20.0


def read_text_motions(path: str | Path) -> list[tuple[str, np.ndarray, str]]:
    """[(sample name, joints (T, 22, 3), prompt)] of a text-to-motion output file."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=True)  # MDM saves a pickled dict; read only files you trust
    except Exception as exc:
        raise ValueError(f"{path}: not a readable .npy ({type(exc).__name__}: {exc})") from None
    if data.dtype == object and data.shape == ():
        d = data.item()
        if not isinstance(d, dict) or "motion" not in d or "lengths" not in d:
            raise ValueError(f"{path}: an object array that is not an MDM results dict (motion, lengths)")
        motion, lengths = np.asarray(d["motion"]), np.asarray(d["lengths"])
        texts = list(d.get("text", [""] * len(lengths)))
        if motion.ndim != 4 or motion.shape[1:3] != (22, 3):
            raise ValueError(f"{path}: MDM motion must be (N, 22, 3, T), got {motion.shape}")
        return [(f"{path.stem}_{i}", motion[i, :, :, : int(lengths[i])].transpose(2, 0, 1), str(texts[i]))
                for i in range(motion.shape[0])]  # fmt: skip
    array = np.asarray(data, dtype=np.float64)
    if array.ndim == 4 and array.shape[0] == 1:
        array = array[0]
    if array.ndim != 3 or array.shape[1:] != (22, 3):
        raise ValueError(f"{path}: expected (T, 22, 3) HumanML3D joints (or (1, T, 22, 3), or an MDM dict), "
                         f"got {array.shape}")  # fmt: skip
    return [(path.stem, array, "")]


def text_directives(path: str | Path, fps: float = TEXT_FPS, scale: bool = True) -> list[Directive]:
    """One keypoint directive per sample in the file."""
    out = []
    for name, joints, prompt in read_text_motions(path):
        if joints.shape[0] < 2:
            raise ValueError(f"{path}: sample {name} has {joints.shape[0]} frames")
        if not np.isfinite(joints).all():
            raise ValueError(f"{path}: sample {name} has non-finite joint positions")
        z_up = joints @ Y_UP_FACING_Z.T
        pos, given = map_to_bodies(z_up, np.ones(joints.shape[:2], dtype=bool), "humanml3d22")
        pos, factor = floor_and_scale(pos, given, scale)
        times = np.arange(joints.shape[0]) / fps
        provenance = {"source": str(path), "prompt": prompt, "source_fps": fps, "scale": factor,
                      "joint_map": "humanml3d22"}  # fmt: skip
        out.append(keypoint_directive(pos, given, times, "text", name, provenance, sigma_frames=0.0))
    return out
