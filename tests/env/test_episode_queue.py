"""The episode queue: the sampler's own draws in order (drawn, their frames written on demand equal to its
samples), a sample-only source's look blocks, initial simulator states as the simulation module builds them,
and an exact resume from the middle of a block."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.episode_queue import EpisodeQueue
from mhc.env.observations import look_block, observation_of
from mhc.episodes import EpisodeSampler, FixedEpisodes
from mhc.sim.world import SimState, state_from_frames


def _sampler(dataset, seed: int = 4) -> EpisodeSampler:
    return EpisodeSampler(MPlus(dataset, build_pairs(dataset, 8, seed=0)), 60, (20, 40), p_fallen=0.0, seed=seed)


def _directives(queue, chunks) -> torch.Tensor:
    """The whole directives of the drawn episodes a queue handed out, as its source writes them."""
    return torch.cat([queue.source.frames(c.episodes.recipes, 0, c.episodes.length) for c in chunks])


def test_the_queue_draws_the_samplers_blocks_in_order_and_their_frames_are_samples(deepmimic_dataset):
    sampler, reference = _sampler(deepmimic_dataset), _sampler(deepmimic_dataset)
    queue = EpisodeQueue(sampler, 4)
    taken = [queue.take(n) for n in (1, 2, 3, 1, 4)]  # 11 episodes: blocks 1-3, a take spanning two blocks
    assert [len(chunks) for chunks in taken] == [1, 1, 2, 1, 2]
    assert all(chunk.drawn for chunks in taken for chunk in chunks)
    blocks = [reference.sample(4) for _ in range(3)]
    frames = torch.cat([_directives(queue, chunks) for chunks in taken])
    assert torch.equal(frames, torch.cat([b.directive for b in blocks])[:11])
    chunk = taken[2][1]  # the third take's second chunk: the first two episodes of block 2
    assert torch.equal(chunk.episodes.mask, blocks[1].mask[:2])
    expected = state_from_frames(blocks[1].init[:2])
    assert all(np.array_equal(getattr(chunk.init_state, f.name), getattr(expected, f.name)) for f in fields(SimState))
    pieces = torch.cat([sampler.frames(chunk.episodes.recipes, lo, min(60, lo + 7)) for lo in range(0, 60, 7)], 1)
    assert torch.equal(pieces, blocks[1].directive[:2])  # any range of a drawn directive, written apart


def test_the_queue_writes_the_heads_of_a_drawn_block_and_their_look_blocks(deepmimic_dataset):
    queue, reference = EpisodeQueue(_sampler(deepmimic_dataset), 4, head=16), _sampler(deepmimic_dataset)
    (first,), (rest,) = queue.take(1), queue.take(3)
    block = reference.sample(4)
    assert first.length == rest.length == 60 and rest.directive.shape[:2] == (3, 16)
    assert torch.equal(torch.cat((first.directive, rest.directive)), block.directive[:, :16])
    assert torch.equal(rest.look, look_block(block.directive[1:, :16], block.mask[1:, None]))


def test_a_source_that_only_samples_is_queued_with_its_look_blocks(deepmimic_dataset):
    batch = _sampler(deepmimic_dataset).sample(3)
    queue = EpisodeQueue(FixedEpisodes(batch), 3)
    (chunk,) = queue.take(2)
    assert not chunk.drawn and torch.equal(chunk.episodes.directive, batch.directive[:2])
    assert torch.equal(chunk.look, look_block(batch.directive[:2], batch.mask[:2, None]))


def test_a_queue_restored_mid_block_continues_with_the_same_episodes_and_source_state(deepmimic_dataset):
    queue = EpisodeQueue(_sampler(deepmimic_dataset), 4)
    queue.take(3)
    state = queue.state_dict()
    expected = _directives(queue, queue.take(5))  # the rest of this block, then into the next
    after = queue.source.state_dict()
    restored = EpisodeQueue(_sampler(deepmimic_dataset, seed=99), 4)
    restored.load_state_dict(state)
    assert torch.equal(_directives(restored, restored.take(5)), expected)
    assert torch.equal(restored.source.state_dict()["torch"], after["torch"])
    assert restored.source.state_dict()["numpy"] == after["numpy"]


def test_a_flushed_queue_draws_afresh(deepmimic_dataset):
    queue, reference = EpisodeQueue(_sampler(deepmimic_dataset), 4), _sampler(deepmimic_dataset)
    queue.take(1)
    queue.flush()
    reference.sample(4)
    assert torch.equal(_directives(queue, queue.take(2)), reference.sample(4).directive[:2])


def test_a_block_drawn_ahead_holds_the_next_episodes_and_a_snapshot_leaves_it_out(deepmimic_dataset):
    plain, ahead = EpisodeQueue(_sampler(deepmimic_dataset), 4), EpisodeQueue(_sampler(deepmimic_dataset), 4)
    for n in (1, 2, 3, 1, 4, 3):  # the last take goes into a new block and hands out 2 of its 4
        assert torch.equal(_directives(ahead, ahead.take(n)), _directives(plain, plain.take(n)))
        ahead.prefetch()
    before = ahead.source.state_dict()["numpy"]
    ahead.prefetch()  # nothing more: the next block is already drawn
    assert ahead.source.state_dict()["numpy"] == before
    state = ahead.state_dict()
    expected = _directives(ahead, ahead.take(2))  # the rest of the block
    assert torch.equal(expected, _directives(plain, plain.take(2)))
    ahead.take(1)  # from the block drawn ahead: no draw
    assert ahead.source.state_dict()["numpy"] == before != plain.source.state_dict()["numpy"]
    restored = EpisodeQueue(_sampler(deepmimic_dataset, seed=99), 4)
    restored.load_state_dict(state)
    assert torch.equal(_directives(restored, restored.take(2)), expected)
    # the block drawn ahead is not in the snapshot: the source is where it is without drawing ahead
    assert restored.source.state_dict()["numpy"] == plain.source.state_dict()["numpy"]


def _pieces(count: int):
    """A more() that allows `count` pieces of work."""
    allowed = iter([True] * count)
    return lambda: next(allowed, False)


def _handed_out(chunks: list) -> dict[str, torch.Tensor]:
    """What a queue handed out, concatenated: the episodes' heads, look blocks, masks, first observations and
    initial root positions."""
    return {"directive": torch.cat([c.directive for c in chunks]), "look": torch.cat([c.look for c in chunks]),
            "mask": torch.cat([c.episodes.mask for c in chunks]), "obs": torch.cat([c.obs for c in chunks]),
            "root_pos": torch.from_numpy(np.concatenate([c.init_state.root_pos for c in chunks]))}  # fmt: skip


def test_a_block_prepared_a_piece_at_a_time_between_takes_holds_the_samplers_next_episodes(deepmimic_dataset):
    """prefetch(more) stops when more() is false (a sharded env's worker: when the next step comes) and goes on
    from there on its next call; the queue still hands out the sampler's own episodes in order, heads written
    in two pieces (20 episodes a block) as one call of the sampler writes them."""
    queue, reference = EpisodeQueue(_sampler(deepmimic_dataset), 20, head=16), _sampler(deepmimic_dataset)
    chunks = queue.take(1)
    before = queue.source.state_dict()["numpy"]
    queue.prefetch(more=_pieces(0))
    assert queue.source.state_dict()["numpy"] == before  # told to stop at once: nothing drawn
    blocks = [reference.sample(20) for _ in range(3)]
    after_one_block = _sampler(deepmimic_dataset)
    after_one_block.draw(20)
    queue.prefetch(more=_pieces(1))  # one piece: 8 of the next block's 20 recipes
    assert queue.source.state_dict()["numpy"] not in (before, after_one_block.state_dict()["numpy"],
                                                       reference.state_dict()["numpy"])  # fmt: skip
    for n in (3, 5, 2, 6, 4, 7, 9, 3):  # 40 episodes: into the third block
        chunks += queue.take(n)
        queue.prefetch(more=_pieces(n % 3))  # 0-2 pieces between takes
    all_heads = torch.cat([b.directive[:, :16] for b in blocks])
    got, heads = _handed_out(chunks), all_heads[:40]
    masks = torch.cat([b.mask for b in blocks])[:40]
    assert torch.equal(got["directive"], heads) and torch.equal(got["mask"], masks)
    assert torch.equal(got["look"], look_block(heads, masks[:, None]))
    assert torch.equal(got["obs"], observation_of(torch.cat([b.init for b in blocks])[:40], got["look"][:, 1:11]))
    init = state_from_frames(torch.cat([b.init for b in blocks])[:40])
    assert np.array_equal(got["root_pos"].numpy(), init.root_pos)
    state = queue.state_dict()
    restored = EpisodeQueue(_sampler(deepmimic_dataset, seed=99), 20, head=16)
    restored.load_state_dict(state)
    assert torch.equal(_handed_out(restored.take(12))["directive"], all_heads[40:52])


class _FailsOnce(EpisodeSampler):
    """A sampler whose first draw of heads fails (an unreadable source, say)."""

    failed = False

    def frames(self, recipes, lo, hi):
        if not self.failed:
            self.failed = True
            raise OSError("frames unreadable")
        return super().frames(recipes, lo, hi)


def test_a_block_whose_preparation_failed_is_prepared_afresh(deepmimic_dataset):
    """An error while a block is prepared ahead comes out of prefetch, and the queue does not keep the broken
    block: the next take draws a whole new one."""
    source = _FailsOnce(MPlus(deepmimic_dataset, build_pairs(deepmimic_dataset, 8, seed=0)), 60, (20, 40),
                        p_fallen=0.0, seed=4)  # fmt: skip
    source.failed = True  # the first block is drawn whole
    queue = EpisodeQueue(source, 4, head=16)
    queue.take(4)
    source.failed = False
    with pytest.raises(OSError, match="frames unreadable"):
        queue.prefetch()
    (chunk,) = queue.take(2)
    assert len(chunk) == 2 and chunk.directive.shape[:2] == (2, 16)


def test_a_compiled_envs_queue_makes_the_first_observations_with_its_kernel(deepmimic_dataset):
    """The same episodes, heads and look blocks; the first observations within float32 rounding of torch's, and for
    a directive shorter than the horizon (its last frame repeated) torch's own."""
    plain, compiled = EpisodeQueue(_sampler(deepmimic_dataset), 8, head=16), EpisodeQueue(
        _sampler(deepmimic_dataset), 8, head=16, compiled=True)  # fmt: skip
    a, b = plain.take(8)[0], compiled.take(8)[0]
    assert torch.equal(a.directive, b.directive) and torch.equal(a.look, b.look)
    assert (a.obs - b.obs).abs().max() < 2e-5 and a.obs.abs().max() > 0.5
    short = _sampler(deepmimic_dataset).sample(2).select(slice(0, 2))
    short.directive = short.directive[:, :6].clone()
    plain, compiled = (EpisodeQueue(FixedEpisodes(short), 2, compiled=flag) for flag in (False, True))
    assert torch.equal(plain.take(2)[0].obs, compiled.take(2)[0].obs)
