"""Render a clip of a prepared dataset to a headless MP4 (PyBullet TinyRenderer + OpenCV), or one frame to PNG.

examples:
  mhc show out/deepmimic.npz --clip humanoid3d_walk -o out/walk.mp4
  mhc show out/deepmimic.npz --clip humanoid3d_walk --frame 10 -o out/walk.png
  mhc show out/deepmimic.npz --all -o out/renders/        # every clip, one MP4 each
  mhc show out/deepmimic.npz --combine humanoid3d_walk humanoid3d_punch -o out/walk_punch.mp4   # an M+ pair
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.common import EXIT_OK, add_json_flag, fail, print_json, progress
from mhc.augment import combine
from mhc.dataset import load_dataset
from mhc.render import VideoError, render_motion, save_frame_png


def add_parser(subparsers) -> None:
    """Register `mhc show`."""
    parser = subparsers.add_parser(
        "show", help="render a dataset clip to MP4/PNG, headless", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    parser.add_argument("dataset", help="a prepared dataset (.npz)")
    parser.add_argument("--clip", action="append", default=[], help="clip name (repeatable); see `mhc info DATASET`")
    parser.add_argument("--all", action="store_true", help="render every clip into the folder given by -o")
    parser.add_argument("--combine", nargs=2, metavar=("LOWER", "UPPER"),
                        help="render the M+ combination: root and legs of LOWER, torso, head and arms of UPPER")  # fmt: skip
    parser.add_argument("--frame", type=int, help="write only this frame, as a PNG")
    parser.add_argument("-o", "--out", required=True, help="output .mp4 / .png, or a folder with several clips")
    parser.add_argument("--size", default="480x360", help="WIDTHxHEIGHT (default 480x360)")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Render the chosen clips."""
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
        dataset = load_dataset(args.dataset)
        names = dataset.names() if args.all else args.clip
        motions = [dataset.get(n) for n in names]
        if args.combine:
            motions.append(combine(dataset.get(args.combine[0]), dataset.get(args.combine[1])))
            names.append(motions[-1].name.replace("|", "+"))
        if not motions:
            return fail(
                "choose clips with --clip NAME, --combine LOWER UPPER or --all; clips: " + ", ".join(dataset.names())
            )
        outs = _outputs(Path(args.out), names, ".png" if args.frame is not None else ".mp4")
        written = []
        for motion, out in zip(motions, outs):
            if args.frame is not None:
                if not 0 <= args.frame < motion.num_frames:
                    return fail(f"--frame {args.frame} outside clip {motion.name} (0..{motion.num_frames - 1})")
                save_frame_png(motion, args.frame, out, width, height)
            else:
                with progress(motion.num_frames, f"render {motion.name}", unit="frame") as bar:
                    render_motion(motion, out, width, height, progress=bar)
            written.append({"clip": motion.name, "out": str(out), "frames": motion.num_frames})
    except (ValueError, VideoError, OSError) as exc:
        return fail(str(exc))
    if args.json:
        print_json({"written": written})
    else:
        for w in written:
            print(f"wrote {w['out']} ({w['frames']} frames)")
    return EXIT_OK


def _outputs(out: Path, names: list[str], suffix: str) -> list[Path]:
    if len(names) == 1 and out.suffix:
        return [out]
    if out.suffix:
        raise ValueError(f"{out}: several clips need a folder for -o, not a file")
    return [out / f"{n}{suffix}" for n in names]
