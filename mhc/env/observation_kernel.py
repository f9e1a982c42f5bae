"""The env's observations of all envs in one numba loop: the same values as mhc.env.observations.observation.

Per env: the heading (yaw) of the simulated root, the pose features (root height; root 6D rotation and velocities
turned by -yaw; joint rotations, local positions and DoF velocities copied), then for each of the H directive
frames after t its look block's values and mask bits copied and its planar pairs turned (points taken relative to
the root's ground point first, a pair not given left zero). The tables below say which columns do what; they are
built from observations.py's definitions, and passed to the loop as arguments (numba bakes globals into its disk
cache, which would not see a changed layout).

Why: inside the compiled post-physics kernel the observation was ~0.35-0.42 ms at N = 64 with warm caches
(inductor ran it as ~100 loops over intermediate buffers); as one pass over each env's rows it is ~0.1 ms.

`look_blocks` is observations.look_block in one numba pass a frame, with the same values (they are copies and
mask bits: nothing is rounded): the look blocks of an episode's first frames and of each chunk written after them
took ~0.5 ms for 32 x 32 frames as torch's ~20 operations over (K, W, ...) intermediates.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from mhc.env.observations import (
    LOOK_BITS,
    LOOK_GIVEN_X,
    LOOK_GIVEN_Y,
    LOOK_INDEX,
    LOOK_RUNS,
    LOOK_WIDTH,
    MASK_BLOCKS,
    PAIR_RUNS,  # fmt: skip
    PAIR_X,
    PAIR_Y,
    POSE_SIZE,
    lookahead_size,
)
from mhc.jit import compiled
from mhc.layout import LAYOUT


@dataclass(frozen=True)
class ObservationTables:
    """Where the kernel reads and writes. scalars: root_pos column, root_quat column, POSE_SIZE, the lookahead's
    width a frame; copy_src/copy_dst: pose columns copied one to one; turn_src/turn_dst: pose 3-vectors whose x, y
    are turned; pair_x: look columns of each planar pair's x (its y follows), pair_given_x/_y: the block columns
    saying whether they are given, pair_point: whether the pair is a point."""

    scalars: np.ndarray
    copy_src: np.ndarray
    copy_dst: np.ndarray
    turn_src: np.ndarray
    turn_dst: np.ndarray
    pair_x: np.ndarray
    pair_given_x: np.ndarray
    pair_given_y: np.ndarray
    pair_point: np.ndarray

    @staticmethod
    def build() -> ObservationTables:
        """The tables of observations.pose_features and turn_look, in their column order."""
        column = lambda name: LAYOUT.channel(name).start
        rot6d, copies = column("root_rot6d"), [column("root_pos") + 2]
        turns = [rot6d, rot6d + 3, column("root_lin_vel"), column("root_ang_vel")]
        for name in ("joint_rot6d", "local_pos", "dof_vel"):
            copies += list(range(LAYOUT.channel(name).slice.start, LAYOUT.channel(name).slice.stop))
        # pose_features' order: the height, the four turned vectors, then the copied channels
        copy_dst = [0] + list(range(1 + 3 * len(turns), POSE_SIZE))
        pairs = [(run.start + k * run.stride, run.first + k, run.point) for run in PAIR_RUNS for k in range(run.count)]
        as_int = lambda values: np.asarray(values, dtype=np.int64)
        width = LOOK_BITS.stop  # a lookahead frame: the values, then the mask bits (the block's first columns)
        return ObservationTables(
            as_int([column("root_pos"), column("root_quat"), POSE_SIZE, width]), as_int(copies), as_int(copy_dst),
            as_int(turns), as_int(range(1, 1 + 3 * len(turns), 3)), as_int([x for x, _, _ in pairs]),
            as_int([LOOK_GIVEN_X.start + k for _, k, _ in pairs]),
            as_int([LOOK_GIVEN_Y.start + k for _, k, _ in pairs]),
            np.asarray([point for _, _, point in pairs], dtype=np.bool_),
        )  # fmt: skip

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The tables in field order, as the kernel takes them."""
        return tuple(getattr(self, f.name) for f in fields(self))


TABLES = ObservationTables.build()
_ARRAYS = TABLES.arrays()


