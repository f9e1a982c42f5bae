"""M+: the dataset plus its upper/lower-body combinations and in-plane (yaw) rotations.

`combine(a, b)` and `rotate_yaw(m, angle)` build consistent motions through FK; `yaw_frames` is the same yaw as a
direct transform of the channels (no FK), tested against FK; `copy_yawed` does it while copying frames, in one
compiled pass a frame, for the episode sampler's hot path.
`MPlus` is the index of (lower, upper) clip pairs; combined clips are built on demand and cached.
"""

from __future__ import annotations

import fnmatch
import hashlib
import random
from collections import OrderedDict
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import torch

from mhc.dataset import Dataset, load_dataset
from mhc.humanoid import spec
from mhc.jit import compiled
from mhc.layout import LAYOUT
from mhc.motion import Motion, compute_frames
from mhc.npzfile import read_npz_checked, write_npz_atomic
from mhc.rotations import heading_angle, quat_mul, yaw_quat

LOWER_JOINTS = ("right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle")
MPLUS_VERSION = "mhc-mplus-1"


def _dof_indices(joints: tuple[str, ...]) -> list[int]:
    names = spec.dof_names()
    return [i for i, n in enumerate(names) if any(n == j or n.startswith(j + "_") for j in joints)]


LOWER_DOFS = _dof_indices(LOWER_JOINTS)


def _base(motion: Motion) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return motion.channel("root_pos"), motion.channel("root_quat"), motion.channel("dof_pos")


def loop_to_length(motion: Motion, length: int) -> Motion:
    """The motion repeated to `length` frames. Each cycle starts where the last ended: its frames are turned by
    the clip's heading change per cycle and moved onto the previous cycle's last root position (a looping clip's
    last frame is the first of its next cycle)."""
    if length <= motion.num_frames or motion.num_frames < 2:
        return motion.cropped(0, length)
    root_pos, root_quat, dof = _base(motion)
    dyaw = float(heading_angle(root_quat[-1]) - heading_angle(root_quat[0]))
    pos, quat, dofs = [root_pos], [root_quat], [dof]
    cycle = 0
    while sum(p.shape[0] for p in pos) < length:
        cycle += 1
        turned_pos, turned_quat = _yaw_about(root_pos[1:], root_quat[1:], dyaw * cycle, root_pos[0])
        offset = pos[-1][-1] - root_pos[0]  # turning about root_pos[0] keeps it fixed
        offset[2] = 0.0
        pos.append(turned_pos + offset)
        quat.append(turned_quat)
        dofs.append(dof[1:])
    cat = [torch.cat(x)[:length] for x in (pos, quat, dofs)]
    info = {
        "name": motion.name,
        "source": motion.source,
        "loop": False,
        "meta": {**motion.meta, "looped_cycles": cycle},
    }
    return Motion(compute_frames(*cat, motion.fps), motion.fps, **info)


def _yaw_about(root_pos: torch.Tensor, root_quat: torch.Tensor, angle: float | torch.Tensor, pivot: torch.Tensor):
    """Root positions (T, 3) and rotations (T, 4) turned by `angle` about the vertical axis through pivot (3,)."""
    angle = torch.as_tensor(angle, dtype=root_pos.dtype)
    c, s = torch.cos(angle), torch.sin(angle)
    d = root_pos - pivot
    pos = torch.stack((pivot[0] + c * d[:, 0] - s * d[:, 1], pivot[1] + s * d[:, 0] + c * d[:, 1], root_pos[:, 2]), -1)
    return pos, quat_mul(yaw_quat(angle.expand(root_quat.shape[0])), root_quat)


def rotate_yaw(motion: Motion, angle: float) -> Motion:
    """The whole clip turned by `angle` (rad) about the vertical axis through its first root position (via FK)."""
    root_pos, root_quat, dof = _base(motion)
    pos, quat = _yaw_about(root_pos, root_quat, angle, root_pos[0])
    return Motion(
        compute_frames(pos, quat, dof, motion.fps),
        motion.fps,
        motion.name,
        motion.source,
        motion.loop,
        dict(motion.meta),
    )


