"""`mhc train`, `plot`, `evaluate` and `play` end to end on the smoke config, in subprocesses as CI runs them."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest
import torch

from tests.conftest import REPO
from tests.test_cli import mhc

SMOKE = str(REPO / "configs" / "smoke.yaml")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("smoke")
    summary = json.loads(mhc("train", "--config", SMOKE, "--out", str(run), "--json").stdout)
    return run, summary


def test_smoke_training_writes_checkpoint_config_logs_and_plots(smoke_run):
    run, summary = smoke_run
    assert summary["samples"] >= 2048 and summary["stopped_by"] is None
    assert summary["bf16_used"] == {"ppo": False, "amp": False}  # smoke.yaml trains in fp32
    for name in ("checkpoint.pt", "config.yaml", "progress.csv", "fallen.npz"):
        assert (run / name).is_file(), name
    assert any((run / "tb").iterdir())
    header = (run / "progress.csv").read_text().splitlines()[0].split(",")
    for column in ("mean_tracking", "style", "mean_energy", "D_upper_left_demo", "acc_full_body", "episode_length",
                   "fall_rate", "samples_per_second", "rollout_seconds", "update_seconds"):
        assert column in header, column
    out = run / "plots"
    mhc("plot", str(run), "-o", str(out))
    assert (out / "reward.png").stat().st_size > 1000 and (out / "discriminator.png").is_file()


def _train_until_sigterm(run) -> int:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "train", "--config", SMOKE, "--out", str(run),
                             "--max-samples", "1000000", "--checkpoint-every", "1000"], env=env, cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    progress = run / "progress.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not progress.exists() or len(progress.read_text().splitlines()) < 4):
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=120)
    return proc.returncode


def test_sigterm_checkpoints_and_resume_continues_bit_for_bit(tmp_path):
    interrupted, straight = tmp_path / "interrupted", tmp_path / "straight"
    assert _train_until_sigterm(interrupted) == 143
    stopped = torch.load(interrupted / "checkpoint.pt", weights_only=True)
    target = stopped["samples"] + 3 * 256  # three more smoke iterations
    # a checkpoint rebuilds the physics worlds from their snapshot (HumanoidVecEnv.state_dict: a continuing run and a
    # resumed one then step alike, a run that did not checkpoint there does not), so both runs checkpoint every as
    # many iterations as the interrupted one ran: against the smoke config's every 4, this failed when a busy
    # machine delayed the signal past iteration 4
    every = str(stopped["iteration"])
    mhc("train", "--out", str(interrupted), "--resume", "--max-samples", str(target), "--checkpoint-every", every)
    mhc("train", "--config", SMOKE, "--out", str(straight), "--max-samples", str(target), "--checkpoint-every", every)
    a, b = (torch.load(r / "checkpoint.pt", weights_only=True) for r in (interrupted, straight))
    assert a["samples"] == b["samples"] == target
    for key in a["controller"]:
        assert torch.equal(a["controller"][key], b["controller"][key]), key
    assert torch.equal(a["obs"], b["obs"]) and torch.equal(a["env"]["frames"], b["env"]["frames"])
    rows = [(r / "progress.csv").read_text().splitlines() for r in (interrupted, straight)]
    assert len(rows[0]) == len(rows[1])  # the resumed log has no gap and no duplicate


def test_bad_checkpoints_and_configs_fail_with_one_clear_line(tmp_path, smoke_run):
    run = tmp_path / "broken"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    for args in (("train", "--out", str(run), "--resume", "--config", SMOKE),
                 ("evaluate", str(run), "-o", str(tmp_path / "r")),
                 ("play", str(run), "x.npz", "-o", str(tmp_path / "v.mp4"))):  # fmt: skip
        result = mhc(*args, check=False)
        assert result.returncode == 2, args
        assert "checkpoint.pt: not a readable checkpoint" in result.stderr and len(result.stderr.splitlines()) == 1
    # a controller with NaN weights, or finite weights whose actions overflow float32, is refused before any rollout
    for name, scale in (("nan", float("nan")), ("huge", 1e20)):
        payload = torch.load(smoke_run[0] / "checkpoint.pt", weights_only=False)
        payload["controller"] = {k: v * scale if v.is_floating_point() else v for k, v in payload["controller"].items()}
        (tmp_path / name).mkdir()
        torch.save(payload, tmp_path / name / "checkpoint.pt")
        result = mhc("evaluate", str(tmp_path / name), "--clip", "humanoid3d_walk", "-o", str(tmp_path / "r"),
                     check=False)  # fmt: skip
        refused = (f"mhc: error: {tmp_path / name}: the controller's weights, or its actions on the mean observation, "
                   f"are not finite (a run that diverged)")  # fmt: skip
        assert result.returncode == 2 and result.stderr.strip().splitlines() == [refused], name
        assert not (tmp_path / "r").exists()
    result = mhc("train", "--config", SMOKE, "--out", str(tmp_path / "x"), "--set", "ppo.nope=1", check=False)
    assert result.returncode == 2 and "nope" in result.stderr
    # resuming with a different learner is refused, not silently merged
    result = mhc("train", "--out", str(smoke_run[0]), "--resume", "--set", "ppo.lr=0.5", check=False)
    assert result.returncode == 2 and "different ppo section" in result.stderr


def test_a_diverged_run_stops_with_one_clear_line_and_saves_nothing(tmp_path):
    run = tmp_path / "diverged"  # the first update at this rate leaves the controller's and critic's weights NaN
    result = mhc("train", "--config", SMOKE, "--out", str(run), "--set", "ppo.lr=1e30", "--checkpoint-every", "1",
                 check=False)  # fmt: skip
    assert result.returncode == 3
    stopped = ("mhc: error: training stopped in iteration 1: its updates left non-finite weights in the controller "
               "and critic; no checkpoint was written")  # fmt: skip
    assert [line for line in result.stderr.splitlines() if line.startswith("mhc: error:")] == [stopped]
    assert not (run / "checkpoint.pt").exists()


def _spawned_workers(pid: int) -> list[int]:
    """The multiprocessing workers a process spawned (Linux /proc), not its resource tracker."""
    workers = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            command = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue  # a process that ended meanwhile
        if parent == pid and b"spawn_main" in command:
            workers.append(int(stat.parent.name))
    return workers


def test_a_killed_env_worker_stops_training_with_one_clear_line(tmp_path):
    """A training run whose env worker dies (SIGKILL, as the out-of-memory killer sends) exits 3 with one line
    naming the worker, and keeps its last checkpoint as it was, instead of a pipe error's traceback."""
    run = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "train", "--config", SMOKE, "--out", str(run),
                             "--set", "env.workers=2", "--max-samples", "1000000", "--checkpoint-every", "1"],
                            env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    progress = run / "progress.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not progress.exists() or len(progress.read_text().splitlines()) < 3):
        time.sleep(0.2)
    workers = _spawned_workers(proc.pid)
    assert len(workers) == 1, workers  # env.workers = 2: the trainer's process steps the first shard itself
    os.kill(workers[0], signal.SIGKILL)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3
    errors = [line for line in stderr.splitlines() if line.startswith("mhc: error:")]
    assert len(errors) == 1 and "Traceback" not in stderr, stderr
    assert re.fullmatch(r"mhc: error: training stopped in iteration \d+: env worker 0 \(pid \d+\) was killed by "
                        rf"SIGKILL \(out of memory\?\); {re.escape(str(run / 'checkpoint.pt'))} is the last "
                        r"checkpoint", errors[0]), errors[0]  # fmt: skip
    kept = torch.load(run / "checkpoint.pt", weights_only=False)  # whole: the one written before the kill
    assert kept["iteration"] >= 1 and kept["samples"] == kept["iteration"] * 32 * 16  # 32 envs, rollout 16


