"""The versioned .npz files mhc writes (dataset, directive, M+ index, fallen-pose bank): atomic writes and
validated reads, with every error naming the file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from mhc.layout import LAYOUT


def write_npz_atomic(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays to `path` through a temporary file in the same folder, so no half-written file is left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def layout_array() -> np.ndarray:
    """The frame layout as stored in files (JSON)."""
    return np.array(json.dumps(LAYOUT.describe()))


def read_npz_checked(path: str | Path, kind: str, version: str, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    """All arrays of an mhc file of `kind`, after checking readability, keys, version and (if stored) layout."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ValueError(f"{path}: no such {kind} file") from None
    except Exception as exc:  # zipfile, pickle and numpy raise many types for a corrupt file
        raise ValueError(f"{path}: not a readable {kind} file ({type(exc).__name__}: {exc})") from None
    missing = [k for k in ("format_version", *required) if k not in arrays]
    if missing:
        raise ValueError(f"{path}: not an mhc {kind} (missing keys {missing})")
    if str(arrays["format_version"]) != version:
        raise ValueError(f"{path}: {kind} version {arrays['format_version']}, this mhc reads {version}")
    if "layout" in arrays and json.loads(str(arrays["layout"])) != LAYOUT.describe():
        raise ValueError(f"{path}: frame layout differs from this mhc's; make the {kind} again")
    return arrays
