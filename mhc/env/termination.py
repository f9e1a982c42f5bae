"""When an episode ends: falls, blow-ups and the end of the directive, batched.

A fall is either
- a body other than the feet touching the ground while the directive does not put that body near the ground
  (its given global height is below NEAR_GROUND, or the directive's root is lying: below LYING_ROOT), or
- the root more than ROOT_DROP below the directive's root height (when the directive gives the height).
A getup clip's lying start is therefore not a fall: its directive has the root on the ground.
A blow-up is a non-finite state or a speed past what a human body reaches (MAX_DOF_SPEED, MAX_ROOT_SPEED).
"""

from __future__ import annotations

import torch

from mhc.humanoid import spec
from mhc.layout import LAYOUT

NEAR_GROUND = 0.3  # m: a directive body this low may touch the ground
LYING_ROOT = 0.5  # m: a directive root this low is lying or sitting; any contact is allowed
ROOT_DROP = 0.5  # m
MAX_DOF_SPEED = 90.0  # rad/s: PyBullet clamps joint speeds at 100, which only a diverged step reaches (random
# actions peak at 50-60)
MAX_ROOT_SPEED = 20.0  # m/s
FEET = torch.tensor([spec.body_index("right_foot"), spec.body_index("left_foot")])


def detect_fall(sim: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, contacts: torch.Tensor) -> torch.Tensor:
    """(N,) bool falls from simulated frames (N, F), directive frames (N, F), masks (N, F) and ground
    contacts (N, J) bool."""
    height_given = LAYOUT.view(mask, "root_pos")[:, 2]
    target_height = torch.where(
        height_given, LAYOUT.view(target, "root_pos")[:, 2], torch.full_like(height_given, 1.0, dtype=sim.dtype)
    )
    lying = height_given & (target_height < LYING_ROOT)
    body_given = LAYOUT.view(mask, "global_pos")[..., 2]
    body_low = body_given & (
        torch.where(body_given, LAYOUT.view(target, "global_pos")[..., 2], torch.ones(())) < NEAR_GROUND
    )
    touching = contacts.clone()
    touching[:, FEET] = False
    bad_contact = (touching & ~body_low).any(-1) & ~lying
    dropped = height_given & (LAYOUT.view(sim, "root_pos")[:, 2] < target_height - ROOT_DROP)
    return bad_contact | dropped


def detect_blowup(sim: torch.Tensor) -> torch.Tensor:
    """(N,) bool: non-finite frames or speeds no human body reaches."""
    finite = torch.isfinite(sim).all(-1)
    dof_fast = LAYOUT.view(sim, "dof_vel").abs().amax(-1) > MAX_DOF_SPEED
    root_fast = LAYOUT.view(sim, "root_lin_vel").norm(dim=-1) > MAX_ROOT_SPEED
    return ~finite | dof_fast | root_fast
