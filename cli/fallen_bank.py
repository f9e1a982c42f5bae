"""Build the fallen-pose bank of a dataset with physics: limp humanoids dropped from random dataset poses
(random yaw, lift and root velocity) until they rest; the resting, lying, non-penetrating states are kept.
Training samples 10 % of its initial states from this bank.

examples:
  mhc fallen-bank out/deepmimic.npz -o out/fallen.npz
  mhc fallen-bank out/deepmimic.npz -o out/fallen.npz --count 2048 --seed 1 --json
"""

from __future__ import annotations

import time

from cli.common import EXIT_OK, add_json_flag, add_stage_parser, fail, note_first_compile, print_json, progress
from mhc.dataset import load_dataset
from mhc.env.fallen import build_fallen_bank
from mhc.episodes import save_fallen_bank


def add_parser(subparsers) -> None:
    """Register `mhc fallen-bank`."""
    parser = add_stage_parser(subparsers, "fallen-bank", "build the fallen-pose bank of a dataset", __doc__)
    parser.add_argument("dataset", help="a prepared dataset (.npz)")
    parser.add_argument("-o", "--out", required=True, help="output bank (.npz), written atomically")
    parser.add_argument("--count", type=int, default=512, help="resting states to keep (default 512)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--settle", type=float, default=4.0, help="seconds each drop is left to come to rest")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Drop, settle, keep the resting states, write the bank; print the summary."""
    if args.count < 1:
        return fail(f"--count must be at least 1, got {args.count}")
    start = time.perf_counter()
    try:
        dataset = load_dataset(args.dataset)
        note_first_compile()
        with progress(args.count, "resting poses", unit="pose") as bar:
            frames, drops = build_fallen_bank(dataset, args.count, args.seed, args.settle, progress=bar)
        save_fallen_bank(args.out, frames)
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    summary = {"out": args.out, "poses": len(frames), "drops": drops, "kept_fraction": len(frames) / drops,
               "seconds": time.perf_counter() - start}  # fmt: skip
    if args.json:
        print_json(summary)
    else:
        print(f"fallen-pose bank: {summary['poses']} resting poses from {drops} drops "
              f"({100 * summary['kept_fraction']:.0f} % came to rest); wrote {args.out} in {summary['seconds']:.1f} s")  # fmt: skip
    return EXIT_OK
