"""mhc: a Masked Humanoid Controller pipeline. Run `mhc COMMAND --help` for each stage and its examples."""

from __future__ import annotations

import argparse
import sys

from mhc.quiet import silenced_output

with silenced_output():  # pybullet prints its build time at import: keep stdout clean for --json, stderr for errors
    import pybullet  # noqa: F401

from cli import (augment, directive, evaluate, fallen_bank, info, joystick, play, plot, prepare_data, show, text,  # noqa: E402
                 track_video, train, vr)

STAGES = (prepare_data, augment, fallen_bank, directive, track_video, vr, joystick, text, train, plot, evaluate, play,
          show, info)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand."""
    parser = argparse.ArgumentParser(prog="mhc", description=__doc__)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for stage in STAGES:
        stage.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `mhc` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
