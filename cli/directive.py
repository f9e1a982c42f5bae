"""Make a directive file (values + mask) from dataset clips, with a named mask preset: for playback, evaluation
and tests of what a modality gives. Presets: full, proprio, proprio_fk, keypoints, root, vr, keybodies, upper_body,
joined with "+" (e.g. upper_body+root).

examples:
  mhc directive out/deepmimic.npz --clip humanoid3d_walk --mask keypoints -o out/walk_keypoints.npz
  mhc directive out/deepmimic.npz --clip humanoid3d_walk --mask full --hide head left_hand -o out/walk_sparse.npz
  mhc directive out/deepmimic.npz --combine humanoid3d_walk humanoid3d_punch --mask upper_body+root -o out/wp.npz
  mhc directive out/deepmimic.npz --all --mask vr -o out/vr_directives/ --json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.common import EXIT_OK, add_json_flag, fail, print_json
from mhc.augment import combine
from mhc.dataset import load_dataset
from mhc.directive import Directive, save_directive
from mhc.masks import hide_named_bodies, preset_mask


def add_parser(subparsers) -> None:
    """Register `mhc directive`."""
    parser = subparsers.add_parser(
        "directive", help="make directive files from dataset clips and a mask preset", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    parser.add_argument("dataset", help="a prepared dataset (.npz)")
    parser.add_argument("--clip", action="append", default=[], help="clip name (repeatable)")
    parser.add_argument("--all", action="store_true", help="one directive per clip, into the folder given by -o")
    parser.add_argument("--combine", nargs=2, metavar=("LOWER", "UPPER"), help="an M+ pair instead of a clip")
    parser.add_argument("--mask", default="full", help="mask preset name, or presets joined with '+' (default full)")
    parser.add_argument("--hide", nargs="*", default=[], metavar="BODY", help="bodies hidden in the position channels")
    parser.add_argument("--frames", nargs=2, type=int, metavar=("START", "END"), help="keep frames [START, END)")
    parser.add_argument("-o", "--out", required=True, help="output .npz, or a folder for several")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Write the directives."""
    try:
        dataset = load_dataset(args.dataset)
        mask = hide_named_bodies(preset_mask(args.mask), args.hide) if args.hide else preset_mask(args.mask)
        motions = [dataset.get(n) for n in (dataset.names() if args.all else args.clip)]
        if args.combine:
            motions.append(combine(dataset.get(args.combine[0]), dataset.get(args.combine[1])))
        if not motions:
            return fail("choose clips with --clip NAME, --combine LOWER UPPER or --all")
        out = Path(args.out)
        if len(motions) > 1 and out.suffix:
            return fail(f"{out}: several directives need a folder for -o, not a file")
        written = []
        for motion in motions:
            if args.frames:
                motion = motion.cropped(*args.frames)
            directive = Directive.from_motion(motion, mask, modality="mocap")
            directive.provenance.update(mask=args.mask, hidden=list(args.hide), dataset=str(args.dataset))
            path = out if out.suffix else out / f"{motion.name.replace('|', '+')}.npz"
            save_directive(path, directive)
            written.append({"clip": motion.name, "out": str(path), "frames": directive.num_frames,
                            "selected_per_frame": int(mask.sum())})  # fmt: skip
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    if args.json:
        print_json({"written": written})
    else:
        for w in written:
            print(f"wrote {w['out']}: {w['frames']} frames, {w['selected_per_frame']} values selected per frame")
    return EXIT_OK
