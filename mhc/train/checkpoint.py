"""Training checkpoints: one torch file per save, written atomically, read back with clear errors.

A checkpoint holds the resolved config, the networks, optimisers, normalisers, every random state, the sample
counter, the replay buffer and the env's exact state (buffers and physics snapshot), so `--resume` continues
the run as if it had not stopped. Playback and evaluation need only the config, controller and normaliser.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

CHECKPOINT_VERSION = "mhc-checkpoint-1"
REQUIRED = ("format_version", "config", "iteration", "samples", "controller", "obs_norm")


def save_checkpoint(path: str | Path, payload: dict) -> None:
    """Write payload (plus the format version) to path through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save({"format_version": CHECKPOINT_VERSION, **payload}, f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint's payload, after checking it is readable, an mhc checkpoint, and of this version."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint")
    try:
        # weights_only: a checkpoint from elsewhere cannot run code; ours holds tensors and plain data only
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types (pickle, zip, runtime) for a damaged file
        raise ValueError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(payload, dict) or any(k not in payload for k in REQUIRED):
        raise ValueError(f"{path}: not an mhc checkpoint (missing {[k for k in REQUIRED if k not in payload]})")
    if payload["format_version"] != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {payload['format_version']}, this mhc reads {CHECKPOINT_VERSION}")
    return payload
