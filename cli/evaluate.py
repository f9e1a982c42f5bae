"""Evaluate a controller with the paper's protocols (imitation, catchup, combine, complete) beside two floors
(zero actions; PD tracking of the directive's joint angles), and write the report: report.json (every number,
per clip and mask), report.md (Table-1 layout) and masking plots (channel_masks.png, joint_masking.png).

exit codes: 0 report written, 2 bad checkpoint, dataset or protocol, 3 a physics worker (--workers) failed or died
(no report written).

examples:
  mhc evaluate out/smoke/checkpoint.pt --dataset deepmimic --protocol imitation,complete -o out/report
  mhc evaluate out/run1 --dataset out/deepmimic.npz --clip humanoid3d_walk --max-frames 150 -o out/r --json
"""

from __future__ import annotations

import time

from cli.common import (
    EXIT_OK,
    EXIT_RUN_FAILED,
    add_json_flag,
    add_stage_parser,
    fail,
    note_first_compile,
    print_json,
    progress,
)
from mhc.evaluate.protocols import PROTOCOLS


def add_parser(subparsers) -> None:
    """Register `mhc evaluate`."""
    parser = add_stage_parser(subparsers, "evaluate", "score a controller with the paper's protocols", __doc__)
    parser.add_argument("checkpoint", help="checkpoint.pt or a run folder")
    parser.add_argument("--dataset", default="deepmimic", help="prepared dataset .npz or manifest name")
    parser.add_argument("--clip", action="append", default=[], help="only these clips (repeatable)")
    parser.add_argument("--protocol", default=",".join(PROTOCOLS), help=f"comma-separated, of {', '.join(PROTOCOLS)}")
    parser.add_argument("--max-frames", type=int, default=300, help="frames per episode at most (default 300)")
    parser.add_argument("--fallen-bank", help="fallen-pose bank for catchup (default: the run's fallen.npz if any)")
    parser.add_argument("--no-baselines", action="store_true", help="score only the controller")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-o", "--out", required=True, help="report folder")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Build the cases, roll every policy out, write the report."""
    from pathlib import Path

    from mhc.episodes import load_fallen_bank
    from mhc.evaluate.harness import ControllerPolicy, PDTrackingPolicy, ZeroPolicy
    from mhc.evaluate.protocols import build_cases
    from mhc.evaluate.report import markdown_table, run_cases, summarise_results, write_report
    from mhc.ipc import WorkerError
    from mhc.train.config import DataConfig
    from mhc.train.trainer import load_training_dataset

    start = time.perf_counter()
    try:
        controller = ControllerPolicy.from_checkpoint(args.checkpoint)
        dataset = load_training_dataset(DataConfig(dataset=args.dataset, clips=args.clip))
        bank = args.fallen_bank
        run_bank = Path(args.checkpoint).parent / "fallen.npz" if Path(args.checkpoint).is_file() else \
            Path(args.checkpoint) / "fallen.npz"  # fmt: skip
        fallen = load_fallen_bank(bank) if bank else (load_fallen_bank(run_bank) if run_bank.is_file() else None)
        protocols = [p.strip() for p in args.protocol.split(",") if p.strip()]
        cases = build_cases(protocols, dataset, args.max_frames, args.seed, fallen)
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    policies = [controller] + ([] if args.no_baselines else [ZeroPolicy(), PDTrackingPolicy()])
    note_first_compile()
    total = sum(c.episode.directive.shape[1] - 1 for c in cases) * len(policies)
    results = {}
    try:
        with progress(total, "evaluating", unit="step") as bar:
            for policy in policies:
                results[policy.name] = run_cases(policy, cases, controller.horizon, args.workers, progress=bar,
                                                 physics=controller.physics)  # fmt: skip
    except WorkerError as exc:  # a physics worker (--workers) that failed or died: no report is written
        return fail(f"evaluation stopped: {exc}", EXIT_RUN_FAILED)
    summary = summarise_results(results)
    meta = {"checkpoint": str(args.checkpoint), "protocols": protocols, "max_frames": args.max_frames,
            "seed": args.seed, "seconds": time.perf_counter() - start}  # fmt: skip
    paths = write_report(args.out, results, summary, args.dataset, meta)
    if args.json:
        print_json({"out": args.out, "files": [str(p) for p in paths], "summary": summary, **meta})
    else:
        print(markdown_table(summary, args.dataset))
        print(f"wrote {', '.join(p.name for p in paths)} to {args.out} in {meta['seconds']:.0f} s")
    return EXIT_OK
