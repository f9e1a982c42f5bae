"""Convert MoCap into the multi-channel motion dataset (one .npz, 30 Hz, z-up, FK-consistent).

Inputs are files, folders, globs or manifests (datasets/*.yaml, or a shipped name with --dataset).
Formats: DeepMimic .txt, ASE/poselib .npy, BVH, SMPL (.npz AMASS, .pkl AIST++); BVH/SMPL are retargeted.

examples:
  mhc prepare-data --dataset deepmimic -o out/deepmimic.npz
  mhc prepare-data ../shared/data/mocap/bvh/*.bvh --skip-bad -o out/bvh.npz --json
"""

from __future__ import annotations

import math
import time

from cli.common import EXIT_OK, EXIT_SOME_FAILED, add_json_flag, add_stage_parser, fail, print_json, progress
from mhc.dataset import save_dataset
from mhc.formats import READERS, MotionFormatError
from mhc.prepare import expand_inputs, prepare, resolve_manifest


def add_parser(subparsers) -> None:
    """Register `mhc prepare-data`."""
    parser = add_stage_parser(subparsers, "prepare-data", "convert MoCap into a motion dataset (.npz)", __doc__)
    parser.add_argument("inputs", nargs="*", help="motion files, folders, glob patterns or manifest .yaml files")
    parser.add_argument("--dataset", action="append", default=[], help="a manifest path or shipped name (repeatable)")
    parser.add_argument("-o", "--out", required=True, help="output dataset file (.npz), written atomically")
    parser.add_argument("--format", choices=sorted(READERS), help="force a reader instead of detecting by suffix")
    parser.add_argument("--retarget-map", help="joint map name (retarget/maps) or .yaml path, for BVH/poselib")
    parser.add_argument("--up-axis", choices=["y", "z"], help="up axis of BVH files (default y)")
    parser.add_argument("--no-ground-align", action="store_true", help="keep heights as in the files")
    parser.add_argument("--skip-bad", action="store_true", help="skip unreadable clips and list them (exit 1)")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Prepare the dataset and print the summary."""
    try:
        inputs = list(args.inputs) + [str(resolve_manifest(d)) for d in args.dataset]
        if not inputs:
            return fail("no inputs: give motion files/folders/globs or --dataset NAME")
        specs = expand_inputs(inputs, args.format)
        if not specs:
            return fail(f"no motion files found in {', '.join(inputs)}")
        start = time.perf_counter()
        with progress(len(specs), "prepare-data") as bar:
            dataset, reports = prepare(
                specs, ground_align=not args.no_ground_align, skip_bad=args.skip_bad, progress=bar,
                retarget_map=args.retarget_map, up_axis=args.up_axis,
            )  # fmt: skip
        if not dataset.motions:
            return fail("every input failed; nothing written: " + "; ".join(r.error for r in reports if r.error))
        save_dataset(args.out, dataset)
    except (MotionFormatError, ValueError, OSError) as exc:
        return fail(str(exc))
    elapsed = time.perf_counter() - start
    skipped = [r for r in reports if r.error]
    if args.json:
        print_json({"out": args.out, "seconds": elapsed, "clips": [vars(r) for r in reports], "skipped": len(skipped)})
    else:
        _print_table(reports, args.out, elapsed)
    return EXIT_SOME_FAILED if skipped else EXIT_OK


def _print_table(reports, out: str, elapsed: float) -> None:
    print(f"{'clip':<40} {'source':<10} {'frames':>7} {'seconds':>8} {'retarget mm':>12}  warnings")
    for r in reports:
        if r.error:
            print(f"{r.name:<40} {'SKIPPED':<10} {'':>7} {'':>8} {'':>12}  {r.error}")
            continue
        err = "-" if r.retarget_error_mm is None or math.isnan(r.retarget_error_mm) else f"{r.retarget_error_mm:.1f}"
        fmt = r.source.rsplit(".", 1)[-1]
        print(f"{r.name:<40} {fmt:<10} {r.frames:>7} {r.seconds:>8.2f} {err:>12}  {'; '.join(r.warnings)}")
    good = [r for r in reports if not r.error]
    print(f"wrote {out}: {len(good)} clips, {sum(r.frames for r in good)} frames, in {elapsed:.1f} s")
