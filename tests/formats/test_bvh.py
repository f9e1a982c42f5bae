"""BVH parser against hand-worked and scipy-computed positions; retargeting quality and errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mhc.formats import MotionFormatError, bvh, read_motion
from mhc.humanoid import spec
from retarget import retarget_motion
from retarget.skeleton import SourceMotion
from tests.conftest import DEEPMIMIC_DIR, shared_file

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Arm
  {
    OFFSET 10 0 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 90 0 0 0 0 0
0 0 0 30 40 50 10 20 60
"""


def test_tiny_hierarchy_by_hand_and_against_scipy(tmp_path):
    path = tmp_path / "tiny.bvh"
    path.write_text(TINY)
    parsed = bvh.parse(path)
    assert [j.name for j in parsed.joints] == ["Hips", "Arm", "Arm_end"] and parsed.frame_time == 0.5
    source = bvh.to_source_motion(parsed, target_fps=None)
    # frame 0 by hand: root at (1,2,3) turned 90° about z; Arm at root + Rz(90)(10,0,0) = (1,12,3)
    assert np.allclose(source.positions[0, 1].numpy(), [1, 12, 3], atol=1e-9)
    # frame 1 against scipy: intrinsic rotations in channel order
    root = Rotation.from_euler("ZXY", [30, 40, 50], degrees=True)
    arm = root * Rotation.from_euler("YXZ", [10, 20, 60], degrees=True)
    end = root.apply([10, 0, 0]) + arm.apply([0, 5, 0])
    assert np.allclose(source.positions[1, 2].numpy(), end, atol=1e-9)


@pytest.mark.parametrize(
    "edit, problem",
    [
        (lambda s: s.replace("0 0 0 30 40 50 10 20 60\n", ""), "truncated"),
        (lambda s: s.replace("Frames: 2", "Frames: 0"), "zero frames"),
        (lambda s: s.replace("30 40", "nan 40"), "non-finite"),
        (lambda s: s.replace("HIERARCHY", "HIERARCHX"), "not a BVH"),
        (lambda s: s.replace("  }\n}\nMOTION", "MOTION"), "malformed"),
    ],
)
def test_malformed_bvh_errors(tmp_path, edit, problem):
    path = tmp_path / "bad.bvh"
    path.write_text(edit(TINY))
    with pytest.raises(MotionFormatError, match=problem):
        read_motion(path)


def test_unmappable_skeleton_is_a_clear_error(tmp_path):
    path = tmp_path / "tiny.bvh"
    path.write_text(TINY)
    with pytest.raises(MotionFormatError, match="no joint map in retarget/maps fits its 3 joints"):
        read_motion(path)


def test_retargeting_our_own_positions_recovers_them():
    """Self-test of the IK: our walk's global positions, as a source skeleton, come back within a few mm."""
    walk = read_motion(DEEPMIMIC_DIR / "humanoid3d_walk.txt")
    source = SourceMotion(list(spec.BODY_NAMES), walk.channel("global_pos").double(), walk.fps, up_axis="z")
    again = retarget_motion(source, "mhc")
    assert again.meta["retarget_scale"] == pytest.approx(1.0, abs=1e-4)
    assert again.meta["retarget_error_mm"] < 10.0
    assert (again.channel("global_pos") - walk.channel("global_pos")).norm(dim=-1).mean() < 0.01


@pytest.mark.parametrize(
    "parts, frames, map_name",
    [
        (("mocap", "bvh", "bandai1_walk_normal_001.bvh"), 195, "bandai"),
        (("mocap", "smpl_aistpp", "momask_template_smpl22_meters.bvh"), 360, "mixamo22"),
    ],
)
def test_real_bvh_retargets_onto_the_humanoid(parts, frames, map_name):
    motion = read_motion(shared_file(*parts))
    assert motion.num_frames == frames and motion.fps == 30.0 and motion.meta["retarget_map"] == map_name
    assert motion.meta["retarget_error_mm"] < 80.0  # bone-length and joint-placement differences; see docs
    # The pelvis follows the source's hips: the walk travels forward more than a metre.
    travel = (motion.channel("root_pos")[-1, :2] - motion.channel("root_pos")[0, :2]).norm()
    if "walk" in parts[-1]:
        assert travel > 1.0
    # knees bend the human way and stay within their limits
    knee = motion.channel("dof_pos")[:, list(spec.dof_names()).index("right_knee")]
    assert knee.min() > -0.05 and knee.max() < 2.8