def combine(lower: Motion, upper: Motion) -> Motion:
    """Root and legs from `lower`, torso, head and arms (joint rotations) from `upper`, FK recomputed.

    Lengths: the shorter clip is looped if it loops, else the longer is cropped.
    """
    if lower.num_frames != upper.num_frames:
        short, long_ = (lower, upper) if lower.num_frames < upper.num_frames else (upper, lower)
        length = long_.num_frames if short.loop else short.num_frames
        lower = loop_to_length(lower, length) if lower.num_frames < length else lower.cropped(0, length)
        upper = loop_to_length(upper, length) if upper.num_frames < length else upper.cropped(0, length)
    root_pos, root_quat, dof = _base(lower)
    dof = upper.channel("dof_pos").clone()
    dof[:, LOWER_DOFS] = lower.channel("dof_pos")[:, LOWER_DOFS]
    name = lower.name if lower.name == upper.name else f"{lower.name}|{upper.name}"
    meta = {"lower": lower.name, "upper": upper.name}
    return Motion(
        compute_frames(root_pos, root_quat, dof, lower.fps),
        lower.fps,
        name,
        lower.source,
        lower.loop and upper.loop,
        meta,
    )


@cache
def planar_pairs() -> tuple[torch.Tensor, torch.Tensor, int]:
    """Flat indices of the (x, y) parts of every world-frame vector in the layout, points first.

    Points (root and body positions) turn about the pivot; the rest (velocities, heading, the columns of the
    world 6D rotations) are directions and only turn.
    """
    points = [LAYOUT.indices("root_pos")] + [LAYOUT.indices("global_pos", [b]) for b in spec.BODY_NAMES]
    directions = [LAYOUT.indices("root_lin_vel"), LAYOUT.indices("root_ang_vel"), LAYOUT.indices("root_heading")]
    for name in ("root_rot6d", "global_rot6d"):
        flat = LAYOUT.indices(name)
        directions += [flat[k : k + 3] for k in range(0, len(flat), 3)]
    pairs = points + directions
    return torch.tensor([p[0] for p in pairs]), torch.tensor([p[1] for p in pairs]), len(points)


def yaw_frames(
    frames: torch.Tensor, angle: torch.Tensor, pivot: torch.Tensor, target: torch.Tensor, inplace: bool = False
) -> torch.Tensor:
    """Frames (N, F) turned by angle (N,) about the vertical axis through pivot (N, 2) and moved so the pivot lands
    on target (N, 2), transforming every channel directly (heading-local channels are unchanged)."""
    out = frames if inplace else frames.clone()
    x_idx, y_idx, num_points = planar_pairs()
    x, y = out.index_select(1, x_idx), out.index_select(1, y_idx)  # (N, K), contiguous, unlike channel views
    x[:, :num_points] -= pivot[:, :1]
    y[:, :num_points] -= pivot[:, 1:]
    c, s = torch.cos(angle)[:, None], torch.sin(angle)[:, None]
    new_x, new_y = c * x - s * y, s * x + c * y
    new_x[:, :num_points] += target[:, :1]
    new_y[:, :num_points] += target[:, 1:]
    out.index_copy_(1, x_idx, new_x)
    out.index_copy_(1, y_idx, new_y)
    quat = LAYOUT.view(out, "root_quat")
    quat[:] = quat_mul(yaw_quat(angle), quat)
    return out


@cache
def _yaw_tables() -> tuple[np.ndarray, np.ndarray, int, int]:
    """planar_pairs as the compiled copy takes them, and the root quaternion's first column."""
    x_idx, y_idx, num_points = planar_pairs()
    return x_idx.numpy(), y_idx.numpy(), num_points, LAYOUT.indices("root_quat")[0]


