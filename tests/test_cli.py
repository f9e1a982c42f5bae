"""The `mhc` command end to end, in subprocesses, as a user or CI runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from tests.conftest import REPO, shared_file


def mhc(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    result = subprocess.run(
        [sys.executable, "-m", "cli.main", *args], capture_output=True, text=True, env=env, cwd=REPO
    )
    if check and result.returncode != 0:
        raise AssertionError(f"mhc {' '.join(args)} exited {result.returncode}: {result.stderr}")
    return result


def test_help_lists_every_subcommand_with_examples():
    top = mhc("--help").stdout
    for command in ("prepare-data", "augment", "fallen-bank", "directive", "train", "plot", "evaluate", "play", "show",
                    "info"):
        assert command in top
        assert "example" in mhc(command, "--help").stdout


def test_prepare_embedded_dataset_and_render(tmp_path):
    out = tmp_path / "deepmimic.npz"
    result = mhc("prepare-data", "--dataset", "deepmimic", "-o", str(out), "--json")
    summary = json.loads(result.stdout)
    assert len(summary["clips"]) == 15 and summary["skipped"] == 0 and out.exists()
    video = tmp_path / "walk.mp4"
    mhc("show", str(out), "--clip", "humanoid3d_walk", "-o", str(video), "--size", "160x120")
    capture = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    assert len(frames) == 39 and frames[0].shape == (120, 160, 3)
    assert np.std(frames[0]) > 10  # a real picture, not a blank frame
    info = json.loads(mhc("info", str(out), "--json").stdout)
    assert [c["name"] for c in info["clips"]][-1] == "humanoid3d_walk"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the C API is reached through ELF symbols")
def test_info_says_how_pybullet_is_called():
    assert json.loads(mhc("info", "--json").stdout)["bullet_calls"] == "c_api"
    env = {**os.environ, "PYTHONPATH": str(REPO), "MHC_BULLET_CALLS": "python"}
    result = subprocess.run([sys.executable, "-m", "cli.main", "info"], capture_output=True, text=True, env=env,
                            cwd=REPO, check=True)  # fmt: skip
    assert "PyBullet is called through its Python functions" in result.stdout


def test_bad_input_exits_non_zero_with_one_line_and_no_output(tmp_path):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    out = tmp_path / "x.npz"
    result = mhc("prepare-data", str(bad), "-o", str(out), check=False)
    assert result.returncode == 2 and not out.exists()
    assert str(bad) in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_skip_bad_carries_on_and_exits_one(tmp_path):
    bad = tmp_path / "broken.txt"
    bad.write_text('{"Frames": []}')
    good = shared_file("mocap", "ase_poselib", "amp_humanoid_run.npy")
    out = tmp_path / "x.npz"
    result = mhc("prepare-data", str(bad), str(good), "-o", str(out), "--skip-bad", "--json", check=False)
    assert result.returncode == 1 and out.exists()
    clips = json.loads(result.stdout)["clips"]
    assert [c["error"] is None for c in clips] == [False, True]


@pytest.mark.slow
def test_prepare_every_shared_mocap_file(tmp_path):
    """prepare-data on every MoCap recording in ../shared/data/mocap (folder scan picks motion files only)."""
    folder = shared_file("mocap")
    out = tmp_path / "all.npz"
    summary = json.loads(mhc("prepare-data", str(folder), "-o", str(out), "--json").stdout)
    names = {c["name"] for c in summary["clips"]}
    assert summary["skipped"] == 0 and len(names) == 13
    assert {"cmu_01_01_fairmotion", "bandai1_walk_normal_001", "aistpp_gBR_sBM_cAll_d04_mBR0_ch01"} <= names


def test_augment_and_render_a_combination(tmp_path):
    data = tmp_path / "d.npz"
    mhc("prepare-data", "--dataset", "deepmimic", "-o", str(data))
    summary = json.loads(
        mhc("augment", str(data), "-o", str(tmp_path / "m.npz"), "--exclude-lower", "*getup*", "--json").stdout
    )
    assert summary["clips"] == 15 and summary["entries"] == 15 + 13 * 14  # 2 getup clips give no legs
    assert summary["materialised_bytes"] == summary["frames"] * 347 * 4
    out = tmp_path / "walk_punch.mp4"
    mhc("show", str(data), "--combine", "humanoid3d_walk", "humanoid3d_punch", "-o", str(out), "--size", "160x120")
    assert cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FRAME_COUNT) == 65
    from mhc.directive import load_directive
    from mhc.layout import LAYOUT

    d_out = tmp_path / "wp.npz"
    mhc("directive", str(data), "--combine", "humanoid3d_walk", "humanoid3d_punch", "--mask", "upper_body+root",
        "--hide", "head", "-o", str(d_out))  # fmt: skip
    directive = load_directive(d_out)
    assert directive.num_frames == 65 and directive.provenance["mask"] == "upper_body+root"
    assert not LAYOUT.view(directive.mask, "local_pos")[:, 2].any()  # the head is hidden
    assert LAYOUT.view(directive.mask, "local_pos")[:, 1].all()  # the torso is given
    unknown = mhc(
        "directive", str(data), "--clip", "humanoid3d_walk", "--mask", "telepathy", "-o", str(d_out), check=False
    )
    assert unknown.returncode == 2 and "unknown mask preset 'telepathy'" in unknown.stderr
    bad = mhc("augment", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "x.npz"), check=False)
    assert bad.returncode == 2 and "missing.npz: no such dataset file" in bad.stderr


def test_json_summaries_are_strict_json(capsys):
    """A statistic with nothing to count yet (NaN) or an infinity comes out as null, not as the NaN token that
    JSON parsers other than Python's refuse."""
    from cli.common import print_json

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    print_json({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf"), "e": 2}, "f": (3.0, "x")})
    parsed = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert parsed == {"a": None, "b": [1.0, None], "c": {"d": None, "e": 2}, "f": [3.0, "x"]}
