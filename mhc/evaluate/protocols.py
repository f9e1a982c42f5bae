"""The paper's four evaluation protocols as lists of named, fixed episode batches (deterministic from a seed).

  imitation  each clip from its first frame, full directive.
  catchup    the directive joins two random subsequences; the humanoid starts out of sync, from a random frame
             (or a fallen pose from the bank) under a random heading. The first CATCHUP_SKIP frames (2 s) and
             1 s after the switch are transitions, left out of the metrics; success allows 25 % failed frames.
  combine    random (lower, upper) clip pairs: the root and legs of one clip with the upper body of another.
  complete   each clip under the channel masks full, proprio, proprio_fk and keypoints, and under keypoints
             with 25, 50 and 75 % of the bodies hidden (the same bodies for every clip of a setting, seeded).

Episodes are cut to at most `max_frames` frames; looping clips are extended to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from mhc.augment import combine, loop_to_length, mplus_from_dataset
from mhc.dataset import Dataset
from mhc.episodes import EpisodeBatch, EpisodeSampler
from mhc.masks import MaskSampler, hide_bodies, preset_mask, sample_hidden_bodies

PROTOCOLS = ("imitation", "catchup", "combine", "complete")
CHANNEL_MASKS = ("full", "proprio", "proprio_fk", "keypoints")
JOINT_PERCENTS = (0, 25, 50, 75)
CATCHUP_SKIP = 60  # frames (2 s at 30 Hz)
CATCHUP_FAILED = 0.25


@dataclass
class Case:
    """One episode to evaluate: protocol, setting (mask or pair), clip name, and the episode itself."""

    protocol: str
    setting: str
    clip: str
    episode: EpisodeBatch
    skip: list = field(default_factory=list)  # frame spans left out of the metrics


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


def catchup(dataset: Dataset, max_frames: int, seed: int = 0, fallen: torch.Tensor | None = None,
            episodes: int | None = None, **_) -> list[Case]:  # fmt: skip
    """Training-style catch-up episodes from a seeded sampler: the directive joins two random pieces of the
    clips (each turned to a random heading, the second starting where the first ends), and the humanoid starts
    from a random frame of any clip, or (half the time, when a bank is given) a fallen pose, at the directive's
    start under a random heading. The first CATCHUP_SKIP frames and CATCHUP_SKIP / 2 after the switch are left
    out of the metrics."""
    half = max_frames // 2
    if half < CATCHUP_SKIP:
        raise ValueError(f"catchup needs --max-frames of at least {2 * CATCHUP_SKIP}, got {max_frames}")
    sampler = EpisodeSampler(mplus_from_dataset(dataset, pairs=0), 2 * half, (half, half),
                             0.5 if fallen is not None else 0.0, fallen, MaskSampler({"full": 1.0}, p_joint=0.0),
                             seed=seed)  # fmt: skip
    count = episodes or len(dataset.motions)
    batch = sampler.sample(count)
    skip = [slice(0, CATCHUP_SKIP), slice(half, half + CATCHUP_SKIP // 2)]
    cases = []
    for i in range(count):
        one = EpisodeBatch(batch.init[i : i + 1], batch.directive[i : i + 1], batch.mask[i : i + 1],
                           batch.preset[i : i + 1], batch.fallen[i : i + 1])  # fmt: skip
        setting = "fallen" if bool(batch.fallen[i]) else "out_of_sync"
        cases.append(Case("catchup", setting, f"catchup_{i}", one, skip=skip))
    return cases


BUILDERS = {"imitation": imitation, "catchup": catchup, "combine": combine_pairs, "complete": complete}


def build_cases(protocols: list[str], dataset: Dataset, max_frames: int = 300, seed: int = 0, fallen=None) -> list[Case]:
    unknown = [p for p in protocols if p not in BUILDERS]
    if unknown:
        raise ValueError(f"unknown protocol(s) {unknown}; valid: {', '.join(PROTOCOLS)}")
    return [c for p in protocols for c in BUILDERS[p](dataset, max_frames, seed=seed, fallen=fallen)]
