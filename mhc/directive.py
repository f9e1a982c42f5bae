"""Directive: a Motion (the values), a bool mask of the same layout (T, F), and metadata; and its file.

Masked values are never read: `masked_values()` replaces them by zeros with `torch.where`, so NaN or garbage
under the mask cannot leak into observations, rewards or metrics.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from mhc.layout import LAYOUT
from mhc.masks import preset_mask
from mhc.motion import Motion
from mhc.npzfile import layout_array, read_npz_checked, write_npz_atomic

FORMAT_VERSION = "mhc-directive-1"
MODALITIES = ("mocap", "video", "vr", "joystick", "text", "synthetic")
REQUIRED_KEYS = ("fps", "layout", "values", "mask", "modality")


@dataclass
class Directive:
    """values (T, F) in LAYOUT, mask (T, F) bool, fps, source modality and free-form provenance."""

    values: torch.Tensor
    mask: torch.Tensor
    fps: float = 30.0
    modality: str = "mocap"
    name: str = ""
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.values.ndim != 2 or self.values.shape[1] != LAYOUT.size:
            raise ValueError(f"directive values must be (T, {LAYOUT.size}), got {tuple(self.values.shape)}")
        if self.mask.shape == (LAYOUT.size,):
            self.mask = self.mask.expand_as(self.values).clone()
        if self.mask.shape != self.values.shape or self.mask.dtype != torch.bool:
            raise ValueError(
                f"directive mask must be bool {tuple(self.values.shape)}, got {self.mask.dtype} {tuple(self.mask.shape)}"
            )
        if self.modality not in MODALITIES:
            raise ValueError(f"unknown modality {self.modality!r}; valid: {', '.join(MODALITIES)}")

    @classmethod
    def from_motion(cls, motion: Motion, mask: str | torch.Tensor = "full", **info) -> Directive:
        """A directive that gives the motion's values under a preset name or an explicit mask (F,) / (T, F)."""
        m = preset_mask(mask) if isinstance(mask, str) else mask
        provenance = {"clip": motion.name, "source": motion.source, **({"mask": mask} if isinstance(mask, str) else {})}
        info.setdefault("name", motion.name)
        info.setdefault("provenance", provenance)
        return cls(motion.frames.clone(), m.clone(), fps=motion.fps, **info)

    @property
    def num_frames(self) -> int:
        """T."""
        return self.values.shape[0]

    def masked_values(self) -> torch.Tensor:
        """Values (T, F) with every masked entry set to 0 (never read)."""
        return torch.where(self.mask, self.values, torch.zeros((), dtype=self.values.dtype))

    def channel(self, name: str) -> tuple[torch.Tensor, torch.Tensor]:
        """(values, mask) of one channel, each (T, *shape); masked values are zero."""
        return LAYOUT.view(self.masked_values(), name), LAYOUT.view(self.mask, name)


def save_directive(path: str | Path, directive: Directive) -> None:
    """Write a directive file atomically (see docs/formats.md)."""
    write_npz_atomic(path, {
        "format_version": np.array(FORMAT_VERSION),
        "fps": np.array(directive.fps, dtype=np.float64),
        "layout": layout_array(),
        "values": directive.masked_values().numpy().astype(np.float32),
        "mask": directive.mask.numpy(),
        "modality": np.array(directive.modality),
        "name": np.array(directive.name),
        "provenance": np.array(json.dumps(directive.provenance, default=str)),
    })  # fmt: skip


def load_directive(path: str | Path) -> Directive:
    """Read and validate a directive file; every error names the file and the problem."""
    arrays = read_npz_checked(path, "directive", FORMAT_VERSION, REQUIRED_KEYS)
    values, mask = torch.from_numpy(arrays["values"]).float(), torch.from_numpy(arrays["mask"])
    if values.ndim != 2 or values.shape[1] != LAYOUT.size or mask.shape != values.shape or mask.dtype != torch.bool:
        raise ValueError(
            f"{path}: values {tuple(values.shape)} and mask {tuple(mask.shape)} {mask.dtype} must both be (T, {LAYOUT.size}), mask bool"
        )
    if values.shape[0] == 0:
        raise ValueError(f"{path}: zero frames")
    bad = mask & ~torch.isfinite(values)
    if bad.any():
        frame, col = (int(v) for v in bad.nonzero()[0])
        name = next(c.name for c in LAYOUT.channels.values() if c.start <= col < c.start + c.size)
        raise ValueError(f"{path}: non-finite selected value in channel {name} at frame {frame}")
    try:
        return Directive(values, mask, fps=float(arrays["fps"]), modality=str(arrays["modality"]),
                         name=str(arrays.get("name", "")), provenance=json.loads(str(arrays.get("provenance", "{}"))))  # fmt: skip
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
