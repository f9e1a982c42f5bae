"""End-to-end training throughput: samples/s and samples/h of a config on this machine, with the split between
rollout (physics + env + forward passes) and update (discriminator + PPO), and what the config's periodic
checkpoints cost on top (the run's closing checkpoint is timed, and charged once per run.checkpoint_every
iterations).

usage: python benchmarks/bench_train.py [--config configs/default.yaml] [--seconds 120] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from mhc.train.config import load_config
from mhc.train.trainer import Trainer


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default="configs/default.yaml")
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args()
    overrides = dict(item.split("=", 1) for item in args.set)
    every = load_config(args.config, overrides).run.checkpoint_every
    overrides.update({"run.max_time": args.seconds, "run.checkpoint_every": 10**9, "data.fallen_count": 16})
    config = load_config(args.config, overrides)
    with tempfile.TemporaryDirectory() as run:
        start = time.perf_counter()
        trainer = Trainer(config, run, tensorboard=False)
        setup = time.perf_counter() - start
        rollout = update = 0.0
        first = last = None

        def tally(tr, s):
            nonlocal rollout, update, first, last
            last = time.perf_counter()
            if first is None:  # the first iteration warms up allocators and caches; leave it out
                first = (tr.samples, last)
                return
            rollout += s["rollout_seconds"]
            update += s["update_seconds"]

        trainer.train(progress=tally)  # ends with the closing checkpoint
        save = time.perf_counter() - last
        size = (Path(run) / "checkpoint.pt").stat().st_size
        samples, t0 = first
        done = trainer.samples - samples
        elapsed = last - t0
        trainer.close()
    print(f"config {args.config}: {config.num_envs} envs ({config.env.workers} workers), rollout {config.ppo.rollout}, "
          f"epochs {config.ppo.epochs}, torch threads {torch.get_num_threads()}")
    print(f"setup {setup:.1f} s; {done} samples in {elapsed:.1f} s after the first iteration")
    if done == 0:  # the first iteration (with the kernels' first compile on a machine, ~35 s) took the whole budget
        raise SystemExit(f"bench_train: no iteration after the first one within {args.seconds:.0f} s; raise --seconds")
    print(f"samples/s {done / elapsed:.0f}   samples/h {3600 * done / elapsed / 1e6:.2f} M")
    iterations = (done // (config.num_envs * config.ppo.rollout)) or 1
    per_iteration = elapsed / iterations
    with_saves = done / (elapsed + iterations * save / every)
    print(f"checkpoint {save:.1f} s ({size / 1e6:.0f} MB); one every {every} iterations ({every * per_iteration:.0f} s): "
          f"samples/s {with_saves:.0f}, samples/h {3600 * with_saves / 1e6:.2f} M")
    print(f"time split: rollout {100 * rollout / (rollout + update):.0f} %, update {100 * update / (rollout + update):.0f} %"
          f" (per iteration: rollout {rollout / iterations:.2f} s, update {update / iterations:.2f} s)")


if __name__ == "__main__":
    main()
