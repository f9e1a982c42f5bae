"""Render a clip of a prepared dataset to a headless MP4 (PyBullet TinyRenderer + OpenCV), or one frame to PNG.

examples:
  mhc show out/deepmimic.npz --clip humanoid3d_walk -o out/walk.mp4
  mhc show out/deepmimic.npz --clip humanoid3d_walk --frame 10 -o out/walk.png
  mhc show out/deepmimic.npz --all -o out/renders/        # every clip, one MP4 each
  mhc show out/deepmimic.npz --combine humanoid3d_walk humanoid3d_punch -o out/walk_punch.mp4   # an M+ pair
"""

from __future__ import annotations

from cli.common import (EXIT_OK, add_clip_arguments, add_json_flag, add_stage_parser, fail, output_paths, print_json,
                        progress, select_motions)  # fmt: skip
from mhc.dataset import load_dataset
from mhc.render import VideoError, render_motion, save_frame_png


def add_parser(subparsers) -> None:
    """Register `mhc show`."""
    parser = add_stage_parser(subparsers, "show", "render a dataset clip to MP4/PNG, headless", __doc__)
    parser.add_argument("dataset", help="a prepared dataset (.npz)")
    add_clip_arguments(parser, "render every clip into the folder given by -o")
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
        motions = select_motions(dataset, args)
        outs = output_paths(args.out, motions, ".png" if args.frame is not None else ".mp4")
        written = []
        for motion, out in zip(motions, outs, strict=True):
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
