"""Motion file readers, one module per format, picked by `--format` or by file type.

Each reader module has `read(path) -> Motion` (30 Hz, z-up) and raises MotionFormatError for bad input.
Modules load lazily so that a reader's dependencies cost nothing until it is used.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

from mhc.formats.base import MotionFormatError
from mhc.motion import Motion

# format name → (module, file suffixes)
READERS: dict[str, tuple[str, tuple[str, ...]]] = {
    "deepmimic": ("mhc.formats.deepmimic", (".txt",)),
    "poselib": ("mhc.formats.poselib", (".npy",)),
    "bvh": ("mhc.formats.bvh", (".bvh",)),
    "smpl": ("mhc.formats.smpl", (".npz", ".pkl")),
}
MOTION_SUFFIXES = tuple(s for _, suffixes in READERS.values() for s in suffixes)


def detect_format(path: str | Path) -> str:
    """The format name for a file, from its suffix; the error lists the known suffixes."""
    suffix = Path(path).suffix.lower()
    for name, (_, suffixes) in READERS.items():
        if suffix in suffixes:
            return name
    raise MotionFormatError(
        path, f"unknown motion format {suffix!r}; known: {', '.join(MOTION_SUFFIXES)} (or pass --format)"
    )


def read_motion(path: str | Path, format: str | None = None, **options) -> Motion:
    """Read one motion file with the named reader (detected from the suffix when None)."""
    path = Path(path)
    name = format or detect_format(path)
    if name not in READERS:
        raise ValueError(f"unknown format {name!r}; valid formats: {', '.join(READERS)}")
    if not path.is_file():
        raise MotionFormatError(path, "no such file")
    module = importlib.import_module(READERS[name][0])
    accepted = inspect.signature(module.read).parameters
    motion = module.read(path, **{k: v for k, v in options.items() if k in accepted and v is not None})
    try:
        motion.check_finite()
    except ValueError as exc:
        raise MotionFormatError(path, str(exc)) from None
    return motion


__all__ = ["MOTION_SUFFIXES", "READERS", "MotionFormatError", "detect_format", "read_motion"]
