"""Episodes drawn from an env's episode source a block at a time, with their look blocks, handed out in order.

An env resets a few envs a step (~3 of 64 under random actions), and drawing episodes one or two at a time costs
most of a draw's fixed overhead per episode: the M+ sampler takes ~1.3 ms an episode at 1, ~0.34 at 64 (see
docs/architecture.md). Building the lookahead's look blocks is likewise cheaper per episode in a block.

Exact resume: the queue keeps the source's random state from just before it drew the current block. Restoring it
redraws the same block and skips what was handed out, so the source ends in the state it had.
"""

from __future__ import annotations

import torch

from mhc.env.observations import look_block
from mhc.episodes import EpisodeBatch


class EpisodeQueue:
    """Episodes of `source.sample(k)` drawn `block` at a time; `take(n)` hands out the next n."""

    def __init__(self, source, block: int):
        if block < 1:
            raise ValueError(f"episode block must be at least 1, got {block}")
        self.source, self.block = source, block
        self.batch, self.look, self.used = None, None, 0
        self._state_before = None

    def _draw(self) -> None:
        self._state_before = self.source.state_dict() if hasattr(self.source, "state_dict") else None
        self.batch = self.source.sample(self.block)
        mask = self.batch.mask if self.batch.mask.ndim == 3 else self.batch.mask[:, None]
        self.look, self.used = look_block(self.batch.directive, mask), 0

    def take(self, n: int) -> list[tuple[EpisodeBatch, torch.Tensor]]:
        """The next n episodes as (episodes, look blocks) chunks, one per block they come from."""
        chunks = []
        while n > 0:
            if self.batch is None or self.used == self.block:
                self._draw()
            rows = torch.arange(self.used, min(self.block, self.used + n))
            chunks.append((self.batch.select(rows), self.look[rows]))
            self.used += len(rows)
            n -= len(rows)
        return chunks

    def flush(self) -> None:
        """Drop the queued episodes: the next take draws from the source as it stands (after a reseed, say)."""
        self.batch, self.look, self.used = None, None, 0

    def state_dict(self) -> dict | None:
        """The source's state before the current block and how much of it was handed out (None: a source
        without state, whose draws are not restored)."""
        if not hasattr(self.source, "state_dict"):
            return None
        if self.batch is None:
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