@compiled
def observe_loop(frames, look, rows, t, horizon, scalars, copy_src, copy_dst, turn_src, turn_dst, pair_x,
                 pair_given_x, pair_given_y, pair_point, out):  # fmt: skip
    """out (K, POSE_SIZE + H * width) of envs rows (K,) from their frames (K, F), and every env's look blocks (N, L,
    LOOK_WIDTH) and times t (N,); returns the first of the K whose lookahead runs past L (nothing written for it or
    after it), -1 when none does."""
    root_pos, root_quat, pose_size, width = scalars[0], scalars[1], scalars[2], scalars[3]
    for k in range(frames.shape[0]):
        i = rows[k]
        if t[i] < -1 or t[i] + horizon >= look.shape[1]:
            return k
        qx, qy, qz, qw = (
            frames[k, root_quat],
            frames[k, root_quat + 1],
            frames[k, root_quat + 2],
            frames[k, root_quat + 3],
        )
        # the heading: the yaw of the root's x axis, as rotations.heading_angle computes it
        yaw = np.arctan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))
        c, s = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))  # float32 arithmetic below, as torch's
        f, o = frames[k], out[k]
        for m in range(copy_src.shape[0]):
            o[copy_dst[m]] = f[copy_src[m]]
        for m in range(turn_src.shape[0]):
            x, y, a = f[turn_src[m]], f[turn_src[m] + 1], turn_dst[m]
            o[a], o[a + 1], o[a + 2] = c * x + s * y, c * y - s * x, f[turn_src[m] + 2]
        ox, oy = f[root_pos], f[root_pos + 1]
        for h in range(horizon):
            block, base = look[i, t[i] + 1 + h], pose_size + h * width  # one view a frame: indexing 3D arrays
            o[base : base + width] = block[:width]  # in the loop below ran ~1.4x slower
            for p in range(pair_x.shape[0]):
                a = pair_x[p]
                x, y = block[a], block[a + 1]
                if pair_point[p]:
                    x, y = x - ox, y - oy
                o[base + a] = (c * x + s * y) * block[pair_given_x[p]]
                o[base + a + 1] = (c * y - s * x) * block[pair_given_y[p]]
    return -1


def observe(frames: torch.Tensor, look: torch.Tensor, t: torch.Tensor, horizon: int,
            out: torch.Tensor | None = None, rows: np.ndarray | None = None) -> torch.Tensor:  # fmt: skip
    """Observations (K, O) of envs `rows` (K,) (all N when None): their simulated frames (K, F) float32, and every
    env's look blocks (N, L, LOOK_WIDTH) float32 and times t (N,) (the lookahead is frames t+1..t+H, which the
    directive's padding keeps inside L); written into `out` when given."""
    k, n = frames.shape[0], look.shape[0]
    if rows is None:
        rows, fits = np.arange(k), k == n
    else:
        rows = np.asarray(rows, dtype=np.int64)
        fits = rows.shape == (k,) and (k == 0 or (rows.min() >= 0 and rows.max() < n))
    out = torch.empty(k, POSE_SIZE + lookahead_size(horizon)) if out is None else out
    if not fits or t.shape != (n,) or out.shape != (k, POSE_SIZE + lookahead_size(horizon)):
        which = "" if k == n and np.array_equal(rows, np.arange(k)) else f" of envs {rows.tolist()}"
        raise ValueError(f"observe: frames {tuple(frames.shape)}{which}, look {tuple(look.shape)}, t "
                         f"{tuple(t.shape)} and out {tuple(out.shape)} do not fit {n} envs' look blocks and a "
                         f"lookahead of {horizon}")  # fmt: skip
    observe_of_arrays(frames.contiguous().numpy(), look.numpy(), rows, t.numpy(), horizon, out.numpy())
    return out


def observe_of_arrays(frames: np.ndarray, look: np.ndarray, rows: np.ndarray, t: np.ndarray, horizon: int,
                      out: np.ndarray) -> None:  # fmt: skip
    """observe of numpy arrays, into out, with no checks of their shapes: the env's step passes its own buffers
    (of sizes fixed when it was built) and the frames it just computed. A lookahead past the look blocks is still
    a ValueError."""
    bad = observe_loop(frames, look, rows, t, horizon, *_ARRAYS, out)
    if bad >= 0:
        raise look_past_end_error(int(rows[bad]), t, look)


def look_past_end_error(env: int, t: np.ndarray, look: np.ndarray) -> ValueError:
    """observe_loop's failure: env's lookahead from its time t runs past its look blocks."""
    return ValueError(f"observe: env {env} at t = {int(t[env])} looks past its {look.shape[1]} directive frames")


def _look_tables() -> tuple[np.ndarray, ...]:
    """look_blocks' tables: the runs of consecutive frame columns the look values copy (frame start, look start,
    length); the frame column of each look value; each mask bit's first look value and its count of values; the
    look values of each planar pair's x and y."""
    runs, column = [], 0
    for a, b in LOOK_RUNS:
        runs.append((a, column, b - a))
        column += b - a
    bit_first, bit_width = [], []
    for start, count, width in MASK_BLOCKS:
        bit_first += [start + k * width for k in range(count)]
        bit_width += [width] * count
    as_int = lambda values: np.asarray(values, dtype=np.int64)
    return (as_int(runs), as_int(LOOK_INDEX.tolist()), as_int(bit_first), as_int(bit_width), as_int(PAIR_X.tolist()),
            as_int(PAIR_Y.tolist()))  # fmt: skip


