"""Text-to-motion outputs → keypoint directives (HumanML3D joints (T, 22, 3) at 20 fps, y up; MDM results.npy
dicts, one directive per sample; T2M-GPT arrays (1, T, 22, 3)). MDM files are pickled dicts: read only files you
trust.

examples:
  mhc text ../shared/data/text2motion/mdm_results_crosses_arms.npy -o out/text/
  mhc text samples/*.npy -o out/text/ --fps 20 --json
"""

from __future__ import annotations

from cli.common import add_json_flag, add_stage_parser, write_directives_batch
from mhc.convert.text import TEXT_FPS, text_directives


def add_parser(subparsers) -> None:
    """Register `mhc text`."""
    parser = add_stage_parser(subparsers, "text", "text-to-motion joints → keypoint directives", __doc__)
    parser.add_argument("inputs", nargs="+", help=".npy files (HumanML3D joints, MDM results, T2M-GPT)")
    parser.add_argument("-o", "--out", required=True, help="output .npz (one directive) or folder")
    parser.add_argument("--fps", type=float, default=TEXT_FPS, help="frame rate of the inputs (default 20)")
    parser.add_argument("--no-scale", action="store_true", help="keep the source's size (default: our leg length)")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    jobs = [(p, lambda p=p: text_directives(p, args.fps, not args.no_scale)) for p in args.inputs]
    return write_directives_batch(jobs, args.out, args.json)
