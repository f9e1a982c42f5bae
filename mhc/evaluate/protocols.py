"""The paper's four evaluation protocols as lists of named, fixed episode batches (deterministic from a seed).

  imitation  each clip from its first frame, full directive.
  catchup    each clip, but the humanoid starts out of sync: from a random frame of another clip (or a fallen
             pose from the bank), turned to a random heading at the clip's start. The first CATCHUP_SKIP frames
             (2 s) are the transition and are left out of the metrics; success allows 25 % failed frames.
  combine    random (lower, upper) clip pairs: the root and legs of one clip with the upper body of another.
  complete   each clip under the channel masks full, proprio, proprio_fk and keypoints, and under keypoints
             with 25, 50 and 75 % of the bodies hidden (the same bodies for every clip of a setting, seeded).

Episodes are cut to at most `max_frames` frames; looping clips are extended to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from mhc.augment import combine, loop_to_length, yaw_frames
from mhc.dataset import Dataset
from mhc.episodes import EpisodeBatch
from mhc.layout import LAYOUT
from mhc.masks import hide_bodies, preset_mask, sample_hidden_bodies

PROTOCOLS = ("imitation", "catchup", "combine", "complete")
CHANNEL_MASKS = ("full", "proprio", "proprio_fk", "keypoints")
JOINT_PERCENTS = (0, 25, 50, 75)
CATCHUP_SKIP = 60  # frames (2 s at 30 Hz)
CATCHUP_FAILED = 0.25
_ROOT_XY = LAYOUT.indices("root_pos", components=[0, 1])


@dataclass
class Case:
    """One episode to evaluate: protocol, setting (mask or pair), clip name, and the episode itself."""

    protocol: str
    setting: str
    clip: str
    episode: EpisodeBatch
    skip: int = 0


def _frames(motion, max_frames: int) -> torch.Tensor:
    if motion.loop and motion.num_frames < max_frames:
        motion = loop_to_length(motion, max_frames)
    return motion.frames[:max_frames]


def _episode(frames: torch.Tensor, mask: torch.Tensor, init: torch.Tensor | None = None, fallen: bool = False):
    init = frames[:1] if init is None else init[None]
    return EpisodeBatch(init.clone(), frames[None].clone(), mask[None].clone(), torch.tensor([-1]),
                        torch.tensor([fallen]))  # fmt: skip


def imitation(dataset: Dataset, max_frames: int, **_) -> list[Case]:
    full = preset_mask("full")
    return [Case("imitation", "full", m.name, _episode(_frames(m, max_frames), full)) for m in dataset.motions]


def complete(dataset: Dataset, max_frames: int, seed: int = 0, **_) -> list[Case]:
    cases = [Case("complete", name, m.name, _episode(_frames(m, max_frames), preset_mask(name)))
             for name in CHANNEL_MASKS for m in dataset.motions]  # fmt: skip
    generator = torch.Generator().manual_seed(seed)
    for percent in JOINT_PERCENTS[1:]:
        hidden = sample_hidden_bodies(1, torch.tensor([float(percent)]), generator)[0]
        mask = hide_bodies(preset_mask("keypoints"), hidden)
        cases += [Case("complete", f"keypoints_{percent}%", m.name, _episode(_frames(m, max_frames), mask))
                  for m in dataset.motions]  # fmt: skip
    return cases


def combine_pairs(dataset: Dataset, max_frames: int, seed: int = 0, pairs: int = 8, **_) -> list[Case]:
    rng = np.random.default_rng(seed)
    names = dataset.names()
    all_pairs = [(a, b) for a in range(len(names)) for b in range(len(names)) if a != b]
    chosen = rng.choice(len(all_pairs), size=min(pairs, len(all_pairs)), replace=False) if all_pairs else []
    cases = []
    for k in sorted(int(c) for c in chosen):
        lower, upper = (dataset.motions[i] for i in all_pairs[k])
        motion = combine(lower, upper)
        cases.append(Case("combine", f"{lower.name}+{upper.name}", motion.name,
                          _episode(_frames(motion, max_frames), preset_mask("full"))))  # fmt: skip
    return cases


def catchup(dataset: Dataset, max_frames: int, seed: int = 0, fallen: torch.Tensor | None = None, **_) -> list[Case]:
    rng = np.random.default_rng(seed)
    cases = []
    for i, m in enumerate(dataset.motions):
        frames = _frames(m, max_frames)
        if frames.shape[0] <= CATCHUP_SKIP + 10:
            continue
        use_fallen = fallen is not None and rng.random() < 0.5
        if use_fallen:
            init = fallen[int(rng.integers(fallen.shape[0]))]
        else:
            others = [j for j in range(len(dataset.motions)) if j != i] or [i]
            other = dataset.motions[others[int(rng.integers(len(others)))]]
            init = other.frames[int(rng.integers(other.num_frames))]
        angle = torch.tensor([rng.uniform(0, 2 * math.pi)], dtype=torch.float32)
        init = yaw_frames(init[None], angle, init[None, _ROOT_XY], frames[:1, _ROOT_XY])[0]
        setting = "fallen" if use_fallen else "out_of_sync"
        cases.append(Case("catchup", setting, m.name, _episode(frames, preset_mask("full"), init, use_fallen),
                          skip=CATCHUP_SKIP))  # fmt: skip
    return cases


BUILDERS = {"imitation": imitation, "catchup": catchup, "combine": combine_pairs, "complete": complete}


def build_cases(protocols: list[str], dataset: Dataset, max_frames: int = 300, seed: int = 0, fallen=None) -> list[Case]:
    unknown = [p for p in protocols if p not in BUILDERS]
    if unknown:
        raise ValueError(f"unknown protocol(s) {unknown}; valid: {', '.join(PROTOCOLS)}")
    return [c for p in protocols for c in BUILDERS[p](dataset, max_frames, seed=seed, fallen=fallen)]
