"""The episode queue: the source's own draws in order, look blocks and initial simulator states as the
observation and simulation modules build them, and an exact resume from the middle of a block."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.episode_queue import EpisodeQueue
from mhc.env.observations import look_block
from mhc.episodes import EpisodeSampler
from mhc.sim.world import SimState, state_from_frames


def _sampler(dataset, seed: int = 4) -> EpisodeSampler:
    return EpisodeSampler(MPlus(dataset, build_pairs(dataset, 8, seed=0)), 60, (20, 40), p_fallen=0.0, seed=seed)


def _directives(chunks) -> torch.Tensor:
    return torch.cat([chunk.episodes.directive for chunk in chunks])


def test_the_queue_hands_out_the_sources_blocks_in_order_with_their_look_blocks(deepmimic_dataset):
    queue, reference = EpisodeQueue(_sampler(deepmimic_dataset), 4), _sampler(deepmimic_dataset)
    taken = [queue.take(n) for n in (1, 2, 3, 1, 4)]  # 11 episodes: blocks 1-3, a take spanning two blocks
    assert [len(chunks) for chunks in taken] == [1, 1, 2, 1, 2]
    blocks = [reference.sample(4) for _ in range(3)]
    assert torch.equal(torch.cat([_directives(chunks) for chunks in taken]),
                       torch.cat([b.directive for b in blocks])[:11])  # fmt: skip
    chunk = taken[2][1]  # the third take's second chunk: the first two episodes of block 2
    assert torch.equal(chunk.look, look_block(blocks[1].directive[:2], blocks[1].mask[:2, None]))
    assert torch.equal(chunk.episodes.mask, blocks[1].mask[:2])
    expected = state_from_frames(blocks[1].init[:2])
    assert all(np.array_equal(getattr(chunk.init_state, f.name), getattr(expected, f.name)) for f in fields(SimState))


def test_a_queue_restored_mid_block_continues_with_the_same_episodes_and_source_state(deepmimic_dataset):
    queue = EpisodeQueue(_sampler(deepmimic_dataset), 4)
    queue.take(3)
    state = queue.state_dict()
    expected = _directives(queue.take(5))  # the rest of this block, then into the next
    after = queue.source.state_dict()
    restored = EpisodeQueue(_sampler(deepmimic_dataset, seed=99), 4)
    restored.load_state_dict(state)
    assert torch.equal(_directives(restored.take(5)), expected)
    assert torch.equal(restored.source.state_dict()["torch"], after["torch"])
    assert restored.source.state_dict()["numpy"] == after["numpy"]


def test_a_flushed_queue_draws_afresh(deepmimic_dataset):
    queue, reference = EpisodeQueue(_sampler(deepmimic_dataset), 4), _sampler(deepmimic_dataset)
    queue.take(1)
    queue.flush()
    reference.sample(4)
    assert torch.equal(_directives(queue.take(2)), reference.sample(4).directive[:2])
