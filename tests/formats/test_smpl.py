"""SMPL reader: AIST++ pkl against the same clip's SMPL-24 BVH, and a synthetic AMASS npz."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from mhc.formats import MotionFormatError, bvh, read_motion, smpl
from tests.conftest import shared_file

PKL = ("mocap", "smpl_aistpp", "aistpp_gBR_sBM_cAll_d04_mBR0_ch01.pkl")
BVH24 = ("mocap", "smpl_aistpp", "aistpp_gBR_sBM_cAll_d04_mBR0_ch01_smpl24.bvh")


def _root_relative(positions: torch.Tensor) -> torch.Tensor:
    return positions - positions[:, :1]


def test_pkl_joints_match_the_smpl24_bvh_of_the_same_clip():
    """Axis-angle through our SMPL FK vs ZYX Euler through the BVH parser: two encodings, one motion."""
    from_pkl = smpl.to_source_motion(shared_file(*PKL))
    from_bvh = bvh.to_source_motion(bvh.parse(shared_file(*BVH24)))
    order = [from_bvh.names.index(n) for n in from_pkl.names]
    diff = _root_relative(from_pkl.positions) - _root_relative(from_bvh.positions[:, order] * 0.01)
    assert diff.abs().max() < 2e-3  # metres; measured 0.8 mm


def test_amass_npz_gives_the_same_body_as_the_pkl(tmp_path):
    """A synthetic AMASS-style file (z-up, 156 pose values, 60 fps) built from the real AIST++ clip."""
    with open(shared_file(*PKL), "rb") as f:
        doc = pickle.load(f)
    poses = doc["smpl_poses"][:120].astype(np.float64)
    trans = doc["smpl_trans"][:120] / doc["smpl_scaling"][0]
    to_z_up = Rotation.from_euler("x", 90, degrees=True)  # AIST++ y-up world → AMASS z-up world
    poses[:, :3] = (to_z_up * Rotation.from_rotvec(poses[:, :3])).as_rotvec()
    amass = np.concatenate([poses, np.zeros((120, 84))], axis=1)
    path = tmp_path / "synthetic_amass.npz"
    np.savez(path, poses=amass, trans=to_z_up.apply(trans), mocap_framerate=60.0, betas=np.zeros(16))
    a = smpl.to_source_motion(path).to_z_up_metres(1.0)
    b = smpl.to_source_motion(shared_file(*PKL)).to_z_up_metres(1.0)[: a.shape[0]]
    # Rest offsets are posed in the SMPL frame by both; only the pelvis offset is turned by the world change.
    assert torch.allclose(_root_relative(a), _root_relative(b), atol=1e-6)
    motion = read_motion(path)
    assert motion.fps == 30.0 and motion.num_frames == 60 and motion.meta["retarget_map"] == "smpl24"


def test_retargeted_dance_stands_on_the_ground_after_alignment():
    """AIST++ puts the pelvis near y = 1.6 m (its floor is not y = 0); ground alignment brings the dancer's feet to z = 0."""
    from mhc.prepare import ClipSpec, import_clip

    motion = import_clip(ClipSpec(shared_file(*PKL)))
    assert motion.meta["retarget_error_mm"] < 80.0
    assert motion.meta["ground_shift_m"] < -0.5
    lowest_foot = motion.channel("global_pos")[:, [11, 14], 2].min(dim=1).values
    # A standing dance keeps one ankle near the floor: 5 cm when flat, plus up to ~8 cm because SMPL ankles sit
    # higher above the sole than ours (measured median 0.127 m; see the issue note on foot height).
    assert lowest_foot.median() < 0.15


def test_bad_smpl_files(tmp_path):
    np.savez(tmp_path / "nokeys.npz", something=np.zeros(3))
    with pytest.raises(MotionFormatError, match="missing SMPL keys"):
        read_motion(tmp_path / "nokeys.npz")
    np.savez(tmp_path / "short.npz", poses=np.zeros((5, 30)), trans=np.zeros((5, 3)))
    with pytest.raises(MotionFormatError, match=r"expected \(T, >=72\)"):
        read_motion(tmp_path / "short.npz")
    (tmp_path / "corrupt.pkl").write_bytes(b"not a pickle")
    with pytest.raises(MotionFormatError, match="corrupt.pkl: not an SMPL parameter file"):
        read_motion(tmp_path / "corrupt.pkl")
