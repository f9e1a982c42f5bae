"""mhc: a Masked Humanoid Controller pipeline. Run `mhc COMMAND --help` for each stage and its examples."""

from __future__ import annotations

import argparse
import ctypes
import os
import sys


def _import_pybullet_quietly() -> None:
    """pybullet prints its build time at import; keep stdout clean for --json and stderr for one-line errors."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    os.close(devnull)
    try:
        import pybullet  # noqa: F401
    finally:
        ctypes.CDLL(None).fflush(None)  # flush C's stdio buffers while they still point at /dev/null
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)


_import_pybullet_quietly()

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
