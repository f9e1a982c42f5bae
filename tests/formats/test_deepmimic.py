"""DeepMimic reader against PyBullet's own DeepMimic humanoid posed from the same frames."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pybullet_data
import pytest
import torch

from mhc.formats import MotionFormatError, deepmimic, read_motion
from mhc.formats.base import y_up_vectors_to_z_up
from mhc.humanoid import spec
from mhc.kinematics import forward_kinematics
from tests.conftest import DEEPMIMIC_DIR

# PyBullet humanoid.urdf link names → our bodies
LINKS = {"chest": "torso", "neck": "head", "right_hip": "right_thigh", "right_knee": "right_shin",
         "right_ankle": "right_foot", "right_shoulder": "right_upper_arm", "right_elbow": "right_lower_arm",
         "right_wrist": "right_hand", "left_hip": "left_thigh", "left_knee": "left_shin", "left_ankle": "left_foot",
         "left_shoulder": "left_upper_arm", "left_elbow": "left_lower_arm", "left_wrist": "left_hand"}  # fmt: skip
FILE_ORDER = ["chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
              "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow"]  # fmt: skip
CLIPS = sorted(DEEPMIMIC_DIR.glob("humanoid3d_*.txt"))


@pytest.fixture(scope="module")
def bullet_humanoid():
    client = p.connect(p.DIRECT)
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    robot = p.loadURDF("humanoid/humanoid.urdf", globalScaling=0.25, useFixedBase=True,
                       flags=p.URDF_MAINTAIN_LINK_ORDER, physicsClientId=client)  # fmt: skip
    joints = {
        p.getJointInfo(robot, j, physicsClientId=client)[12].decode(): j
        for j in range(p.getNumJoints(robot, physicsClientId=client))
    }
    yield client, robot, joints
    p.disconnect(client)


def _pose_reference(client, robot, joints, frame: np.ndarray) -> dict[str, np.ndarray]:
    """Pose humanoid.urdf (y-up) from a raw frame; return link-frame positions turned to z-up, by our body."""
    p.resetBasePositionAndOrientation(robot, frame[1:4].tolist(), [*frame[5:8], frame[4]], physicsClientId=client)
    col = 8
    for name in FILE_ORDER:
        j = joints[name]
        if p.getJointInfo(robot, j, physicsClientId=client)[2] == p.JOINT_SPHERICAL:
            w, x, y, z = frame[col : col + 4]
            p.resetJointStateMultiDof(robot, j, [x, y, z, w], physicsClientId=client)
            col += 4
        else:
            p.resetJointState(robot, j, frame[col], physicsClientId=client)
            col += 1
    out = {}
    for link, body in LINKS.items():
        pos = np.asarray(p.getLinkState(robot, joints[link], physicsClientId=client)[4])
        out[body] = y_up_vectors_to_z_up(torch.from_numpy(pos)).numpy()
    return out


@pytest.mark.parametrize("clip", CLIPS, ids=[c.stem for c in CLIPS])
def test_matches_pybullet_deepmimic_humanoid(bullet_humanoid, clip):
    assert len(CLIPS) == 15
    table, _ = deepmimic.parse_frames(clip)
    pos, _ = forward_kinematics(*deepmimic.pose_from_frames(table))
    worst = 0.0
    for t in range(0, len(table), 5):
        ref = _pose_reference(*bullet_humanoid, table[t].numpy())
        worst = max(worst, max(np.abs(ref[b] - pos[t, spec.body_index(b)].numpy()).max() for b in ref))
    assert worst < 0.01  # the tolerance; measured ~2e-6 m


def test_reader_gives_30hz_and_loop_flag():
    motion = read_motion(DEEPMIMIC_DIR / "humanoid3d_walk.txt")
    assert motion.fps == 30.0 and motion.loop and motion.num_frames == 39
    assert not read_motion(DEEPMIMIC_DIR / "humanoid3d_getup_faceup.txt").loop


@pytest.mark.parametrize(
    "text, problem",
    [
        ('{"Loop": "wrap", "Frames": [[0.033, 1, 2]]}', "frame 0 has 3 values, expected 44"),
        ('{"Loop": "wrap", "Frames": []}', "zero frames"),
        ('{"Loop": "wrap", "Frames": [[0.03', "not a DeepMimic motion file"),
        ('{"Loop": "wrap"}', "no 'Frames'"),
        ('{"Frames": [[' + ", ".join(["NaN"] * 44) + "]]}", "non-finite"),
    ],
)
def test_bad_files_name_the_file_and_problem(tmp_path, text, problem):
    bad = tmp_path / "bad.txt"
    bad.write_text(text)
    with pytest.raises(MotionFormatError, match=problem) as info:
        read_motion(bad)
    assert str(bad) in str(info.value) and "\n" not in str(info.value)
