"""What every motion reader shares: the error type and the y-up → z-up change of axes."""

from __future__ import annotations

from pathlib import Path

import torch


class MotionFormatError(ValueError):
    """A motion file that cannot be read; the message names the file and the problem on one line."""

    def __init__(self, path: str | Path, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = str(path)
        self.problem = problem


# y-up (x forward, y up, z right) → z-up (x forward, y left, z up): (x, y, z) ↦ (x, -z, y), a proper rotation.
Y_UP_TO_Z_UP = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def y_up_vectors_to_z_up(v: torch.Tensor) -> torch.Tensor:
    """Vectors (..., 3) given in y-up axes, expressed in z-up axes."""
    return v @ Y_UP_TO_Z_UP.to(v.dtype).T


def y_up_quats_to_z_up(q: torch.Tensor) -> torch.Tensor:
    """Rotations (..., 4) xyzw given in y-up axes, expressed in z-up axes (C q C^T)."""
    return torch.cat((y_up_vectors_to_z_up(q[..., :3]), q[..., 3:]), dim=-1)


def require_finite(path: str | Path, name: str, values: torch.Tensor) -> None:
    """Raise MotionFormatError if `values` holds a NaN or infinity."""
    if not torch.isfinite(values).all():
        frame = int((~torch.isfinite(values)).reshape(values.shape[0], -1).any(-1).nonzero()[0])
        raise MotionFormatError(path, f"non-finite {name} at frame {frame}")
