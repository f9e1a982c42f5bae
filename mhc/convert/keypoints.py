"""3D keypoints of any common skeleton → global (or root-relative) body positions of our 15 bodies → Directive.

Joint maps (name → source joint indices) for MediaPipe 33, COCO 17, SMPL 24 and HumanML3D 22. Our bodies sit at
their joints: pelvis = the hip midpoint, head = the neck joint (the shoulder midpoint, or SMPL's neck), torso =
51 % of the way from the pelvis to the neck (our spine-to-neck ratio), upper_arm/lower_arm/hand = shoulder/
elbow/wrist, thigh/shin/foot = hip/knee/ankle. A body is given in a frame only when all its source joints are.

Steps: axes → z-up; scale so the median leg length (hip-knee-ankle) is ours (0.831 m), unless disabled; floor
so the 5th-percentile ankle height is our standing ankle height (0.05 m); Gaussian smoothing over valid frames;
resampling to 30 Hz; frames before the first and after the last detection dropped.
"""

from __future__ import annotations

import numpy as np

from mhc.convert.common import directive_from_channels, resample_linear, resample_times, smooth, zero_pose_positions
from mhc.directive import Directive
from mhc.humanoid import spec

# source joint names → indices, per skeleton; each entry of BODY_SOURCES names joints in this vocabulary
_NAMES = {
    "mediapipe33": {"l_shoulder": 11, "r_shoulder": 12, "l_elbow": 13, "r_elbow": 14, "l_wrist": 15, "r_wrist": 16,
                    "l_hip": 23, "r_hip": 24, "l_knee": 25, "r_knee": 26, "l_ankle": 27, "r_ankle": 28, "head_top": 0},
    "coco17": {"l_shoulder": 5, "r_shoulder": 6, "l_elbow": 7, "r_elbow": 8, "l_wrist": 9, "r_wrist": 10,
               "l_hip": 11, "r_hip": 12, "l_knee": 13, "r_knee": 14, "l_ankle": 15, "r_ankle": 16, "head_top": 0},
    "smpl24": {"l_hip": 1, "r_hip": 2, "l_knee": 4, "r_knee": 5, "l_ankle": 7, "r_ankle": 8, "neck": 12,
               "l_shoulder": 16, "r_shoulder": 17, "l_elbow": 18, "r_elbow": 19, "l_wrist": 20, "r_wrist": 21,
               "head_top": 15},
}  # fmt: skip
_NAMES["humanml3d22"] = dict(_NAMES["smpl24"])
JOINT_COUNTS = {"mediapipe33": 33, "coco17": 17, "smpl24": 24, "humanml3d22": 22}
TORSO_FRACTION = 0.51  # our torso joint: 0.236 m of the 0.460 m from the pelvis to the neck joint
LEG_LENGTH = 0.831  # m, thigh + shin
ANKLE_HEIGHT = 0.05  # m, our standing ankle joint above the floor
_SIDES = {"right": "r", "left": "l"}


def _neck(skeleton: str) -> list[str]:
    return ["neck"] if "neck" in _NAMES[skeleton] else ["l_shoulder", "r_shoulder"]


def body_sources(skeleton: str) -> dict[str, list[str]]:
    """Our body → the source joints it is the mean of (the torso is handled apart)."""
    out = {"pelvis": ["l_hip", "r_hip"], "head": _neck(skeleton)}
    for side, s in _SIDES.items():
        out.update({f"{side}_upper_arm": [f"{s}_shoulder"], f"{side}_lower_arm": [f"{s}_elbow"],
                    f"{side}_hand": [f"{s}_wrist"], f"{side}_thigh": [f"{s}_hip"], f"{side}_shin": [f"{s}_knee"],
                    f"{side}_foot": [f"{s}_ankle"]})  # fmt: skip
    return out


def check_skeleton(skeleton: str, points: np.ndarray) -> None:
    if skeleton not in JOINT_COUNTS:
        raise ValueError(f"unknown joint map {skeleton!r}; valid: {', '.join(JOINT_COUNTS)}")
    if points.ndim != 3 or points.shape[2] != 3 or points.shape[1] != JOINT_COUNTS[skeleton]:
        raise ValueError(f"keypoints must be (T, {JOINT_COUNTS[skeleton]}, 3) for {skeleton}, got {points.shape}")


