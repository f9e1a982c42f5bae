"""The converter commands in batch, as CI runs them: many inputs, a JSON summary, exit codes per outcome."""

from __future__ import annotations

import json

from mhc.directive import load_directive
from tests.conftest import shared_file
from tests.test_cli import mhc


def test_batch_conversion_reports_each_bad_input_and_exits_1(tmp_path):
    bad = tmp_path / "bad.npy"
    bad.write_bytes(b"garbage")
    good = shared_file("text2motion", "mdm_results_crosses_arms.npy")
    result = mhc("text", str(good), str(bad), "-o", str(tmp_path / "out"), "--json", check=False)
    summary = json.loads(result.stdout)
    assert result.returncode == 1 and len(summary["written"]) == 3 and list(summary["errors"]) == [str(bad)]
    assert "bad.npy: not a readable .npy" in result.stderr
    for w in summary["written"]:
        assert load_directive(w["out"]).modality == "text"
    only_bad = mhc("text", str(bad), "-o", str(tmp_path / "none"), check=False)
    assert only_bad.returncode == 2 and not (tmp_path / "none").exists()


def test_vr_joystick_and_video_commands(tmp_path):
    vive, quest = shared_file("vr", "aframe_vive_tracked-recording.json"), shared_file("vr", "quest2_center_eye_traj1.txt")
    vr = json.loads(mhc("vr", str(vive), str(quest), "-o", str(tmp_path / "vr"), "--json").stdout)
    assert [w["values_given_per_frame"] for w in vr["written"]] == [27.0, 9.0]  # 3 or 1 bodies × (3 + 6)
    joy = tmp_path / "joy.npz"
    mhc("joystick", "--script", "walk 1s; turn right 45; run 1s", "-o", str(joy))
    assert load_directive(joy).modality == "joystick"
    cams = [str(shared_file("video", "mediapipe", f"mediapipe_pose_pose2sim_singleperson_cam0{k}.npz")) for k in range(1, 5)]
    calib = str(shared_file("video", "pose2sim_singleperson_Calib.qca.txt"))
    out = json.loads(mhc("track-video", *cams, "--calibration", calib, "-o", str(tmp_path / "p2s.npz"), "--json").stdout)
    assert out["written"][0]["provenance"]["reprojection_px_median"] < 25.0
    mismatch = mhc("track-video", *cams[:2], "--calibration", calib, "-o", str(tmp_path / "x.npz"), check=False)
    assert mismatch.returncode == 2 and "2 views but 4 calibrated cameras" in mismatch.stderr
