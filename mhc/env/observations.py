"""Observations: the humanoid's current pose, heading-local, and the directive's next H frames in that frame.

pose (N, POSE_SIZE): root height, root 6D rotation, root linear and angular velocity (all in the heading frame),
joint 6D rotations, local body positions (the layout's local_pos is already heading-local), DoF velocities.

lookahead (N, H · (LOOK_SIZE + MASK_BITS)): for each of the H frames the directive channels below, moved into the
current humanoid's heading frame (positions relative to its root in the plane, heights kept), masked entries
zeroed, followed by the frame's mask bits (1 = given): one per root value, and one per body of each per-body
channel (a body's 6D rotation or position is given or hidden as a whole by every preset, joint mask and converter;
a partly given body counts as given, its hidden values zero). Per-value bits (197 a frame) made the observation
4,116 values instead of 2,766, and the controller's and critic's first layers, the learner's largest, grow with
it. Masks may change per frame (video occlusion), so each frame carries its own.

look blocks (..., LOOK_WIDTH): what the lookahead needs of one directive frame, computed once when an episode
starts (look_block): the LOOK_INDEX values with masked ones zeroed, the mask bits, and whether each planar pair's
x and y is given. A step then gathers H whole rows per env and only turns the planar pairs (turn_look).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mhc.augment import planar_pairs
from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.rotations import heading_angle

LOOK_CHANNELS = ("root_pos", "root_rot6d", "root_lin_vel", "root_ang_vel", "root_heading",
                 "joint_rot6d", "local_pos", "global_pos")  # fmt: skip
LOOK_INDEX = torch.tensor([i for name in LOOK_CHANNELS for i in LAYOUT.indices(name)])
LOOK_SIZE = len(LOOK_INDEX)


def _runs(index: list[int]) -> tuple[tuple[int, int], ...]:
    """(start, stop) of each run of consecutive columns in an index."""
    starts = [k for k in range(len(index)) if k == 0 or index[k] != index[k - 1] + 1]
    return tuple((index[a], index[b - 1] + 1) for a, b in zip(starts, [*starts[1:], len(index)], strict=True))


LOOK_RUNS = _runs(LOOK_INDEX.tolist())  # 3 runs: slicing them is ~8x faster than index_select on the last dim


def pick_look(frames: torch.Tensor) -> torch.Tensor:
    """The lookahead's channels (..., LOOK_SIZE) of frames (..., F), in LOOK_INDEX order."""
    return torch.cat([frames[..., a:b] for a, b in LOOK_RUNS], dim=-1)


def _mask_blocks() -> tuple[tuple[int, int, int], ...]:
    """(start, count, width) runs of LOOK_INDEX whose mask collapses to `count` bits of `width` values each:
    width 1 for the root channels' values, the per-body width for per-body channels."""
    blocks, start = [], 0
    for name in LOOK_CHANNELS:
        shape = LAYOUT.channel(name).shape
        count, width = (shape[0], shape[1]) if len(shape) == 2 else (int(np.prod(shape)), 1)
        blocks.append((start, count, width))
        start += count * width
    return tuple(blocks)


MASK_BLOCKS = _mask_blocks()
MASK_BITS = sum(count for _, count, _ in MASK_BLOCKS)
POSE_SIZE = 1 + 6 + 3 + 3 + LAYOUT.channel("joint_rot6d").size + LAYOUT.channel("local_pos").size + 28


def pose_feature_indices(bodies: tuple[str, ...], root: bool) -> list[int]:
    """Indices into pose_features of the root block (height, rotation, velocities; when `root`) and of the
    named bodies' joint rotation, local position and joint DoF velocities."""
    j = spec.NUM_BODIES
    rot, pos, dof = 13, 13 + 6 * j, 13 + 9 * j  # block starts, in the order pose_features writes them
    out = list(range(13)) if root else []
    starts = np.cumsum([0] + [joint.num_dofs for joint in spec.actuated_joints()])
    dof_start = {joint.body: int(s) for joint, s in zip(spec.actuated_joints(), starts, strict=False)}
    for body in bodies:
        b = spec.body_index(body)
        out += list(range(rot + 6 * b, rot + 6 * b + 6)) + list(range(pos + 3 * b, pos + 3 * b + 3))
        if body in dof_start:
            out += list(range(dof + dof_start[body], dof + dof_start[body] + spec.joint_of_body(body).num_dofs))
    return sorted(out)


def lookahead_size(horizon: int) -> int:
    """Length of the lookahead part for H = horizon frames."""
    return horizon * (LOOK_SIZE + MASK_BITS)


