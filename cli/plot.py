"""Learning curves of a training run: PNGs of the return and reward terms, episode length and falls, the
discriminators' mean D and accuracy per part, and the learner's speed, from the run's progress.csv.

examples:
  mhc plot out/smoke
  mhc plot out/run1 out/run2 -o out/curves --json
"""

from __future__ import annotations

from pathlib import Path

from cli.common import add_json_flag, add_stage_parser, report_batch, run_each


def add_parser(subparsers) -> None:
    """Register `mhc plot`."""
    parser = add_stage_parser(subparsers, "plot", "learning-curve PNGs of training runs", __doc__)
    parser.add_argument("runs", nargs="+", help="run folders (each with progress.csv)")
    parser.add_argument("-o", "--out", help="output folder (default: each run's plots/)")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """One set of PNGs per run; a run without a log is reported and skipped."""
    from mhc.train.plots import plot_run

    def plot(run_dir: str) -> list[str]:
        out = Path(args.out) / Path(run_dir).name if args.out and len(args.runs) > 1 else args.out
        return [str(p) for p in plot_run(run_dir, out)]

    done, errors = run_each([(r, r) for r in args.runs], plot, "plotting", "run")
    lines = lambda written: (f"{run_dir}: wrote {len(paths)} plots to {Path(paths[0]).parent}"
                             for run_dir, paths in written.items())  # fmt: skip
    return report_batch("written", dict(done), errors, args.json, lines)