def test_evaluate_and_play_on_the_smoke_checkpoint(tmp_path, smoke_run):
    run = smoke_run[0]
    report = tmp_path / "report"
    result = mhc("evaluate", str(run), "--clip", "humanoid3d_walk", "--clip", "humanoid3d_run",
                 "--protocol", "imitation,complete", "--max-frames", "45", "-o", str(report), "--json")  # fmt: skip
    summary = json.loads(result.stdout)["summary"]
    data = json.loads((report / "report.json").read_text())
    table = (report / "report.md").read_text()
    for policy in ("controller", "zero_actions", "pd_tracking"):
        s = data["summary"][policy]["imitation"]
        assert f"| {policy} | {s['mpjpe_mm']:.1f} | {100 * s['success']:.1f} %" in table  # Markdown = JSON
        assert s == summary[policy]["imitation"]
    assert len([c for c in data["clips"]["controller"] if c["protocol"] == "complete"]) == 2 * 7
    assert (report / "channel_masks.png").is_file() and (report / "joint_masking.png").is_file()
    directive = tmp_path / "walk_kp.npz"
    data_file = tmp_path / "deepmimic.npz"
    mhc("prepare-data", "--dataset", "deepmimic", "-o", str(data_file))
    mhc("directive", str(data_file), "--clip", "humanoid3d_walk", "--mask", "keypoints", "-o", str(directive))
    video = tmp_path / "walk_kp.mp4"
    played = json.loads(mhc("play", str(run), str(directive), "-o", str(video), "--size", "160x120",
                            "--json").stdout)["played"][0]  # fmt: skip
    capture = cv2.VideoCapture(str(video))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == played["frames"] > 1
    assert (tmp_path / "walk_kp_motion.npz").is_file() and directive.is_file()
