"""poselib reader: our global positions against an FK of the file's own skeleton tree (scipy rotations)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mhc.formats import MotionFormatError, poselib, read_motion
from mhc.humanoid import spec
from mhc.motion import Motion
from tests.conftest import shared_file

CLIPS = ["walk", "run", "dance", "hop", "cartwheel", "backflip"]


def _file_fk(data: dict) -> np.ndarray:
    """Global positions (T, J, 3) from the file's own tree, with scipy as the rotation library."""
    rot, trans = data["rotation"]["arr"], data["root_translation"]["arr"]
    tree = data["skeleton_tree"]
    parents, offsets = tree["parent_indices"]["arr"], tree["local_translation"]["arr"]
    pos = np.zeros(rot.shape[:2] + (3,))
    glob = [None] * rot.shape[1]
    for j, parent in enumerate(parents):
        if parent < 0:
            glob[j], pos[:, j] = Rotation.from_quat(rot[:, j]), trans
        else:
            pos[:, j] = pos[:, parent] + glob[parent].apply(offsets[j])
            glob[j] = glob[parent] * Rotation.from_quat(rot[:, j])
    return pos


@pytest.mark.parametrize("clip", CLIPS)
def test_global_positions_match_the_file_skeleton(clip):
    path = shared_file("mocap", "ase_poselib", f"amp_humanoid_{clip}.npy")
    data = poselib.load_dict(path)
    reference = _file_fk(data)
    names = list(data["skeleton_tree"]["node_names"])
    ours = poselib.read(path)
    # Compare at the file's own rate: rebuild from the same pose without resampling.
    import torch

    rot = torch.from_numpy(np.asarray(data["rotation"]["arr"], dtype=np.float64))
    same_rate = Motion.from_pose(
        torch.from_numpy(data["root_translation"]["arr"]), rot[:, 0], rot, fps=data["fps"], target_fps=None
    )
    order = [names.index(b) for b in spec.BODY_NAMES]
    assert np.abs(same_rate.channel("global_pos").numpy() - reference[:, order]).max() < 1e-3
    assert ours.fps == 30.0
    assert ours.num_frames == int((len(rot) - 1) / data["fps"] * 30 + 1e-3) + 1


def test_sword_and_shield_variant_drops_the_extra_bodies(tmp_path):
    data = poselib.load_dict(shared_file("mocap", "ase_poselib", "amp_humanoid_walk.npy"))
    tree = data["skeleton_tree"]
    names = list(tree["node_names"])
    # The 17-body layout: sword under right_hand, shield under left_lower_arm, with a wrist rotation on right_hand.
    names17 = names + ["sword", "shield"]
    parents17 = np.concatenate(
        [tree["parent_indices"]["arr"], [names.index("right_hand"), names.index("left_lower_arm")]]
    )
    offsets17 = np.concatenate([tree["local_translation"]["arr"], [[0.1, 0, 0], [0, 0.05, -0.1]]]).astype(np.float32)
    rot = data["rotation"]["arr"]
    rot17 = np.concatenate([rot, np.tile([[0.0, 0.0, 0.0, 1.0]], (rot.shape[0], 2, 1))], axis=1).astype(np.float32)
    rot17[:, names.index("right_hand")] = Rotation.from_euler("x", 0.7).as_quat()
    variant = dict(data)
    variant["rotation"] = {"arr": rot17}
    variant["skeleton_tree"] = {
        "node_names": names17,
        "parent_indices": {"arr": parents17},
        "local_translation": {"arr": offsets17},
    }
    path = tmp_path / "sword_shield.npy"
    np.save(path, variant, allow_pickle=True)
    ours, plain = read_motion(path), read_motion(shared_file("mocap", "ase_poselib", "amp_humanoid_walk.npy"))
    assert ours.meta["dropped_nodes"] == ["sword", "shield"]
    assert np.abs(ours.channel("global_pos").numpy() - plain.channel("global_pos").numpy()).max() < 1e-6


def test_a_tpose_is_a_one_frame_clip():
    motion = read_motion(shared_file("mocap", "ase_poselib", "amp_humanoid_tpose.npy"))
    assert motion.num_frames == 1


def test_corrupt_file_gets_one_line_error(tmp_path):
    bad = tmp_path / "broken.npy"
    bad.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(MotionFormatError, match="broken.npy: not a poselib"):
        read_motion(bad)
    np.save(tmp_path / "plain.npy", np.zeros((3, 4)))
    with pytest.raises(MotionFormatError, match="not a poselib SkeletonMotion"):
        read_motion(tmp_path / "plain.npy")
