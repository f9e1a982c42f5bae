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

from cli.common import (EXIT_OK, add_clip_arguments, add_json_flag, add_stage_parser, fail, output_paths, print_json,
                        select_motions)  # fmt: skip
from mhc.dataset import load_dataset
from mhc.directive import Directive, save_directive
from mhc.masks import hide_named_bodies, preset_mask


def add_parser(subparsers) -> None:
    """Register `mhc directive`."""
    parser = add_stage_parser(
        subparsers, "directive", "make directive files from dataset clips and a mask preset", __doc__
    )
    parser.add_argument("dataset", help="a prepared dataset (.npz)")
    add_clip_arguments(parser, "one directive per clip, into the folder given by -o")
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
        motions = select_motions(dataset, args)
        written = []
        for motion, path in zip(motions, output_paths(args.out, motions, ".npz"), strict=True):
            if args.frames:
                motion = motion.cropped(*args.frames)
            directive = Directive.from_motion(motion, mask, modality="mocap")
            directive.provenance.update(mask=args.mask, hidden=list(args.hide), dataset=str(args.dataset))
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
