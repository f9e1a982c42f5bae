"""End-to-end training throughput: samples/s and samples/h of a config on this machine, with the split between
rollout (physics + env + forward passes) and update (discriminator + PPO).

usage: python benchmarks/bench_train.py [--config configs/default.yaml] [--seconds 120] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time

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
    overrides.update({"run.max_time": args.seconds, "run.checkpoint_every": 10**9, "data.fallen_count": 16})
    config = load_config(args.config, overrides)
    with tempfile.TemporaryDirectory() as run:
        start = time.perf_counter()
        trainer = Trainer(config, run, tensorboard=False)
        setup = time.perf_counter() - start
        rollout = update = 0.0
        first = None

        def tally(tr, s):
            nonlocal rollout, update, first
            if first is None:  # the first iteration warms up allocators and caches; leave it out
                first = (tr.samples, time.perf_counter())
                return
            rollout += s["rollout_seconds"]
            update += s["update_seconds"]

        trainer.train(progress=tally)
        samples, t0 = first
        done = trainer.samples - samples
        elapsed = time.perf_counter() - t0
        trainer.close()
    print(f"config {args.config}: {config.num_envs} envs ({config.env.workers} workers), rollout {config.ppo.rollout}, "
          f"epochs {config.ppo.epochs}, torch threads {torch.get_num_threads()}")
    print(f"setup {setup:.1f} s; {done} samples in {elapsed:.1f} s after the first iteration")
    if done == 0:  # the first iteration (with torch.compile's first compile, up to ~50 s) took the whole budget
        raise SystemExit(f"bench_train: no iteration after the first one within {args.seconds:.0f} s; raise --seconds")
    print(f"samples/s {done / elapsed:.0f}   samples/h {3600 * done / elapsed / 1e6:.2f} M")
    iterations = (done // (config.num_envs * config.ppo.rollout)) or 1
    print(f"time split: rollout {100 * rollout / (rollout + update):.0f} %, update {100 * update / (rollout + update):.0f} %"
          f" (per iteration: rollout {rollout / iterations:.2f} s, update {update / iterations:.2f} s)")


if __name__ == "__main__":
    main()
