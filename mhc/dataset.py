"""The prepared dataset file: every clip's frames in one `.npz` that numpy alone reads (no pickle).

See docs/formats.md for the keys. Clips are concatenated along time; clip k is frames[start[k] : start[k] + length[k]].
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.motion import Motion
from mhc.npzfile import layout_array, read_npz_checked, write_npz_atomic

FORMAT_VERSION = "mhc-dataset-1"


@dataclass
class Dataset:
    """Clips (Motion, all at one fps) and their sampling weights."""

    motions: list[Motion]
    weights: list[float]

    @property
    def fps(self) -> float:
        """The common frame rate."""
        return self.motions[0].fps if self.motions else 30.0

    def names(self) -> list[str]:
        """Clip names in order."""
        return [m.name for m in self.motions]

    def get(self, name: str) -> Motion:
        """A clip by name; the error lists the names."""
        for m in self.motions:
            if m.name == name:
                return m
        raise ValueError(f"no clip {name!r}; clips: {', '.join(self.names())}")


def save_dataset(path: str | Path, dataset: Dataset) -> None:
    """Write the dataset file atomically."""
    if not dataset.motions:
        raise ValueError(f"{path}: no clips to write")
    fps = {m.fps for m in dataset.motions}
    if len(fps) != 1:
        raise ValueError(f"{path}: clips have different frame rates {sorted(fps)}")
    frames = torch.cat([m.frames for m in dataset.motions]).numpy().astype(np.float32)
    lengths = np.array([m.num_frames for m in dataset.motions], dtype=np.int64)
    arrays = {
        "format_version": np.array(FORMAT_VERSION),
        "fps": np.array(dataset.fps, dtype=np.float64),
        "layout": layout_array(),
        "body_names": np.array(spec.BODY_NAMES),
        "body_parents": np.array(spec.PARENTS, dtype=np.int64),
        "dof_names": np.array(spec.dof_names()),
        "frames": frames,
        "global_pos": frames[:, LAYOUT.channel("global_pos").slice].reshape(-1, spec.NUM_BODIES, 3),
        "clip_name": np.array([m.name for m in dataset.motions]),
        "clip_source": np.array([m.source for m in dataset.motions]),
        "clip_start": np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.int64),
        "clip_length": lengths,
        "clip_weight": np.array(dataset.weights, dtype=np.float64),
        "clip_loop": np.array([m.loop for m in dataset.motions], dtype=bool),
        "clip_retarget_error_mm": np.array([m.meta.get("retarget_error_mm", math.nan) for m in dataset.motions]),
        "clip_meta": np.array([json.dumps(m.meta, default=str) for m in dataset.motions]),
    }
    write_npz_atomic(path, arrays)


REQUIRED_KEYS = ("fps", "layout", "frames", "clip_name", "clip_start", "clip_length", "clip_weight", "clip_loop")


def load_dataset(path: str | Path) -> Dataset:
    """Read a dataset file, validating version, keys, layout and shapes; errors name the file."""
    arrays = read_npz_checked(path, "dataset", FORMAT_VERSION, REQUIRED_KEYS)
    frames = torch.from_numpy(arrays["frames"])
    starts, lengths = arrays["clip_start"], arrays["clip_length"]
    if frames.ndim != 2 or frames.shape[1] != LAYOUT.size or int(lengths.sum()) != frames.shape[0]:
        raise ValueError(
            f"{path}: frames {tuple(frames.shape)} do not match the clip table ({int(lengths.sum())} frames)"
        )
    meta = arrays.get("clip_meta", np.array(["{}"] * len(starts)))
    sources = arrays.get("clip_source", np.array([""] * len(starts)))
    motions = [
        Motion(frames[s : s + n].clone(), float(arrays["fps"]), name=str(name), source=str(src), loop=bool(loop),
               meta=json.loads(str(m)))
        for s, n, name, src, loop, m in zip(starts, lengths, arrays["clip_name"], sources, arrays["clip_loop"], meta)
    ]  # fmt: skip
    return Dataset(motions, [float(w) for w in arrays["clip_weight"]])
