"""Episodes drawn from an env's episode source a block at a time, made ready for the env, handed out in order.

An env resets a few envs a step (~3 of 64 under random actions), and drawing episodes one or two at a time costs
most of a draw's fixed overhead per episode: the M+ sampler takes ~1.3 ms an episode at 1, ~0.3 at 32 (see
docs/architecture.md). What the env derives from each episode (the lookahead's look blocks, the initial state as a
simulator state, the first observation) is likewise cheaper per episode in a block, and handing out consecutive
rows copies nothing.

A source that can draw episodes without writing their directives (`draw(k)`, then `frames(recipes, lo, hi)`, as
the M+ sampler can) is drawn that way: the queue writes the first `head` frames of a whole block's directives in
one call, the env writes the rest a chunk at a time as the episode gets there, and an episode that ends early (a
fall: ~18 steps on average under random actions) never has its other ~240 frames written, turned or made into look
blocks.

Exact resume: the queue keeps the source's random state from just before it drew the current block. Restoring it
redraws the same block and skips what was handed out, so the source ends in the state it had.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass

import torch

from mhc.env.observation_kernel import look_blocks, observe
from mhc.env.observations import observation_of
from mhc.episodes import DrawnEpisodes, EpisodeBatch, Pieces
from mhc.sim.world import SimState, state_from_frames

HEAD_ROWS_PER_PIECE = 16  # episodes whose heads ready_in_pieces writes between two yields: ~0.5 ms in an env here


@dataclass
class ReadyEpisodes:
    """Episodes with what the env derives from them once: their first directive frames (K, W, F) and those
    frames' look blocks (K, W, LOOK_WIDTH): all L of a sampled episode, the first `head` of a drawn one (whose other
    frames the env writes as it goes); the initial states as simulator states; and the first observations (K, O)."""

    episodes: EpisodeBatch | DrawnEpisodes
    directive: torch.Tensor
    look: torch.Tensor
    init_state: SimState
    obs: torch.Tensor

    def __len__(self) -> int:
        return self.episodes.init.shape[0]

    @property
    def drawn(self) -> bool:
        """Whether the directives may have frames still to be written (source.frames)."""
        return isinstance(self.episodes, DrawnEpisodes)

    @property
    def length(self) -> int:
        """Frames of each directive (all written or not)."""
        return self.episodes.length if self.drawn else self.episodes.directive.shape[1]

    def rows(self, sel: slice) -> ReadyEpisodes:
        """A run of consecutive episodes (views, no copies)."""
        return ReadyEpisodes(self.episodes.select(sel), self.directive[sel], self.look[sel], self.init_state.select(sel),
                             self.obs[sel])  # fmt: skip


def ready(episodes: EpisodeBatch | DrawnEpisodes, horizon: int, source, head: int,
          compiled: bool = False) -> ReadyEpisodes:  # fmt: skip
    """Episodes made ready for an env of lookahead `horizon`; drawn ones (from `source`) with their first `head`
    (> horizon) frames written; the first observations by the compiled env's kernel when `compiled` (as its steps'
    are: ~0.05 ms for a block of 32 against torch's ~1.2). A block's heads and first observations are made in one
    call: at ~3 episodes a call (the resets of one step) a third of the frames' and look blocks' cost, and most of
    the observations', was the call's own."""
    return Pieces(ready_in_pieces(episodes, horizon, source, head, compiled)).finish()


def ready_in_pieces(episodes: EpisodeBatch | DrawnEpisodes, horizon: int, source, head: int,
                    compiled: bool = False) -> Generator[None, None, ReadyEpisodes]:  # fmt: skip
    """ready(...) as a generator that yields between pieces of its work (the heads HEAD_ROWS_PER_PIECE episodes at
    a time, the look blocks, the first observations and initial states: ~0.1-0.5 ms each for a block of 32 in an
    env here, torch's first observations ~1.2) and returns what ready returns. Each episode's rows are computed as
    in one call: the results are the same."""
    if isinstance(episodes, DrawnEpisodes):
        heads = []
        for start in range(0, len(episodes.recipes), HEAD_ROWS_PER_PIECE):
            recipes = episodes.recipes[start : start + HEAD_ROWS_PER_PIECE]
            heads.append(source.frames(recipes, 0, min(head, episodes.length)))
            yield
        directive = torch.cat(heads) if len(heads) > 1 else heads[0]
    else:
        directive = episodes.directive
    look = look_blocks(directive, frame_mask(episodes))
    yield
    if compiled and look.shape[1] > horizon:
        obs = observe(episodes.init.float().contiguous(), look, torch.zeros(len(look), dtype=torch.long), horizon)
    else:  # at t = 0 the lookahead is frames 1..H, the last frame repeated past a directive's end (as the env pads
        # it)
        window = look.index_select(1, torch.arange(1, horizon + 1).clamp(max=look.shape[1] - 1))
        obs = observation_of(episodes.init, window)
    yield
    return ReadyEpisodes(episodes, directive, look, state_from_frames(episodes.init), obs)


def frame_mask(episodes: EpisodeBatch | DrawnEpisodes) -> torch.Tensor:
    """The episodes' masks shaped to broadcast against their directive frames (K, W, F): per-frame masks (K, L, F)
    as they are, a mask for all frames (K, F), as a drawn episode's always is, as (K, 1, F)."""
    return episodes.mask if episodes.mask.ndim == 3 else episodes.mask[:, None]


def draws_lazily(source) -> bool:
    """Whether a source can draw episodes and write their frames later."""
    return hasattr(source, "draw") and hasattr(source, "frames")


class EpisodeQueue:
    """Episodes of `source.draw(k)` (or `source.sample(k)`) drawn `block` at a time and made ready for an env of
    lookahead `horizon` (a compiled one's when `compiled`: see ready), drawn ones with their first `head` frames
    written; `take(n)` hands out the next n."""

    def __init__(self, source, block: int, head: int = 32, horizon: int = 10, compiled: bool = False):
        if block < 1 or head <= horizon:
            raise ValueError(f"episode block must be at least 1 and head more than horizon {horizon}, got {block} "
                             f"and {head}")  # fmt: skip
        self.source, self.block, self.head, self.horizon, self.compiled = source, block, head, horizon, compiled
        self.block_episodes, self.used = None, 0
        self._state_before = None
        self._next = None  # Pieces of the next block (source state before it, block), drawn ahead by prefetch

    def _block_pieces(self) -> Generator[None, None, tuple[dict | None, ReadyEpisodes]]:
        """Draw the next block and make it ready, yielding between pieces of the work; returns (the source's
        state before the draw, the ready block)."""
        state = self.source.state_dict() if hasattr(self.source, "state_dict") else None
        if hasattr(self.source, "draw_in_pieces"):
            drawn = yield from self.source.draw_in_pieces(self.block)
        else:
            drawn = self.source.draw(self.block) if draws_lazily(self.source) else self.source.sample(self.block)
            yield
        episodes = yield from ready_in_pieces(drawn, self.horizon, self.source, self.head, self.compiled)
        return state, episodes

    def _draw(self) -> None:
        pieces, self._next = self._next or Pieces(self._block_pieces()), None  # a block that failed is dropped
        self._state_before, self.block_episodes = pieces.finish()
        self.used = 0

    def prefetch(self, more: Callable[[], bool] | None = None) -> None:
        """Prepare the next block ahead while the current one is handed out, piece by piece (~0.1-0.5 ms each here)
        for as long as more() is true (to the end when more is None), going on from where the last call stopped:
        the same draws in the same order, made at moments that suit the caller. A sharded env's worker runs it
        between steps with more() = no command waiting: drawn in one go, a block (~6 ms here, more with both
        cores busy) delayed the next step ~1 step in 10, and the other worker and the caller waited with it."""
        if self.block_episodes is None:
            return
        if self._next is None:
            self._next = Pieces(self._block_pieces())
        try:
            self._next.advance(more)
        except Exception:
            self._next = None  # a generator that raised is finished: the next take starts the block afresh
            raise

    def take(self, n: int) -> list[ReadyEpisodes]:
        """The next n episodes, in chunks, one per block they come from."""
        chunks = []
        while n > 0:
            if self.block_episodes is None or self.used == self.block:
                self._draw()
            end = min(self.block, self.used + n)
            chunks.append(self.block_episodes.rows(slice(self.used, end)))
            n -= end - self.used
            self.used = end
        return chunks

    def flush(self) -> None:
        """Drop the queued episodes: the next take draws from the source as it stands (after a reseed, say)."""
        self.block_episodes, self.used, self._next = None, 0, None

    def state_dict(self) -> dict | None:
        """The source's state before the current block and how much of it was handed out (None: a source
        without state, whose draws are not restored). A block drawn ahead is left out: restoring redraws the
        current block, which leaves the source where that one was drawn from."""
        if not hasattr(self.source, "state_dict"):
            return None
        if self.block_episodes is None:
            return {"source": self.source.state_dict(), "used": None}
        return {"source": self._state_before, "used": self.used}

    def load_state_dict(self, state: dict | None) -> None:
        """Restore a state_dict: the same block redrawn, the same episodes next."""
        self.flush()
        if state is None:
            return
        self.source.load_state_dict(state["source"])
        if state["used"] is not None:
            self._draw()
            self.used = int(state["used"])