_LOOK_TABLES = _look_tables()


@compiled
def _look_blocks(frames, mask, rows, lo, hi, runs, look_index, bit_first, bit_width, pair_x, pair_y, bits_at,
                 given_x_at, given_y_at, out):  # fmt: skip
    """out[i, lo:hi] (LOOK_WIDTH values a frame) of frames[i, lo:hi] (F a frame) for each env i of rows (K,), under
    masks (K, 1 or hi - lo, F), as observations.look_block. A mask's own columns (bits and which pairs are given)
    and its hidden values are worked out once for all the frames that share it; each frame's values are then copied
    as runs and the hidden ones zeroed."""
    shared, size = mask.shape[1] == 1, look_index.shape[0]
    given, hidden = np.empty(size, dtype=np.bool_), np.empty(size, dtype=np.int64)
    hidden_count = 0
    for k in range(rows.shape[0]):
        i = rows[k]
        for w in range(lo, hi):
            o, f = out[i, w], frames[i, w]
            if w == lo or not shared:
                m, hidden_count = mask[k, w - lo], 0
                for c in range(size):
                    given[c] = m[look_index[c]]
                    if not given[c]:
                        hidden[hidden_count] = c
                        hidden_count += 1
                for b in range(bit_first.shape[0]):
                    bit = False
                    for v in range(bit_first[b], bit_first[b] + bit_width[b]):
                        bit = bit or given[v]
                    o[bits_at + b] = bit
                for q in range(pair_x.shape[0]):
                    o[given_x_at + q], o[given_y_at + q] = given[pair_x[q]], given[pair_y[q]]
            else:
                o[bits_at:] = out[i, lo, bits_at:]
            for r in range(runs.shape[0]):
                a, b, n = runs[r, 0], runs[r, 1], runs[r, 2]
                o[b : b + n] = f[a : a + n]
            for h in range(hidden_count):
                o[hidden[h]] = 0.0


def _run_look_blocks(frames: np.ndarray, mask: np.ndarray, rows: np.ndarray, lo: int, hi: int,
                     out: np.ndarray) -> None:  # fmt: skip
    _look_blocks(frames, mask, rows, lo, hi, *_LOOK_TABLES, LOOK_BITS.start, LOOK_GIVEN_X.start, LOOK_GIVEN_Y.start,
                 out)  # fmt: skip


def look_blocks(frames: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """observations.look_block of directive frames (K, W, F) float32 and masks (K, 1, F) (one for all the frames) or
    (K, W, F), bool: the look blocks (K, W, LOOK_WIDTH)."""
    k, w, f = frames.shape if frames.ndim == 3 else (None,) * 3
    if f != LAYOUT.size or mask.ndim != 3 or mask.shape[0] != k or mask.shape[1] not in (1, w) or mask.shape[2] != f:
        raise ValueError(f"look_blocks: frames {tuple(frames.shape)} and mask {tuple(mask.shape)} must be (K, W, "
                         f"{LAYOUT.size}) and (K, 1 or W, {LAYOUT.size})")  # fmt: skip
    out = torch.empty(k, w, LOOK_WIDTH)
    _run_look_blocks(frames.contiguous().numpy(), mask.contiguous().numpy(), np.arange(k), 0, w, out.numpy())
    return out


def write_look_blocks(directive: np.ndarray, mask: np.ndarray, rows: np.ndarray, lo: int, hi: int,
                      look: np.ndarray) -> None:  # fmt: skip
    """look_blocks of frames lo..hi-1 of the directives (N, L, F) float32 in rows (K,), under masks (K, 1 or hi - lo,
    F) bool, written into look (N, L, LOOK_WIDTH) float32 at the same rows and frames: an env's top-ups and episode
    starts, with no copies in between."""
    n, length = directive.shape[:2]
    rows = np.asarray(rows, dtype=np.int64)
    fits = directive.shape[2] == LAYOUT.size and look.shape == (n, length, LOOK_WIDTH) and 0 <= lo <= hi <= length
    fits = fits and mask.shape in ((len(rows), 1, LAYOUT.size), (len(rows), hi - lo, LAYOUT.size))
    if not fits or (len(rows) and (rows.min() < 0 or rows.max() >= n)):
        raise ValueError(f"write_look_blocks: directive {directive.shape}, mask {mask.shape}, look {look.shape} do "
                         f"not fit frames {lo}..{hi - 1} of envs {rows.tolist()}")  # fmt: skip
    _run_look_blocks(directive, mask, rows, lo, hi, look)
