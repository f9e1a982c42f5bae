"""What every modality converter shares: axis changes to mhc's z-up frame, resampling to 30 Hz, masked temporal
smoothing, and packing given channels into a Directive (everything not given is masked and zero).

Axis conventions converted here (all right-handed after conversion; ours: x forward, y left, z up, metres):
  Y_UP_FACING_Z   HumanML3D / SMPL exports: y up, the body faces +z, its left is +x  → ours (z, x, y).
  Y_UP_FACING_NEG_Z  OpenXR, WebXR, A-Frame: y up, forward −z, right +x             → ours (−z, −x, y).
"""

from __future__ import annotations

import numpy as np
import torch

from mhc.directive import Directive
from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.motion import TARGET_FPS, compute_frames, lowest_frame_height
from mhc.rotations import quat_slerp

Y_UP_FACING_Z = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
Y_UP_FACING_NEG_Z = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def zero_pose_positions() -> np.ndarray:
    """(J, 3) body positions of the standing zero pose with its lowest point on the floor."""
    frames = compute_frames(torch.zeros(1, 3), torch.tensor([[0.0, 0.0, 0.0, 1.0]]), torch.zeros(1, spec.NUM_DOFS),
                            TARGET_FPS)  # fmt: skip
    pos = LAYOUT.view(frames, "global_pos")[0].double().numpy().copy()
    pos[:, 2] -= float(lowest_frame_height(frames))
    return pos


def resample_times(times: np.ndarray, fps: float = TARGET_FPS) -> np.ndarray:
    """The output clock: fps ticks from the first to the last input time."""
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1 or len(times) < 2 or not np.all(np.diff(times) > 0):
        raise ValueError("need at least two strictly increasing timestamps")
    return times[0] + np.arange(int(np.floor((times[-1] - times[0]) * fps)) + 1) / fps


def resample_linear(times: np.ndarray, values: np.ndarray, new_times: np.ndarray,
                    valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """values (T, ...) at times → new_times, linear; valid (T, ...) bool per value: an output value is valid when
    both input samples it is made from are."""
    idx, w = _bracket(times, new_times)
    w = w.reshape(-1, *([1] * (values.ndim - 1)))
    out = values[idx] * (1 - w) + values[idx + 1] * w
    if valid is None:
        return out, np.ones(out.shape, dtype=bool)
    return out, valid[idx] & valid[idx + 1]


def _bracket(times: np.ndarray, new_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each new time, the input sample before it and the fraction (0..1) of the way to the next one."""
    idx = np.clip(np.searchsorted(times, new_times, side="right") - 1, 0, len(times) - 2)
    return idx, ((new_times - times[idx]) / (times[idx + 1] - times[idx])).clip(0.0, 1.0)


def resample_quat(times: np.ndarray, quats: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """xyzw quaternions (T, K, 4) → new_times, by slerp (the project's quat_slerp)."""
    idx, w = _bracket(times, new_times)
    a, b = torch.from_numpy(quats[idx]), torch.from_numpy(quats[idx + 1])
    return quat_slerp(a, b, torch.from_numpy(w)[:, None].expand(a.shape[:-1])).numpy()


def smooth(values: np.ndarray, valid: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian smoothing over time (axis 0) that uses only valid samples (normalised convolution)."""
    if sigma_frames <= 0:
        return values
    radius = int(np.ceil(3 * sigma_frames))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma_frames) ** 2)
    flat_v = np.where(valid, values, 0.0).reshape(values.shape[0], -1)
    flat_w = valid.astype(np.float64).reshape(values.shape[0], -1)
    conv = lambda x: np.stack([np.convolve(x[:, k], kernel, mode="same") for k in range(x.shape[1])], 1)
    num, den = conv(flat_v), conv(flat_w)
    out = np.where(den > 1e-9, num / np.maximum(den, 1e-9), flat_v).reshape(values.shape)
    return np.where(valid, out, values)


def directive_from_channels(channels: dict[str, tuple[np.ndarray, np.ndarray]], fps: float, modality: str,
                            name: str, provenance: dict) -> Directive:  # fmt: skip
    """A Directive from {channel: (values (T, *shape), given (T, *shape) bool)}; other channels masked."""
    lengths = {v.shape[0] for v, _ in channels.values()}
    if len(lengths) != 1:
        raise ValueError(f"channels of different lengths {sorted(lengths)}")
    t = lengths.pop()
    if t < 1:
        raise ValueError("no frames to write")
    values = torch.zeros(t, LAYOUT.size)
    mask = torch.zeros(t, LAYOUT.size, dtype=torch.bool)
    for name_, (v, given) in channels.items():
        c = LAYOUT.channel(name_)
        v = np.asarray(v, dtype=np.float64).reshape(t, -1)
        given = np.broadcast_to(np.asarray(given, dtype=bool), (t, *c.shape)).reshape(t, -1)
        if not np.isfinite(v[given]).all():
            raise ValueError(f"non-finite values in the given {name_} entries")
        values[:, c.slice] = torch.from_numpy(np.where(given, v, 0.0)).float()
        mask[:, c.slice] = torch.from_numpy(given.copy())
    return Directive(values, mask, fps=fps, modality=modality, name=name, provenance=provenance)