@compiled
def _copy_yawed(src, first, out, angle, px, py, gx, gy, x_idx, y_idx, num_points, quat):
    """out[k] = src[first + k] turned as yaw_frames turns it, in float32 arithmetic as torch's."""
    a = np.float32(angle)
    c, s = np.cos(a), np.sin(a)
    px, py, gx, gy = np.float32(px), np.float32(py), np.float32(gx), np.float32(gy)
    hz, hw = np.sin(a / np.float32(2.0)), np.cos(a / np.float32(2.0))  # the yaw quaternion (0, 0, hz, hw)
    for k in range(out.shape[0]):
        row, frame = out[k], src[first + k]
        row[:] = frame
        for p in range(x_idx.shape[0]):
            x, y = frame[x_idx[p]], frame[y_idx[p]]
            if p < num_points:
                x, y = x - px, y - py
            new_x, new_y = c * x - s * y, s * x + c * y
            if p < num_points:
                new_x, new_y = new_x + gx, new_y + gy
            row[x_idx[p]], row[y_idx[p]] = new_x, new_y
        bx, by, bz, bw = frame[quat], frame[quat + 1], frame[quat + 2], frame[quat + 3]
        row[quat] = hw * bx - hz * by  # quat_mul((0, 0, hz, hw), b)
        row[quat + 1] = hw * by + hz * bx
        row[quat + 2] = hw * bz + hz * bw
        row[quat + 3] = hw * bw - hz * bz


def copy_yawed(src: np.ndarray, first: int, out: np.ndarray, angle: float, pivot: tuple[float, float],
               target: tuple[float, float]) -> None:  # fmt: skip
    """Frames src[first : first + len(out)] (float32 (T, F) arrays) into out, turned by angle about the vertical
    through pivot (x, y) and moved so the pivot lands on target: what yaw_frames gives for the same frames, to
    float32 rounding, without the copy and the turn each passing over the frames (~3x faster here)."""
    if out.ndim != 2 or src.ndim != 2 or out.shape[1] != LAYOUT.size or src.shape[1] != LAYOUT.size:
        raise ValueError(f"copy_yawed: frames {src.shape} and out {out.shape} must be (T, {LAYOUT.size})")
    if first < 0 or first + out.shape[0] > src.shape[0]:
        raise ValueError(f"copy_yawed: frames {first}..{first + out.shape[0] - 1} outside the {src.shape[0]} given")
    _copy_yawed(src, first, out, angle, *pivot, *target, *_yaw_tables())


@dataclass
class PairIndex:
    """M+ entries: entry k combines lower[k] (root + legs) with upper[k]; lower == upper is the original clip."""

    lower: np.ndarray
    upper: np.ndarray
    weight: np.ndarray


def build_pairs(
    dataset: Dataset, pairs: str | int = "all", seed: int = 0, weighting: str = "product",
    exclude_lower: tuple[str, ...] = (), exclude_upper: tuple[str, ...] = (),
) -> PairIndex:  # fmt: skip
    """All ordered clip pairs (originals included), or a seeded sample of `pairs` combinations plus the originals.

    exclude_lower/upper: fnmatch patterns of clips not used for that half (e.g. lying-down clips for the legs).
    weighting: "product" (w_lower · w_upper) or "uniform".
    """
    if weighting not in ("product", "uniform"):
        raise ValueError(f"unknown pair weighting {weighting!r}; valid: product, uniform")
    names = dataset.names()
    ok_lower = [i for i, n in enumerate(names) if not any(fnmatch.fnmatch(n, p) for p in exclude_lower)]
    ok_upper = set(i for i, n in enumerate(names) if not any(fnmatch.fnmatch(n, p) for p in exclude_upper))
    combos = [(a, b) for a in ok_lower for b in range(len(names)) if b in ok_upper and a != b]
    if pairs != "all":
        count = int(pairs)
        if count < 0:
            raise ValueError(f"--pairs must be 'all' or a non-negative count, got {pairs}")
        combos = random.Random(seed).sample(combos, min(count, len(combos)))
    entries = [(i, i) for i in range(len(names))] + sorted(combos)
    w = np.array(dataset.weights)
    weight = np.array([w[a] * w[b] if weighting == "product" else 1.0 for a, b in entries])
    return PairIndex(np.array([a for a, _ in entries]), np.array([b for _, b in entries]), weight)


