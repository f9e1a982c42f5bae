"""Joystick commands → root directives (the `root` mask: planar velocity, heading, pelvis height), from a
command log (CSV: t, forward, lateral, turn_rate or heading, optional height, buttons) or a script. An upper-body
clip can be layered on (its torso, head and arm joint rotations).

examples:
  mhc joystick --script "walk 2s; turn left 90; run 3s; crouch 2s" -o out/joy.npz
  mhc joystick logs/*.csv -o out/joystick/ --json
  mhc joystick --script "walk 4s" --upper-clip humanoid3d_punch --dataset out/deepmimic.npz -o out/walk_punch.npz
"""

from __future__ import annotations

from pathlib import Path

from cli.common import add_json_flag, add_stage_parser, fail, write_directives_batch
from mhc.convert.joystick import joystick_directive, parse_script, read_command_log


def add_parser(subparsers) -> None:
    """Register `mhc joystick`."""
    parser = add_stage_parser(subparsers, "joystick", "joystick commands or a script → root directives", __doc__)
    parser.add_argument("inputs", nargs="*", help="command logs (.csv)")
    parser.add_argument("--script", action="append", default=[], help="a command script (repeatable)")
    parser.add_argument("--upper-clip", help="clip whose upper-body joint rotations are added")
    parser.add_argument("--dataset", help="prepared dataset (.npz) holding --upper-clip")
    parser.add_argument("-o", "--out", required=True, help="output .npz (one directive) or folder")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    if not args.inputs and not args.script:
        return fail("give command logs or --script")
    upper = None
    if args.upper_clip:
        if not args.dataset:
            return fail("--upper-clip needs --dataset")
        from mhc.dataset import load_dataset

        try:
            upper = load_dataset(args.dataset).get(args.upper_clip)
        except ValueError as exc:
            return fail(str(exc))

    def from_log(path):
        segments, buttons = read_command_log(path)
        return [joystick_directive(segments, Path(path).stem, {"source": path, "buttons": buttons}, upper)]

    jobs = [(p, lambda p=p: from_log(p)) for p in args.inputs]
    jobs += [(f"script {i}", lambda s=s, i=i: [joystick_directive(parse_script(s), f"joystick_script_{i}",
                                                                  {"script": s}, upper)])
             for i, s in enumerate(args.script)]  # fmt: skip
    return write_directives_batch(jobs, args.out, args.json, unit="input")
