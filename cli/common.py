"""What every subcommand shares: exit codes, JSON output, progress bars only on a terminal."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from tqdm import tqdm

from mhc.augment import combine

EXIT_OK = 0
EXIT_SOME_FAILED = 1  # the command ran, but some inputs failed (with --skip-bad)
EXIT_BAD_INPUT = 2  # bad arguments or bad input: nothing was written
EXIT_RUN_FAILED = 3  # a run stopped partway (a training run diverged): what it had saved stays as it was


def progress(total: int, desc: str, unit: str = "clip"):
    """A tqdm bar on stderr, drawn only when stderr is a terminal (quiet in CI and batch use)."""
    return tqdm(total=total, desc=desc, unit=unit, disable=not sys.stderr.isatty(), leave=False)


def note_first_compile() -> None:
    """One line on stderr where the env's numba loops (those imported so far) are not cached yet: their first use
    on a machine compiles them for ~45 s, with nothing on screen otherwise."""
    from mhc.jit import first_compile_note

    note = first_compile_note()
    if note:
        print(f"mhc: note: {note}", file=sys.stderr)


def print_json(payload: dict) -> None:
    """The machine-readable summary on stdout, strict JSON: NaN and infinities (a statistic with nothing to count
    yet) become null, which json.dump would write as NaN, a token JSON parsers refuse."""
    json.dump(_strict(payload), sys.stdout, indent=2, default=str, allow_nan=False)
    sys.stdout.write("\n")


def _strict(value):
    """value with every non-finite float, in nested dicts, lists and tuples, as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value


def fail(message: str, code: int = EXIT_BAD_INPUT) -> int:
    """One clear line on stderr; returns the exit code."""
    print(f"mhc: error: {message}", file=sys.stderr)
    return code


def add_json_flag(parser) -> None:
    """--json: print a machine-readable summary instead of the table."""
    parser.add_argument("--json", action="store_true", help="print a machine-readable JSON summary on stdout")


def add_stage_parser(subparsers, name: str, help: str, doc: str):
    """A subcommand parser whose --help is the stage module's docstring (with its examples), kept as written."""
    return subparsers.add_parser(name, help=help, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)


def add_clip_arguments(parser, all_help: str) -> None:
    """--clip NAME (repeatable), --all and --combine LOWER UPPER: which dataset clips a stage works on."""
    parser.add_argument("--clip", action="append", default=[], help="clip name (repeatable); see `mhc info DATASET`")
    parser.add_argument("--all", action="store_true", help=all_help)
    parser.add_argument("--combine", nargs=2, metavar=("LOWER", "UPPER"),
                        help="the M+ combination: root and legs of LOWER, torso, head and arms of UPPER")  # fmt: skip


def select_motions(dataset, args) -> list:
    """The motions chosen by --clip / --all / --combine; ValueError when none is chosen or a name is unknown."""
    motions = [dataset.get(n) for n in (dataset.names() if args.all else args.clip)]
    if args.combine:
        motions.append(combine(dataset.get(args.combine[0]), dataset.get(args.combine[1])))
    if not motions:
        raise ValueError(
            "choose clips with --clip NAME, --combine LOWER UPPER or --all; clips: " + ", ".join(dataset.names())
        )
    return motions


def output_paths(out, motions: list, suffix: str) -> list:
    """One output per motion: `out` itself for a single one given as a file, else out/<name><suffix>."""
    out = Path(out)
    if len(motions) == 1 and out.suffix:
        return [out]
    if out.suffix:
        raise ValueError(f"{out}: several outputs need a folder for -o, not a file")
    return [out / f"{m.name.replace('|', '+')}{suffix}" for m in motions]


def run_each(items: list[tuple[str, object]], job, desc: str, unit: str = "file",
             catch: tuple = (ValueError, OSError)) -> tuple[list[tuple[str, object]], dict[str, str]]:  # fmt: skip
    """job(item) for every (name, item), with a progress bar; an input that fails gets one error line naming it and
    is skipped. Returns [(name, result)] of those that went through and {name: error} of those that did not."""
    done, errors = [], {}
    with progress(len(items), desc, unit=unit) as bar:
        for name, item in items:
            try:
                done.append((name, job(item)))
            except catch as exc:
                errors[name] = str(exc)
                fail(str(exc) if str(exc).startswith(str(name)) else f"{name}: {exc}")
            bar.update(1)
    return done, errors


def write_directives_batch(jobs: list[tuple[str, object]], out, as_json: bool, unit: str = "file") -> int:
    """Run converter jobs [(input name, () -> [Directive])], write each directive under `out` (a file for one
    directive, else a folder: <name>.npz), report per-input errors, print the summary; returns the exit code
    (0 all converted, 1 some failed, 2 none)."""
    from mhc.directive import save_directive

    out = Path(out)

    def convert_and_write(job) -> list[dict]:
        directives = job()
        if out.suffix and (len(jobs) > 1 or len(directives) > 1):
            raise ValueError(f"{out}: several directives need a folder for -o, not a file")
        rows = []
        for d in directives:
            path = out if out.suffix else out / f"{d.name.replace('|', '+')}.npz"
            save_directive(path, d)
            rows.append({"out": str(path), "frames": d.num_frames, "seconds": d.num_frames / d.fps,
                         "values_given_per_frame": float(d.mask.sum(1).float().mean()), "provenance": d.provenance})  # fmt: skip
        return rows

    done, errors = run_each(jobs, convert_and_write, "converting", unit)
    written = [{"input": source, **row} for source, rows in done for row in rows]
    lines = lambda rows: (f"{w['input']}: wrote {w['out']} ({w['frames']} frames, {w['seconds']:.1f} s, "
                          f"{w['values_given_per_frame']:.0f} values given per frame)" for w in rows)  # fmt: skip
    return report_batch("written", written, errors, as_json, lines)


def report_batch(key: str, results, errors: dict[str, str], as_json: bool, lines) -> int:
    """Print a batch's summary, as JSON {key: results, "errors": errors} or as the lines(results) strings, and
    return its exit code (batch_exit_code)."""
    if as_json:
        print_json({key: results, "errors": errors})
    else:
        for line in lines(results):
            print(line)
    return batch_exit_code(len(results), len(errors))


def batch_exit_code(done: int, failed: int) -> int:
    """0 when every input went through, 1 when some failed, 2 when none went through."""
    if not done:
        return EXIT_BAD_INPUT
    return EXIT_SOME_FAILED if failed else EXIT_OK