def _fingerprint(path: str | Path) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()


class MPlus:
    """M+ over a dataset: `len(mplus)` entries, `mplus.get(k)` builds (and caches) entry k's motion."""

    def __init__(self, dataset: Dataset, index: PairIndex, cache_size: int = 512):
        self.dataset, self.index, self.cache_size = dataset, index, cache_size
        self._cache: OrderedDict[int, Motion] = OrderedDict()

    def __len__(self) -> int:
        return len(self.index.lower)

    def get(self, k: int) -> Motion:
        """Entry k: an original clip or a combination, built on first use and kept in an LRU cache."""
        if k in self._cache:
            self._cache.move_to_end(k)
            return self._cache[k]
        a, b = int(self.index.lower[k]), int(self.index.upper[k])
        motion = self.dataset.motions[a] if a == b else combine(self.dataset.motions[a], self.dataset.motions[b])
        self._cache[k] = motion
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return motion

    def entry_length(self, k: int) -> int:
        """Frames of entry k, without building it."""
        la, lb = (self.dataset.motions[int(i)] for i in (self.index.lower[k], self.index.upper[k]))
        if la.num_frames == lb.num_frames:
            return la.num_frames
        short = la if la.num_frames < lb.num_frames else lb
        return max(la.num_frames, lb.num_frames) if short.loop else short.num_frames

    def sizes(self) -> dict:
        """Entry count, total frames, and bytes if every entry were materialised vs the cache limit."""
        frames = sum(self.entry_length(k) for k in range(len(self)))
        per_frame = LAYOUT.size * 4
        return {"clips": len(self.dataset.motions), "entries": len(self), "combinations": int((self.index.lower != self.index.upper).sum()),
                "frames": frames, "materialised_bytes": frames * per_frame}  # fmt: skip


def save_mplus(path: str | Path, dataset_path: str | Path, index: PairIndex) -> None:
    """Write the M+ index (not the frames): the dataset it refers to, its fingerprint, and the pairs."""
    write_npz_atomic(path, {
        "format_version": np.array(MPLUS_VERSION), "dataset": np.array(str(Path(dataset_path).resolve())),
        "dataset_sha1": np.array(_fingerprint(dataset_path)), "lower": index.lower, "upper": index.upper,
        "weight": index.weight,
    })  # fmt: skip


def load_mplus(path: str | Path, cache_size: int = 512) -> MPlus:
    """Open an M+ index; the dataset file it names must be unchanged since `mhc augment`."""
    arrays = read_npz_checked(path, "M+ index", MPLUS_VERSION, ("dataset", "dataset_sha1", "lower", "upper", "weight"))
    dataset_path = Path(str(arrays["dataset"]))
    if not dataset_path.is_file():
        raise ValueError(f"{path}: its dataset {dataset_path} is missing")
    if _fingerprint(dataset_path) != str(arrays["dataset_sha1"]):
        raise ValueError(f"{path}: its dataset {dataset_path} changed since `mhc augment`; run it again")
    dataset = load_dataset(dataset_path)
    index = PairIndex(arrays["lower"], arrays["upper"], arrays["weight"])
    if index.lower.max(initial=0) >= len(dataset.motions) or index.upper.max(initial=0) >= len(dataset.motions):
        raise ValueError(f"{path}: pairs refer to clips beyond the dataset's {len(dataset.motions)}")
    return MPlus(dataset, index, cache_size)


def mplus_from_dataset(dataset: Dataset, **pair_options) -> MPlus:
    """M+ straight from a loaded dataset (no index file)."""
    return MPlus(dataset, build_pairs(dataset, **pair_options))
