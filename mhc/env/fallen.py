"""The fallen-pose bank, made with physics: limp humanoids dropped from random dataset poses come to rest.

Each drop: a random frame of a random clip, turned by a random yaw, lifted DROP_HEIGHT, given a random root
velocity (RANDOM_LIN_VEL m/s, RANDOM_ANG_VEL rad/s per axis) and no torques, then left for `settle_seconds`.
Kept: states at rest (root speed < REST_LIN, no body moved more than REST_MOVE over the last REST_WINDOW
control steps; limp light links jitter at ~1.4 rad/s on contact, so DoF speeds are no rest test), lying (root
below LYING_ROOT) and not in the ground (lowest geometry above -PENETRATION). The episode sampler reads the bank
for its fallen starts.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from mhc.augment import yaw_frames
from mhc.dataset import Dataset
from mhc.env.termination import LYING_ROOT
from mhc.layout import LAYOUT
from mhc.motion import lowest_frame_height
from mhc.sim.pool import PhysicsPool
from mhc.sim.world import PhysicsConfig, frames_from_state, state_from_frames

DROP_HEIGHT = 0.3  # m
RANDOM_LIN_VEL = 1.0  # m/s
RANDOM_ANG_VEL = 2.0  # rad/s
REST_LIN = 0.05  # m/s
REST_MOVE = 0.02  # m
REST_WINDOW = 15  # control steps
PENETRATION = 0.01  # m


def _drops(dataset: Dataset, n: int, rng: np.random.Generator) -> torch.Tensor:
    names = dataset.names()
    rows = []
    for _ in range(n):
        motion = dataset.get(names[int(rng.integers(len(names)))])
        rows.append(motion.frames[int(rng.integers(motion.num_frames))])
    frames = torch.stack(rows)
    xy = LAYOUT.view(frames, "root_pos")[:, :2].clone()
    frames = yaw_frames(frames, torch.from_numpy(rng.uniform(0, 2 * math.pi, n)).float(), xy, torch.zeros(n, 2))
    LAYOUT.view(frames, "root_pos")[:, 2] += DROP_HEIGHT
    LAYOUT.view(frames, "root_lin_vel")[:] += torch.from_numpy(rng.normal(0, RANDOM_LIN_VEL, (n, 3))).float()
    LAYOUT.view(frames, "root_ang_vel")[:] += torch.from_numpy(rng.normal(0, RANDOM_ANG_VEL, (n, 3))).float()
    return frames


def resting_mask(frames: torch.Tensor, earlier: torch.Tensor) -> torch.Tensor:
    """(K,) bool: which states are at rest (against the same envs' frames REST_WINDOW steps earlier), lying and
    not in the ground."""
    moved = (LAYOUT.view(frames, "global_pos") - LAYOUT.view(earlier, "global_pos")).norm(dim=-1).amax(-1)
    still = (LAYOUT.view(frames, "root_lin_vel").norm(dim=-1) < REST_LIN) & (moved < REST_MOVE)
    lying = LAYOUT.view(frames, "root_pos")[:, 2] < LYING_ROOT
    above = lowest_frame_height(frames) > -PENETRATION
    return still & lying & above & torch.isfinite(frames).all(-1)


def build_fallen_bank(dataset: Dataset, count: int, seed: int = 0, settle_seconds: float = 4.0, batch: int = 32,
                      config: PhysicsConfig = PhysicsConfig(), progress=None) -> tuple[torch.Tensor, int]:  # fmt: skip
    """(count, F) resting fallen states, and how many drops it took. Raises when under 1 in 20 drops rests."""
    rng = np.random.default_rng(seed)
    kept, found, drops = [], 0, 0
    steps = int(settle_seconds * config.control_hz)
    with PhysicsPool(batch, 1, config) as pool:
        while found < count:
            if drops > 20 * count:
                raise ValueError(f"only {found} of {drops} drops came to rest; check the physics")
            start = _drops(dataset, batch, rng)
            pool.reset(np.arange(batch), state_from_frames(start))
            for k in range(steps):
                pool.step(None)
                if k == steps - 1 - REST_WINDOW:
                    earlier = frames_from_state(pool.state)
            frames = frames_from_state(pool.state)
            good = frames[resting_mask(frames, earlier)]
            kept.append(good)
            found += len(good)
            drops += batch
            if progress is not None:
                progress.update(len(good))
    return torch.cat(kept)[:count], drops