def mask_bits(given: torch.Tensor) -> torch.Tensor:
    """Mask bits (..., MASK_BITS) of a LOOK_INDEX mask (..., LOOK_SIZE): a bit is set when any of its values is."""
    lead = given.shape[:-1]
    return torch.cat([given[..., s : s + c * w].reshape(*lead, c, w).any(-1) for s, c, w in MASK_BLOCKS], dim=-1)


def _rotate_xy(v: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate the x, y of vectors (..., 3) by the angle whose cos, sin broadcast against v[..., 0]."""
    x, y = v[..., 0], v[..., 1]
    return torch.stack((cos * x - sin * y, sin * x + cos * y, v[..., 2]), dim=-1)


class HeadingFrame:
    """The heading (yaw) frame of the current root: turn by -yaw about +z, centred on the root's ground point."""

    def __init__(self, frames: torch.Tensor):
        yaw = heading_angle(LAYOUT.view(frames, "root_quat"))
        self.cos, self.sin = torch.cos(-yaw), torch.sin(-yaw)
        self.origin = LAYOUT.view(frames, "root_pos").clone()
        self.origin[..., 2] = 0.0

    def vectors(self, v: torch.Tensor) -> torch.Tensor:
        """Directions (N, ..., 3) expressed in the frame."""
        shape = (-1,) + (1,) * (v.ndim - 2)
        return _rotate_xy(v, self.cos.view(shape), self.sin.view(shape))

    def points(self, v: torch.Tensor) -> torch.Tensor:
        """Points (N, ..., 3) expressed in the frame."""
        shape = (-1,) + (1,) * (v.ndim - 2) + (3,)
        return self.vectors(v - self.origin.view(shape))

    def rot6d(self, r: torch.Tensor) -> torch.Tensor:
        """6D rotations (N, ..., 6) expressed in the frame (both columns turned)."""
        return torch.cat((self.vectors(r[..., :3]), self.vectors(r[..., 3:])), dim=-1)


def pose_features(frames: torch.Tensor) -> torch.Tensor:
    """Current-pose observation (N, POSE_SIZE) from simulated frames (N, F)."""
    frame = HeadingFrame(frames)
    v = lambda name: LAYOUT.view(frames, name)
    n = frames.shape[0]
    return torch.cat((
        v("root_pos")[:, 2:3],
        frame.rot6d(v("root_rot6d")),
        frame.vectors(v("root_lin_vel")),
        frame.vectors(v("root_ang_vel")),
        v("joint_rot6d").reshape(n, -1),
        v("local_pos").reshape(n, -1),
        v("dof_vel"),
    ), dim=-1)  # fmt: skip


def _look_pairs() -> tuple[torch.Tensor, torch.Tensor, set[int]]:
    """Columns of LOOK_INDEX that hold the (x, y) parts of world-frame vectors (the augmentation's planar pairs
    restricted to the lookahead's channels), in column order, and the x columns of those that are points."""
    x_idx, y_idx, num_points = planar_pairs()
    column = {int(c): k for k, c in enumerate(LOOK_INDEX)}
    kept = sorted((column[int(x_idx[k])], column[int(y_idx[k])], k < num_points) for k in range(len(x_idx))
                  if int(x_idx[k]) in column)  # fmt: skip
    return torch.tensor([x for x, _, _ in kept]), torch.tensor([y for _, y, _ in kept]), {x for x, _, p in kept if p}


PAIR_X, PAIR_Y, _POINT_X = _look_pairs()


@dataclass(frozen=True)
class PairRun:
    """`count` planar pairs of the lookahead's values, x at columns start + k · stride and y right after it; points
    (positions, taken relative to the root's ground point) or directions. `first`: the run's first pair in
    PAIR_X order."""

    start: int
    count: int
    stride: int
    point: bool
    first: int

    @property
    def stop(self) -> int:
        return self.start + self.count * self.stride


def _pair_runs() -> tuple[PairRun, ...]:
    """PAIR_X as runs of evenly spaced pairs (3 here: the root position, the root's four direction vectors and its
    heading, the bodies' global positions), so turning them reads strided slices: as gathered columns the
    compiled post-physics kernel took ~0.4 ms more a step at N = 64, H = 10."""
    runs: list[PairRun] = []
    for k, (x, y) in enumerate(zip(PAIR_X.tolist(), PAIR_Y.tolist(), strict=True)):
        if y != x + 1:
            raise ValueError(f"planar pair at look columns {x}, {y}: y must follow x")
        point, last = x in _POINT_X, runs[-1] if runs else None
        stride = x - last.start if last and last.count == 1 else last.stride if last else 2
        if last and last.point == point and stride >= 2 and x == last.start + last.count * stride:
            runs[-1] = PairRun(last.start, last.count + 1, stride, point, last.first)
        else:
            runs.append(PairRun(x, 1, 2, point, k))
    return tuple(runs)


PAIR_RUNS = _pair_runs()
# one look block frame: the lookahead's values, its mask bits, then whether each pair's x (all pairs), y is given
LOOK_VALUES = slice(0, LOOK_SIZE)
LOOK_BITS = slice(LOOK_SIZE, LOOK_SIZE + MASK_BITS)
LOOK_GIVEN_X = slice(LOOK_BITS.stop, LOOK_BITS.stop + len(PAIR_X))
LOOK_GIVEN_Y = slice(LOOK_GIVEN_X.stop, LOOK_GIVEN_X.stop + len(PAIR_Y))
LOOK_WIDTH = LOOK_GIVEN_Y.stop


def look_block(frames: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Directive frames (..., F) with masks that broadcast against them (a shared mask (K, 1, F) as well as
    per-frame ones) as look blocks (..., LOOK_WIDTH): the lookahead's values (masked ones zeroed), then the mask
    bits, then whether each planar pair's x and y is given. The env builds one per directive frame when an episode
    starts, so a step only gathers its H frames (rows of one tensor) and turns them: gathering the channels and
    masks of H full frames every step was ~1.9 ms at N = 64, H = 10."""
    given = pick_look(mask)
    lead = torch.broadcast_shapes(frames.shape[:-1], given.shape[:-1])
    out = torch.empty(*lead, LOOK_WIDTH, dtype=frames.dtype)
    torch.where(given, pick_look(frames), torch.zeros((), dtype=frames.dtype), out=out[..., LOOK_VALUES])
    out[..., LOOK_BITS] = mask_bits(given)  # a shared mask's bits are computed once, then broadcast
    out[..., LOOK_GIVEN_X] = given[..., PAIR_X]
    out[..., LOOK_GIVEN_Y] = given[..., PAIR_Y]
    return out


def turn_look(current: torch.Tensor, blocks: torch.Tensor) -> torch.Tensor:
    """Lookahead observation (N, H · (LOOK_SIZE + MASK_BITS)) of look blocks (N, H, LOOK_WIDTH), moved into the
    heading frame of the current simulated frames (N, F): each planar pair turned by -yaw, points relative to the
    root's ground point; a pair's value stays zero where it is not given."""
    n = blocks.shape[0]
    yaw = heading_angle(LAYOUT.view(current, "root_quat"))
    cos, sin = torch.cos(yaw).view(n, 1, 1), torch.sin(yaw).view(n, 1, 1)
    origin = LAYOUT.view(current, "root_pos")[:, None, :2]
    values, pieces, column = blocks[..., LOOK_VALUES], [], 0
    for run in PAIR_RUNS:
        pieces.append(values[..., column : run.start])
        pairs = values[..., run.start : run.stop].unflatten(-1, (run.count, run.stride))
        x, y = pairs[..., 0], pairs[..., 1]
        if run.point:
            x, y = x - origin[..., :1], y - origin[..., 1:]
        given = slice(run.first, run.first + run.count)
        turned_x = (cos * x + sin * y) * blocks[..., LOOK_GIVEN_X][..., given]
        turned_y = (cos * y - sin * x) * blocks[..., LOOK_GIVEN_Y][..., given]
        pieces.append(torch.cat((turned_x[..., None], turned_y[..., None], pairs[..., 2:]), -1).flatten(-2))
        column = run.stop
    pieces += [values[..., column:], blocks[..., LOOK_BITS]]
    return torch.cat(pieces, dim=-1).reshape(n, -1)


def observation_of(frames: torch.Tensor, window: torch.Tensor) -> torch.Tensor:
    """Observations (K, POSE_SIZE + lookahead) of simulated frames (K, F) and the look blocks (K, H, LOOK_WIDTH)
    of the directive frames after them: the pose, then the lookahead."""
    return torch.cat((pose_features(frames), turn_look(frames, window)), dim=-1)


def lookahead_features(current: torch.Tensor, window: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Lookahead observation (N, H · (LOOK_SIZE + MASK_BITS)) of directive frames window (N, H, F) with masks
    (N, H, F), relative to the current simulated frames (N, F). Masked values are never read."""
    return turn_look(current, look_block(window, mask))
