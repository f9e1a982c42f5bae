"""Training speed-ups measured in one process: iterations alternate between the config as it runs and the same
trainer with a speed-up switched off, so both sides share the machine's moments (separate bench_train runs drift
by 15 % and more here, more than these changes).

toggles: "acting" (the rollout acting with the bf16 copy of the controller, ActingController, against the fp32
controller), "adam" (fused Adam against torch's default Adam, each with its own moments), "both". Prints each
side's median rollout, update and iteration seconds and the median over pairs of on / off. The trainer keeps
training through the pairs, so the two sides see nearly the same networks.
usage: python benchmarks/bench_train_ab.py [--config configs/default.yaml] [--toggle acting|adam|both]
       [--pairs 10] [--set KEY=VALUE ...]
example: python benchmarks/bench_train_ab.py --toggle both --pairs 10   (~1.5 min on 2 cores)
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

import torch

from mhc.train.config import load_config
from mhc.train.trainer import Trainer


def _switch(trainer: Trainer, toggle: str, on: bool, saved: dict) -> None:
    """Switch the toggled speed-ups on or off (saved: their 'on' objects and the 'off' optimizers)."""
    if toggle in ("acting", "both"):
        trainer.acting.bf16_copy = saved["copy"]
        trainer.acting.sync()  # the copy missed the updates made while it was off
        trainer.acting.bf16_copy = saved["copy"] if on else None
    if toggle in ("adam", "both"):
        trainer.optimizer, trainer.disc_optimizer = saved["fused"] if on else saved["plain"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="configs/default.yaml")
    parser.add_argument("--toggle", default="both", choices=("acting", "adam", "both"))
    parser.add_argument("--pairs", type=int, default=10)
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args()
    if args.pairs < 1:
        parser.error(f"--pairs must be at least 1, got {args.pairs}")
    overrides = dict(item.split("=", 1) for item in args.set)
    config = load_config(args.config, {**overrides, "run.checkpoint_every": 10**9, "data.fallen_count": 16})
    with tempfile.TemporaryDirectory() as run:
        trainer = Trainer(config, run, tensorboard=False)
        try:
            if args.toggle != "adam" and trainer.acting.bf16_copy is None:
                parser.error(f"{args.config}: ppo.bf16 is off, so there is no bf16 acting copy to toggle")
            saved = {"copy": trainer.acting.bf16_copy, "fused": (trainer.optimizer, trainer.disc_optimizer),
                     "plain": (torch.optim.Adam([*trainer.controller.parameters(), *trainer.critic.parameters()],
                                                lr=config.ppo.lr),
                               torch.optim.Adam(trainer.disc.parameters(), lr=config.amp.lr,
                                                weight_decay=config.amp.weight_decay))}  # fmt: skip
            trainer.iterate()  # compiles the env's kernels, warms the caches
            times = {True: [], False: []}
            for pair in range(args.pairs):
                for on in (True, False) if pair % 2 == 0 else (False, True):
                    _switch(trainer, args.toggle, on, saved)
                    stats = trainer.iterate()
                    times[on].append((stats["rollout_seconds"], stats["update_seconds"]))
        finally:
            trainer.close()
    print(f"config {args.config}: {config.num_envs} envs, toggle {args.toggle}, {args.pairs} alternating pairs")
    for on in (True, False):
        rollout, update = zip(*times[on], strict=True)
        total = [r + u for r, u in times[on]]
        print(f"{'on ' if on else 'off'}: rollout {statistics.median(rollout):.3f} s, update "
              f"{statistics.median(update):.3f} s, iteration {statistics.median(total):.3f} s (medians)")
    pairs = list(zip(times[True], times[False], strict=True))
    for name, part in (("rollout", lambda t: t[0]), ("update", lambda t: t[1]), ("iteration", sum)):
        ratio = statistics.median(part(on) / part(off) for on, off in pairs)
        print(f"{name} on / off: {ratio:.3f} (median over pairs)")


if __name__ == "__main__":
    main()