def map_to_bodies(points: np.ndarray, valid: np.ndarray, skeleton: str) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (T, K, 3) with validity (T, K) → our body positions (T, J, 3) and given (T, J)."""
    check_skeleton(skeleton, points)
    names = _NAMES[skeleton]
    t = points.shape[0]
    pos, given = np.zeros((t, spec.NUM_BODIES, 3)), np.zeros((t, spec.NUM_BODIES), dtype=bool)
    for body, sources in body_sources(skeleton).items():
        idx = [names[s] for s in sources]
        b = spec.body_index(body)
        pos[:, b] = points[:, idx].mean(1)
        given[:, b] = valid[:, idx].all(1)
    pelvis, neck, torso = (spec.body_index(n) for n in ("pelvis", "head", "torso"))
    pos[:, torso] = pos[:, pelvis] + TORSO_FRACTION * (pos[:, neck] - pos[:, pelvis])
    given[:, torso] = given[:, pelvis] & given[:, neck]
    return pos, given


def leg_length(pos: np.ndarray, given: np.ndarray) -> float:
    """Median over frames and sides of hip-knee + knee-ankle (NaN when no frame has a whole leg)."""
    lengths = []
    for side in _SIDES:
        h, k, a = (spec.body_index(f"{side}_{b}") for b in ("thigh", "shin", "foot"))
        ok = given[:, h] & given[:, k] & given[:, a]
        lengths += list(np.linalg.norm(pos[ok, h] - pos[ok, k], axis=-1) + np.linalg.norm(pos[ok, k] - pos[ok, a], axis=-1))
    return float(np.median(lengths)) if lengths else float("nan")


def floor_and_scale(pos: np.ndarray, given: np.ndarray, scale: bool = True) -> tuple[np.ndarray, float]:
    """Z-up positions scaled to our leg length (optional) and lifted so the feet stand on z = 0."""
    factor = 1.0
    if scale:
        legs = leg_length(pos, given)
        if not np.isfinite(legs) or legs <= 0.1:
            raise ValueError("cannot scale: no frame shows a whole leg (use --no-scale)")
        factor = LEG_LENGTH / legs
    pos = pos * factor
    feet = [spec.body_index(f"{s}_foot") for s in _SIDES]
    heights = pos[:, feet, 2][given[:, feet]]
    if heights.size == 0:
        raise ValueError("cannot find the floor: no frame shows an ankle")
    pos[..., 2] += ANKLE_HEIGHT - np.percentile(heights, 5)
    return pos, factor


def keypoint_directive(pos: np.ndarray, given: np.ndarray, times: np.ndarray, modality: str, name: str,
                       provenance: dict, sigma_frames: float = 1.0, root_relative: bool = False) -> Directive:  # fmt: skip
    """A directive from z-up, floored body positions (T, J, 3) / given (T, J) at times (T,) seconds.

    root_relative: the positions carry no true root translation (monocular video); the directive then gives
    root-relative body positions in the heading frame (local_pos), the pelvis height and the heading."""
    detected = given.any(1)
    if not detected.any():
        raise ValueError("no person detected in any frame")
    first, last = np.flatnonzero(detected)[[0, -1]]
    pos, given, times = pos[first : last + 1], given[first : last + 1], times[first : last + 1]
    pos = smooth(pos, np.repeat(given[..., None], 3, -1), sigma_frames)
    if len(times) < 2:
        raise ValueError("only one frame with a detection")
    new_times = resample_times(times)
    pos30, given30 = resample_linear(times, pos, new_times, np.repeat(given[..., None], 3, -1))
    given30 = given30.all(-1)
    fps = 30.0
    if not root_relative:
        return directive_from_channels({"global_pos": (pos30, given30[..., None])}, fps, modality, name, provenance)
    return _root_relative_directive(pos30, given30, fps, modality, name, provenance)


def _root_relative_directive(pos, given, fps, modality, name, provenance) -> Directive:
    pelvis = spec.body_index("pelvis")
    right, left = spec.body_index("right_thigh"), spec.body_index("left_thigh")
    across = pos[:, left] - pos[:, right]  # points to the body's left; forward = left rotated -90° about z
    yaw = np.arctan2(-across[:, 0], across[:, 1])
    heading_ok = given[:, left] & given[:, right]
    c, s = np.cos(-yaw)[:, None], np.sin(-yaw)[:, None]
    rel = pos - pos[:, pelvis : pelvis + 1]
    local = np.stack((c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1], rel[..., 2]), -1)
    root_ok = given[:, pelvis] & heading_ok
    height = np.zeros((pos.shape[0], 3))
    height[:, 2] = pos[:, pelvis, 2]
    height_given = np.zeros((pos.shape[0], 3), dtype=bool)
    height_given[:, 2] = given[:, pelvis]
    channels = {
        "local_pos": (local, (given & root_ok[:, None])[..., None]),
        "root_pos": (height, height_given),
        "root_heading": (np.stack((np.cos(yaw), np.sin(yaw)), -1), heading_ok[:, None]),
    }
    return directive_from_channels(channels, fps, modality, name, provenance)


def standing_reference() -> np.ndarray:
    """Our standing body positions (J, 3), for plausibility checks."""
    return zero_pose_positions()
