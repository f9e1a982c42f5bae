"""Masks over the frame layout: named channel presets, joint-level masking, and the paper's training sampler.

A mask is a bool tensor (..., F) in `LAYOUT`; True = the directive gives that value. Presets combine with "+"
("upper_body+root"). Joint-level masks hide bodies in the position channels (local_pos, global_pos) only; the
root channel is never joint-masked.
"""

from __future__ import annotations

from functools import cache

import torch

from mhc.humanoid import spec
from mhc.layout import LAYOUT

ROOT_CHANNELS = ("root_pos", "root_quat", "root_rot6d", "root_lin_vel", "root_ang_vel", "root_heading")
POSITION_CHANNELS = ("local_pos", "global_pos")
UPPER_BODIES = ("torso", "head", "right_upper_arm", "right_lower_arm", "right_hand",
                "left_upper_arm", "left_lower_arm", "left_hand")  # fmt: skip
VR_BODIES = ("head", "right_hand", "left_hand")
KEY_BODIES = ("head", "right_hand", "left_hand", "right_foot", "left_foot")


def _select(*parts: tuple) -> tuple[int, ...]:
    """Flat indices for (channel,), (channel, bodies) or (channel, None, components) parts."""
    out: list[int] = []
    for part in parts:
        name, bodies, components = (tuple(part) + (None, None))[:3]
        out += LAYOUT.indices(name, bodies=bodies, components=components)
    return tuple(out)


# Each preset: what the directive of that modality gives, as flat indices.
PRESETS: dict[str, tuple[int, ...]] = {
    "full": _select(*((c,) for c in ROOT_CHANNELS), ("joint_rot6d",), ("local_pos",)),
    "proprio": _select(*((c,) for c in ROOT_CHANNELS), ("joint_rot6d",)),
    "proprio_fk": _select(*((c,) for c in ROOT_CHANNELS), ("local_pos",)),
    "keypoints": _select(("global_pos",)),
    # joystick: planar root velocity, heading and root height
    "root": _select(("root_lin_vel", None, [0, 1]), ("root_heading",), ("root_pos", None, [2])),
    "vr": _select(("global_pos", VR_BODIES), ("global_rot6d", VR_BODIES)),
    "keybodies": _select(("global_pos", KEY_BODIES)),
    "upper_body": _select(("joint_rot6d", UPPER_BODIES), ("local_pos", UPPER_BODIES)),
}


def preset_mask(name: str) -> torch.Tensor:
    """The (F,) mask of a preset or a "+"-joined union of presets; the error lists the presets."""
    mask = torch.zeros(LAYOUT.size, dtype=torch.bool)
    for part in name.split("+"):
        if part not in PRESETS:
            raise ValueError(f"unknown mask preset {part!r}; presets: {', '.join(PRESETS)} (join with '+')")
        mask[list(PRESETS[part])] = True
    return mask


@cache
def _body_position_indices() -> torch.Tensor:
    """(J, 6): for each body, its flat indices in local_pos and global_pos."""
    rows = [LAYOUT.indices("local_pos", [b]) + LAYOUT.indices("global_pos", [b]) for b in spec.BODY_NAMES]
    return torch.tensor(rows)


def hide_bodies(mask: torch.Tensor, hidden: torch.Tensor) -> torch.Tensor:
    """Mask (..., F) with the position entries of hidden bodies (..., J) bool turned off."""
    index = _body_position_indices()
    off = torch.zeros_like(mask)
    off[..., index.flatten()] = hidden[..., :, None].expand(*hidden.shape, index.shape[1]).flatten(-2)
    return mask & ~off


def hide_named_bodies(mask: torch.Tensor, bodies: list[str] | tuple[str, ...]) -> torch.Tensor:
    """Mask (..., F) without the position entries of the named bodies."""
    hidden = torch.zeros(spec.NUM_BODIES, dtype=torch.bool)
    hidden[[spec.body_index(b) for b in bodies]] = True
    return hide_bodies(mask, hidden.expand(*mask.shape[:-1], -1))


def sample_hidden_bodies(n: int, percent: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """(n, J) bool: for each row, round(percent/100 · J) bodies picked uniformly at random are hidden."""
    count = torch.round(percent / 100.0 * spec.NUM_BODIES).long()
    rank = torch.rand(n, spec.NUM_BODIES, generator=generator).argsort(dim=1).argsort(dim=1)
    return rank < count[:, None]


class MaskSampler:
    """The paper's per-episode masks: a channel preset by weight, then with probability p_joint a joint-level mask
    hiding a uniform percentage in [0, 100] of the bodies in the position channels.

    pool: preset name → weight (names may be "+"-joined).
    """

    def __init__(self, pool: dict[str, float] | None = None, p_joint: float = 0.5):
        pool = pool or {name: 1.0 for name in PRESETS}
        if not pool or any(w < 0 for w in pool.values()) or sum(pool.values()) <= 0:
            raise ValueError(f"mask pool needs non-negative weights with a positive sum, got {pool}")
        if not 0.0 <= p_joint <= 1.0:
            raise ValueError(f"p_joint must be in [0, 1], got {p_joint}")
        self.names = list(pool)
        self.table = torch.stack([preset_mask(n) for n in self.names])  # (K, F)
        self.weights = torch.tensor([float(pool[n]) for n in self.names])
        self.p_joint = p_joint

    def sample(self, n: int, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(n, F) masks and the (n,) preset indices into `self.names`."""
        preset = torch.multinomial(self.weights, n, replacement=True, generator=generator)
        masks = self.table[preset]
        joint = torch.rand(n, generator=generator) < self.p_joint
        percent = torch.rand(n, generator=generator) * 100.0
        hidden = sample_hidden_bodies(n, percent, generator) & joint[:, None]
        return hide_bodies(masks, hidden), preset
