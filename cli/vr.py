"""VR logs → head-and-hands directives (the `vr` mask: positions and orientations of the head and both hands; a
headset-only log gives the head alone). Reads our own JSON/CSV schema (docs/formats.md), A-Frame/WebVR
recordings (HTC Vive) and Unity Quest 2 headset CSVs; converts to z-up, right-handed metres at 30 Hz.

examples:
  mhc vr ../shared/data/vr/aframe_vive_tracked-recording.json -o out/vr_vive.npz
  mhc vr logs/*.json logs/*.txt -o out/vr/ --json
"""

from __future__ import annotations

import warnings

from cli.common import add_json_flag, add_stage_parser, write_directives_batch
from mhc.convert.vr import vr_directive


def add_parser(subparsers) -> None:
    """Register `mhc vr`."""
    parser = add_stage_parser(subparsers, "vr", "VR headset/controller logs → directives", __doc__)
    parser.add_argument("inputs", nargs="+", help="VR logs (.json, .csv, Unity .txt)")
    parser.add_argument("-o", "--out", required=True, help="output .npz (one directive) or folder")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def _convert(path: str) -> list:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        directive = vr_directive(path)
    for w in caught:
        print(f"mhc: warning: {w.message}", file=__import__("sys").stderr)
    return [directive]


def run(args) -> int:
    return write_directives_batch([(p, lambda p=p: _convert(p)) for p in args.inputs], args.out, args.json)
