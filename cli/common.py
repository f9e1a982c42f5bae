"""What every subcommand shares: exit codes, JSON output, progress bars only on a terminal."""

from __future__ import annotations

import json
import sys

from tqdm import tqdm

EXIT_OK = 0
EXIT_SOME_FAILED = 1  # the command ran, but some inputs failed (with --skip-bad)
EXIT_BAD_INPUT = 2  # bad arguments or bad input: nothing was written


def progress(total: int, desc: str, unit: str = "clip"):
    """A tqdm bar on stderr, drawn only when stderr is a terminal (quiet in CI and batch use)."""
    return tqdm(total=total, desc=desc, unit=unit, disable=not sys.stderr.isatty(), leave=False)


def print_json(payload: dict) -> None:
    """The machine-readable summary on stdout."""
    json.dump(payload, sys.stdout, indent=2, default=str)
    sys.stdout.write("\n")


def fail(message: str, code: int = EXIT_BAD_INPUT) -> int:
    """One clear line on stderr; returns the exit code."""
    print(f"mhc: error: {message}", file=sys.stderr)
    return code


def add_json_flag(parser) -> None:
    """--json: print a machine-readable summary instead of the table."""
    parser.add_argument("--json", action="store_true", help="print a machine-readable JSON summary on stdout")
