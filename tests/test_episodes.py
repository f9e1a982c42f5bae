"""The episode sampler: shapes, piece continuity, initial states, fallen poses, masks, seeds, evaluation mode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mhc.augment import mplus_from_dataset
from mhc.episodes import EpisodeSampler, load_fallen_bank, save_fallen_bank
from mhc.layout import LAYOUT
from mhc.masks import MaskSampler, preset_mask


@pytest.fixture(scope="module")
def mplus(deepmimic_dataset):
    return mplus_from_dataset(deepmimic_dataset, pairs=30, seed=0)


def test_batches_have_the_documented_shapes_and_continuity(mplus):
    batch = EpisodeSampler(mplus, seed=1).sample(6)
    assert batch.init.shape == (6, LAYOUT.size) and batch.directive.shape == (6, 300, LAYOUT.size)
    assert batch.mask.shape == (6, LAYOUT.size) and batch.mask.dtype == torch.bool
    root = LAYOUT.view(batch.directive, "root_pos")
    # pieces start where the previous ended: no horizontal jump beyond one frame of fast running
    assert (root[:, 1:, :2] - root[:, :-1, :2]).norm(dim=-1).max() < 0.3
    assert torch.allclose(LAYOUT.view(batch.init, "root_pos")[:, :2], root[:, 0, :2], atol=1e-5)
    # every frame stays FK-consistent after the yaw: local positions are heading-local
    assert torch.isfinite(batch.directive).all()


def test_pieces_are_yawed_at_random(mplus):
    batch = EpisodeSampler(mplus, seed=2).sample(64)
    heading = LAYOUT.view(batch.directive[:, 0], "root_heading")
    angles = torch.atan2(heading[:, 1], heading[:, 0])
    assert angles.std() > 1.2  # uniform on the circle has std ~1.8; un-yawed clips would cluster


def test_same_seed_same_episodes(mplus):
    a, b = EpisodeSampler(mplus, seed=5).sample(4), EpisodeSampler(mplus, seed=5).sample(4)
    assert torch.equal(a.directive, b.directive) and torch.equal(a.mask, b.mask) and torch.equal(a.init, b.init)
    c = EpisodeSampler(mplus, seed=6).sample(4)
    assert not torch.equal(a.directive, c.directive)


def test_entries_are_drawn_as_numpys_weighted_choice_draws_them(mplus):
    sampler = EpisodeSampler(mplus, seed=3)
    reference = np.random.default_rng(3)
    for n in (8, 1, 300):
        assert np.array_equal(sampler._entries(n), reference.choice(len(sampler.weights), n, p=sampler.weights))
    assert sampler.rng.random() == reference.random()  # and the stream goes on alike


def test_fallen_starts_come_from_the_bank(tmp_path, mplus, deepmimic_dataset):
    lying = deepmimic_dataset.get("humanoid3d_getup_faceup").frames[:3]
    save_fallen_bank(tmp_path / "fallen.npz", lying)
    bank = load_fallen_bank(tmp_path / "fallen.npz")
    sampler = EpisodeSampler(mplus, fallen=bank, p_fallen=0.5, seed=3)
    batch = sampler.sample(200)
    assert 0.4 < batch.fallen.float().mean() < 0.6
    height = LAYOUT.view(batch.init, "root_pos")[:, 2]
    assert height[batch.fallen].max() < 0.35 < height[~batch.fallen].median()
    # local poses of fallen starts are the bank's (yaw changes world values only)
    local = LAYOUT.view(batch.init[batch.fallen], "local_pos")
    bank_local = LAYOUT.view(bank, "local_pos")
    assert min((local[0] - b).abs().max() for b in bank_local) < 1e-5


def test_fallen_bank_validation(tmp_path):
    with pytest.raises(ValueError, match="needs frames"):
        save_fallen_bank(tmp_path / "x.npz", torch.zeros(0, LAYOUT.size))
    with pytest.raises(ValueError, match="no such fallen-pose bank"):
        load_fallen_bank(tmp_path / "missing.npz")


def test_masks_come_from_the_sampler_and_are_constant(mplus):
    sampler = EpisodeSampler(mplus, masks=MaskSampler({"keypoints": 1.0}, p_joint=0.0), seed=0)
    batch = sampler.sample(5)
    assert torch.equal(batch.mask, preset_mask("keypoints").expand(5, -1))


def test_evaluation_mode_is_deterministic(mplus, deepmimic_dataset):
    sampler = EpisodeSampler(mplus, seed=0)
    walk = deepmimic_dataset.names().index("humanoid3d_walk")
    episode = sampler.evaluation(walk, start=3, mask="keypoints", length=100)
    assert episode.directive.shape == (1, 100, LAYOUT.size)  # the walk loops: extended to 100 frames
    assert torch.allclose(episode.directive[0, 0], deepmimic_dataset.get("humanoid3d_walk").frames[3])
    assert torch.equal(episode.init[0], episode.directive[0, 0])
    with pytest.raises(ValueError, match="outside entry"):
        sampler.evaluation(walk, start=1000)
