"""Learning on a fixed budget: train `default.yaml` on the DeepMimic walk and run clips for --minutes, then
print the episode length and tracking reward (first and last tenth of the run), the imitation MPJPE and success
of the controller beside the zero-action floor, and write the learning curves.

usage: python benchmarks/learn_walk.py [--minutes 30] [--out out/learn_walk] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from mhc.dataset import Dataset
from mhc.evaluate.harness import ControllerPolicy, ZeroPolicy
from mhc.evaluate.protocols import build_cases
from mhc.evaluate.report import run_cases, summarise_results
from mhc.train.config import load_config
from mhc.train.logger import read_progress
from mhc.train.plots import plot_run
from mhc.train.trainer import Trainer

CLIPS = ["humanoid3d_walk", "humanoid3d_run"]


def _mean(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--out", default="out/learn_walk")
    parser.add_argument("--config", default="configs/default.yaml")
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args()
    overrides = {"data.clips": CLIPS, "run.max_time": args.minutes * 60, "run.checkpoint_every": 50}
    overrides.update(dict(item.split("=", 1) for item in args.set))
    config = load_config(args.config, overrides)
    trainer = Trainer(config, args.out)
    try:
        trainer.train()
        dataset = Dataset(trainer.dataset.motions, trainer.dataset.weights)
    finally:
        trainer.close()
    log = read_progress(args.out)
    tenth = max(1, len(log["iteration"]) // 10)
    print(f"{config.num_envs} envs, {trainer.iteration} iterations, {trainer.samples} samples in {args.minutes:.0f} min")
    for key in ("episode_length", "mean_tracking", "mean_r_height", "style", "fall_rate"):
        if key in log:
            print(f"{key:16s} first tenth {_mean(log[key][:tenth]):8.3f}   last tenth {_mean(log[key][-tenth:]):8.3f}")
    cases = build_cases(["imitation"], dataset, max_frames=150)
    policies = (ControllerPolicy.from_checkpoint(args.out), ZeroPolicy())
    results = {p.name: run_cases(p, cases, config.env.horizon, physics=config.env.physics()) for p in policies}
    for policy, by_protocol in summarise_results(results).items():
        s = by_protocol["imitation"]
        print(f"imitation {policy:12s} MPJPE {s['mpjpe_mm']:6.0f} mm  global {s['global_mpjpe_mm']:6.0f} mm  "
              f"success {100 * s['success']:5.1f} %")  # fmt: skip
    print("curves:", ", ".join(str(p) for p in plot_run(args.out)))


if __name__ == "__main__":
    main()
