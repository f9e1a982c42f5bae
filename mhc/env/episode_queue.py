"""Episodes drawn from an env's episode source a block at a time, made ready for the env, handed out in order.

An env resets about one env a step at N = 16 under random actions, and drawing episodes one or two at a time
costs most of a draw's fixed overhead per episode: the M+ sampler takes ~1.3 ms an episode at 1, ~0.3 at 32 (see
docs/architecture.md). The initial states as simulator states are likewise cheaper per episode in a block, and
handing out consecutive rows copies nothing.

A source that can draw episodes without writing their directives (`draw(k)`, then `write_frames(recipes, lo, hi,
directive, rows)`, as the M+ sampler can) is drawn that way: the env writes each directive straight into its own
buffers a chunk at a time as the episode gets there, its first chunk when the episode starts, so an episode that
ends early (a fall: ~18 steps on average under random actions) never has its other ~240 frames written, turned
or made into look blocks. (Until stop 24 the queue wrote the first 32 frames of a whole block, 1.4 MB, their
look blocks, 1.2 MB, and first observations, which the env then copied into its buffers.) A source that only
samples whole directives has them and their look blocks made here.

Exact resume: the queue keeps the source's random state from just before it drew the current block. Restoring it
redraws the same block and skips what was handed out, so the source ends in the state it had.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass

import torch

from mhc.env.observation_kernel import look_blocks
from mhc.episodes import DrawnEpisodes, EpisodeBatch, Pieces
from mhc.sim.world import SimState, state_from_frames


@dataclass
class ReadyEpisodes:
    """Episodes with what the env derives from them once: a sampled episode's whole directive (K, L, F) and its
    look blocks (K, L, LOOK_WIDTH) (None for drawn episodes, which the env writes as it goes), and the initial
    states as simulator states."""

    episodes: EpisodeBatch | DrawnEpisodes
    directive: torch.Tensor | None
    look: torch.Tensor | None
    init_state: SimState

    def __len__(self) -> int:
        return self.episodes.init.shape[0]

    @property
    def drawn(self) -> bool:
        """Whether the directives are still to be written (source.write_frames)."""
        return isinstance(self.episodes, DrawnEpisodes)

    @property
    def length(self) -> int:
        """Frames of each directive (all written or not)."""
        return self.episodes.length if self.drawn else self.episodes.directive.shape[1]

    def rows(self, sel: slice) -> ReadyEpisodes:
        """A run of consecutive episodes (views, no copies)."""
        if self.drawn:
            return ReadyEpisodes(self.episodes.select(sel), None, None, self.init_state.select(sel))
        return ReadyEpisodes(self.episodes.select(sel), self.directive[sel], self.look[sel],
                             self.init_state.select(sel))  # fmt: skip


def ready(episodes: EpisodeBatch | DrawnEpisodes) -> ReadyEpisodes:
    """Episodes made ready for an env: sampled ones with their look blocks."""
    return Pieces(ready_in_pieces(episodes)).finish()


def ready_in_pieces(episodes: EpisodeBatch | DrawnEpisodes) -> Generator[None, None, ReadyEpisodes]:
    """ready(episodes) as a generator that yields between pieces of its work (a sampled block's look blocks, the
    initial states) and returns what ready returns."""
    if isinstance(episodes, DrawnEpisodes):
        directive = look = None
    else:
        directive = episodes.directive
        look = look_blocks(directive, frame_mask(episodes))
        yield
    return ReadyEpisodes(episodes, directive, look, state_from_frames(episodes.init))


def frame_mask(episodes: EpisodeBatch | DrawnEpisodes) -> torch.Tensor:
    """The episodes' masks shaped to broadcast against their directive frames (K, W, F): per-frame masks (K, L, F)
    as they are, a mask for all frames (K, F), as a drawn episode's always is, as (K, 1, F)."""
    return episodes.mask if episodes.mask.ndim == 3 else episodes.mask[:, None]


def draws_lazily(source) -> bool:
    """Whether a source can draw episodes and write their frames later."""
    return hasattr(source, "draw") and hasattr(source, "write_frames")


class EpisodeQueue:
    """Episodes of `source.draw(k)` (or `source.sample(k)`) drawn `block` at a time and made ready for an env (see
    ready); `take(n)` hands out the next n."""

    def __init__(self, source, block: int):
        if block < 1:
            raise ValueError(f"episode block must be at least 1, got {block}")
        self.source, self.block = source, block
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
        episodes = yield from ready_in_pieces(drawn)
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
