"""The episode queue: the sampler's own draws in order (drawn, their frames written on demand equal to its
samples, anywhere in a buffer), a sample-only source's look blocks, initial simulator states as the simulation
module builds them, and an exact resume from the middle of a block."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.episode_queue import EpisodeQueue
from mhc.env.observations import look_block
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


def test_drawn_frames_written_into_a_buffer_are_the_samplers_own(deepmimic_dataset):
    """write_frames (an env's episode starts and top-ups) puts frames lo..hi-1 of each recipe into the buffer rows
    given, in their order, as frames() gives them, and nothing else."""
    sampler, reference = _sampler(deepmimic_dataset), _sampler(deepmimic_dataset)
    drawn, block = sampler.draw(3), reference.sample(3)
    buffer = np.full((5, 60, block.directive.shape[2]), 9.0, dtype=np.float32)
    sampler.write_frames(drawn.recipes, 10, 42, buffer, np.array([4, 0, 2]))
    assert torch.equal(torch.from_numpy(buffer[[4, 0, 2], 10:42]), block.directive[:, 10:42])
    untouched = np.ones((5, 60), dtype=bool)
    untouched[np.ix_([4, 0, 2], range(10, 42))] = False
    assert (buffer[untouched] == 9.0).all()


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


def _handed_out(queue, chunks: list) -> dict[str, torch.Tensor]:
    """What a queue handed out, concatenated: the episodes' first 16 frames (as the source writes them), masks,
    initial states and their root positions."""
    return {"directive": torch.cat([queue.source.frames(c.episodes.recipes, 0, 16) for c in chunks]),
            "mask": torch.cat([c.episodes.mask for c in chunks]), "init": torch.cat([c.episodes.init for c in chunks]),
            "root_pos": torch.from_numpy(np.concatenate([c.init_state.root_pos for c in chunks]))}  # fmt: skip


def test_a_block_prepared_a_piece_at_a_time_between_takes_holds_the_samplers_next_episodes(deepmimic_dataset):
    """prefetch(more) stops when more() is false (a sharded env's worker: when the next step comes) and goes on
    from there on its next call; the queue still hands out the sampler's own episodes in order (20 a block, drawn
    in pieces of 8 recipes)."""
    queue, reference = EpisodeQueue(_sampler(deepmimic_dataset), 20), _sampler(deepmimic_dataset)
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
    got, init = _handed_out(queue, chunks), torch.cat([b.init for b in blocks])[:40]
    assert torch.equal(got["directive"], all_heads[:40]) and torch.equal(got["init"], init)
    assert torch.equal(got["mask"], torch.cat([b.mask for b in blocks])[:40])
    assert np.array_equal(got["root_pos"].numpy(), state_from_frames(init).root_pos)
    state = queue.state_dict()
    restored = EpisodeQueue(_sampler(deepmimic_dataset, seed=99), 20)
    restored.load_state_dict(state)
    assert torch.equal(_handed_out(restored, restored.take(12))["directive"], all_heads[40:52])


class _FailsOnce(EpisodeSampler):
    """A sampler whose first draw of initial states fails (an unreadable source, say)."""

    failed = False

    def _initial_states(self, n, start_xy):
        if not self.failed:
            self.failed = True
            raise OSError("frames unreadable")
        return super()._initial_states(n, start_xy)


def test_a_block_whose_preparation_failed_is_prepared_afresh(deepmimic_dataset):
    """An error while a block is prepared ahead comes out of prefetch, and the queue does not keep the broken
    block: the next take draws a whole new one."""
    source = _FailsOnce(MPlus(deepmimic_dataset, build_pairs(deepmimic_dataset, 8, seed=0)), 60, (20, 40),
                        p_fallen=0.0, seed=4)  # fmt: skip
    source.failed = True  # the first block is drawn whole
    queue = EpisodeQueue(source, 4)
    queue.take(4)
    source.failed = False
    with pytest.raises(OSError, match="frames unreadable"):
        queue.prefetch()
    (chunk,) = queue.take(2)
    assert len(chunk) == 2 and chunk.drawn and len(chunk.episodes.recipes) == 2
