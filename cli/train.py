"""Train the masked humanoid controller: PPO with a fixed action std and the AMP part-discriminator ensemble, on
the vectorised PyBullet env. The run folder gets checkpoint.pt (periodic, and on Ctrl-C or SIGTERM), config.yaml
(the resolved config), progress.csv and TensorBoard events (tb/). `--resume` continues exactly.

Every flag overrides a config key; `--set KEY=VALUE` overrides any other (e.g. --set ppo.lr=1e-4).

exit codes: 0 finished (a limit reached), 2 bad config or input, 3 stopped partway (a diverged run, or an env
worker that failed or died: the last checkpoint stays as it was), 130 stopped by SIGINT, 143 by SIGTERM (a
checkpoint is written first in both cases).

examples:
  mhc train --config configs/smoke.yaml --out out/smoke
  mhc train --config configs/default.yaml --dataset out/deepmimic.npz --out out/run1 --max-time 1800
  mhc train --out out/run1 --resume --max-samples 2000000
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

from cli.common import EXIT_OK, EXIT_RUN_FAILED, add_json_flag, add_stage_parser, fail, print_json, progress
from mhc.train.config import config_to_dict, load_config

# flag → config key
_FLAG_KEYS = {
    "dataset": "data.dataset", "max_samples": "run.max_samples", "max_time": "run.max_time",
    "workers": "env.workers", "envs_per_worker": "env.envs_per_worker", "seed": "seed", "threads": "run.threads",
    "device": "run.device", "checkpoint_every": "run.checkpoint_every",
}  # fmt: skip
_SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def add_parser(subparsers) -> None:
    """Register `mhc train`."""
    parser = add_stage_parser(subparsers, "train", "train the controller (PPO + AMP)", __doc__)
    parser.add_argument("--config", help="YAML config (configs/default.yaml when starting; the run's own on --resume)")
    parser.add_argument("--out", required=True, help="run folder (checkpoint, config, logs)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--dataset", help="prepared dataset .npz or manifest name (data.dataset)")
    parser.add_argument("--max-samples", type=int, help="stop after this many env steps in all (run.max_samples)")
    parser.add_argument("--max-time", type=float, help="stop after this many seconds of training (run.max_time)")
    parser.add_argument("--workers", type=int, help="env processes, the trainer's the first (env.workers)")
    parser.add_argument("--envs-per-worker", type=int, help="humanoids per worker (env.envs_per_worker)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--threads", type=int, help="torch threads (run.threads; 0 = torch's default)")
    parser.add_argument("--device", choices=["cpu", "cuda", "auto"])
    parser.add_argument("--checkpoint-every", type=int, help="iterations between checkpoints")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any config key")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def _overrides(args) -> dict:
    out = {key: getattr(args, flag) for flag, key in _FLAG_KEYS.items() if getattr(args, flag) is not None}
    for item in args.set:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        out[key.strip()] = value
    return out


def _config(args):
    from mhc.prepare import DATASETS_DIR

    path = args.config
    if path is None:
        saved = Path(args.out) / "config.yaml"
        path = saved if args.resume and saved.is_file() else DATASETS_DIR.parent / "configs" / "default.yaml"
    return load_config(path, _overrides(args))


def run(args) -> int:
    """Build the trainer, train until a limit or a signal, checkpoint; print the summary."""
    from mhc.ipc import WorkerError
    from mhc.train.trainer import Trainer

    try:
        config = _config(args)
        trainer = Trainer(config, args.out, resume=args.resume, log=lambda m: print(m, file=sys.stderr))
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    except WorkerError as exc:  # an env worker that could not build its env
        return fail(str(exc), EXIT_RUN_FAILED)
    stopped = {}

    def on_signal(signum, frame):
        stopped["signal"] = signum
        trainer.request_stop()

    previous = {s: signal.signal(s, on_signal) for s in _SIGNAL_EXIT}
    total = config.run.max_samples or None
    start = time.perf_counter()
    bar = progress(total, "training", unit="sample")
    bar.update(trainer.samples)

    def show(tr, scalars):
        bar.update(tr.samples - bar.n)
        bar.set_postfix(sps=f"{scalars['samples_per_second']:.0f}", tracking=f"{scalars['mean_tracking']:.3f}")

    try:
        last = trainer.train(progress=show)
    except (ValueError, WorkerError) as exc:  # a diverged run (non-finite weights or actions), or an env worker that
        # failed or died (killed, out of memory): say which; nothing more is saved
        saved = Path(args.out) / "checkpoint.pt"
        kept = f"{saved} is the last checkpoint" if saved.is_file() else "no checkpoint was written"
        return fail(f"training stopped in iteration {trainer.iteration + 1}: {exc}; {kept}", EXIT_RUN_FAILED)
    finally:
        bar.close()
        trainer.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    summary = {
        "out": args.out, "iterations": trainer.iteration, "samples": trainer.samples,
        "seconds": time.perf_counter() - start, "stopped_by": signal.Signals(stopped["signal"]).name if stopped else None,
        "last": last, "config": config_to_dict(trainer.config),
        "bf16_used": {"ppo": trainer.ppo_bf16, "amp": trainer.amp_bf16},  # the config asks; the device may not have it
    }  # fmt: skip
    if args.json:
        print_json(summary)
    else:
        print(f"trained {trainer.iteration} iterations, {trainer.samples} samples in {summary['seconds']:.0f} s; "
              f"checkpoint {args.out}/checkpoint.pt" + (f" (stopped by {summary['stopped_by']})" if stopped else ""))  # fmt: skip
    return _SIGNAL_EXIT[stopped["signal"]] if stopped else EXIT_OK
