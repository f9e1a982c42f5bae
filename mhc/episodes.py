"""Training and evaluation episodes: (initial state, directive of L frames, mask), batched torch, seeded.

Training (the paper's recipe): the directive concatenates random pieces of 120-240 frames of M+ entries, each
turned by a random yaw and moved to start where the previous piece ended; the initial state is a random M+
frame (p = 0.9) or a fallen pose (p = 0.1), under a random yaw, placed at the directive's start; the mask comes
from the mask sampler and is fixed over the episode.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable, Generator
from dataclasses import dataclass

import numpy as np
import torch

from mhc.augment import MPlus, copy_yawed, loop_to_length
from mhc.layout import LAYOUT
from mhc.masks import MaskSampler, preset_mask
from mhc.npzfile import layout_array, read_npz_checked, write_npz_atomic

FALLEN_VERSION = "mhc-fallen-1"
_ROOT_XY = LAYOUT.indices("root_pos", components=[0, 1])
RECIPES_PER_PIECE = 8  # recipes drawn between two yields of draw_in_pieces: ~0.08 ms here warm, ~0.3 in an env


class Pieces:
    """A generator of work pieces (one that yields between them, as draw_in_pieces and
    mhc.env.episode_queue.ready_in_pieces do), run a few pieces at a time, and its return value once done."""

    def __init__(self, pieces: Generator):
        self.pieces, self.done, self.value = pieces, False, None

    def advance(self, more: Callable[[], bool] | None = None) -> None:
        """Run pieces while more() is true (checked before each; all of them when more is None) or until done."""
        while not self.done and (more is None or more()):
            try:
                next(self.pieces)
            except StopIteration as end:
                self.done, self.value = True, end.value

    def finish(self):
        """Run the remaining pieces; returns the generator's return value."""
        self.advance()
        return self.value


@dataclass
class EpisodeBatch:
    """N episodes: init (N, F) the initial state; directive (N, L, F); mask (N, F) constant over the episode;
    preset (N,) index into the mask sampler's names (-1 when given); fallen (N,) whether init is a fallen pose."""

    init: torch.Tensor
    directive: torch.Tensor
    mask: torch.Tensor
    preset: torch.Tensor
    fallen: torch.Tensor

    def select(self, rows: torch.Tensor | slice) -> EpisodeBatch:
        """The episodes at rows (an index (K,), or a slice: views), as a batch."""
        return EpisodeBatch(self.init[rows], self.directive[rows], self.mask[rows], self.preset[rows],
                            self.fallen[rows])  # fmt: skip


@dataclass
class DrawnEpisodes:
    """Episodes drawn but not yet written out: init (N, F), mask (N, F), preset (N,), fallen (N,) as in
    EpisodeBatch, and for each episode its directive's recipe (EpisodeSampler.frames and write_frames write any
    range of it) of `length` frames."""

    init: torch.Tensor
    mask: torch.Tensor
    preset: torch.Tensor
    fallen: torch.Tensor
    recipes: list
    length: int

    def select(self, rows: slice) -> DrawnEpisodes:
        """A run of consecutive episodes."""
        return DrawnEpisodes(self.init[rows], self.mask[rows], self.preset[rows], self.fallen[rows],
                             self.recipes[rows], self.length)  # fmt: skip


def save_fallen_bank(path, frames: torch.Tensor) -> None:
    """Write resting fallen states (K, F) (the env stage makes them with physics)."""
    if frames.ndim != 2 or frames.shape[1] != LAYOUT.size or frames.shape[0] == 0:
        raise ValueError(f"{path}: a fallen-pose bank needs frames (K>0, {LAYOUT.size}), got {tuple(frames.shape)}")
    write_npz_atomic(path, {"format_version": np.array(FALLEN_VERSION), "layout": layout_array(),
                            "frames": frames.numpy().astype(np.float32)})  # fmt: skip


def load_fallen_bank(path) -> torch.Tensor:
    """Fallen states (K, F) from a bank file, validated."""
    arrays = read_npz_checked(path, "fallen-pose bank", FALLEN_VERSION, ("layout", "frames"))
    frames = torch.from_numpy(arrays["frames"]).float()
    if frames.ndim != 2 or frames.shape[1] != LAYOUT.size or frames.shape[0] == 0:
        raise ValueError(f"{path}: frames {tuple(frames.shape)} must be (K>0, {LAYOUT.size})")
    if not torch.isfinite(frames).all():
        raise ValueError(f"{path}: non-finite values in the fallen-pose bank")
    return frames


def shard_seeds(seed: int, count: int) -> list[int]:
    """Seeds of `count` independent samplers of one run (one per env worker); a single sampler keeps `seed`."""
    if count == 1:
        return [seed]
    return [int(np.random.SeedSequence([seed, k]).generate_state(1)[0]) for k in range(count)]


class EpisodeSampler:
    """Samples training episodes from M+; `evaluation` builds one without randomness."""

    def __init__(
        self, mplus: MPlus, length: int = 300, piece_frames: tuple[int, int] = (120, 240), p_fallen: float = 0.1,
        fallen: torch.Tensor | None = None, masks: MaskSampler | None = None, seed: int = 0,
    ):  # fmt: skip
        if length < 1 or not 1 <= piece_frames[0] <= piece_frames[1]:
            raise ValueError(f"need length >= 1 and 1 <= piece min <= max, got {length}, {piece_frames}")
        self.mplus, self.length, self.piece_frames = mplus, length, piece_frames
        self.fallen = fallen
        self.p_fallen = p_fallen if fallen is not None else 0.0
        self.masks = masks or MaskSampler()
        self.generator = torch.Generator().manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.weights = np.asarray(mplus.index.weight, dtype=np.float64) / np.sum(mplus.index.weight)
        self._cdf = np.cumsum(self.weights)
        self._cdf /= self._cdf[-1]
        self._xy_cache: dict[int, array] = {}

    def reseed(self, seed: int) -> None:
        """Restart the sampler's random streams from a seed."""
        self.generator.manual_seed(seed)
        self.rng = np.random.default_rng(seed)

    def state_dict(self) -> dict:
        """The sampler's random state (for exact resume)."""
        return {"torch": self.generator.get_state(), "numpy": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["torch"])
        self.rng.bit_generator.state = state["numpy"]

    def sample(self, n: int) -> EpisodeBatch:
        """n training episodes."""
        drawn = self.draw(n)
        return EpisodeBatch(drawn.init, self.frames(drawn.recipes, 0, self.length), drawn.mask, drawn.preset,
                            drawn.fallen)  # fmt: skip

    def draw(self, n: int) -> DrawnEpisodes:
        """n training episodes with their directives still to be written (`frames`, `write_frames`): the same random
        draws, in the same order, as `sample(n)`, so a drawn episode's frames are those sample would have given."""
        return Pieces(self.draw_in_pieces(n)).finish()

    def draw_in_pieces(self, n: int) -> Generator[None, None, DrawnEpisodes]:
        """draw(n) as a generator that yields between pieces of its work (RECIPES_PER_PIECE recipes at a time, then
        the initial states and masks: ~0.1-0.3 ms each here) and returns what draw(n) returns, with the same draws:
        a sharded env's worker draws its next block in the gaps between steps and stops when the next step comes
        (see mhc.env.episode_queue)."""
        recipes = []
        for start in range(0, n, RECIPES_PER_PIECE):
            recipes += self._recipes(min(RECIPES_PER_PIECE, n - start))
            yield
        # a directive starts at its first piece's pivot (turned about itself and placed there)
        start_xy = torch.tensor([r[0][4:6] for r in recipes], dtype=torch.float64).float().reshape(n, 2)
        init, fallen = self._initial_states(n, start_xy)
        mask, preset = self.masks.sample(n, self.generator)
        return DrawnEpisodes(init, mask, preset, fallen, recipes, self.length)

    def frames(self, recipes: list, lo: int, hi: int) -> torch.Tensor:
        """Directive frames lo..hi-1 (n, hi - lo, F) of drawn episodes' recipes: each piece's raw frames copied
        and turned in one pass (copy_yawed)."""
        directive = torch.empty(len(recipes), hi - lo, LAYOUT.size)
        out = directive.numpy()
        for i, recipe in enumerate(recipes):
            self._write_recipe(recipe, lo, hi, out[i])
        return directive

    def write_frames(self, recipes: list, lo: int, hi: int, directive: np.ndarray, rows) -> None:
        """frames(recipes, lo, hi) written straight into directive[rows[k], lo:hi] (directive: (N, L, F) float32,
        an env's buffer), with no copy in between."""
        for recipe, row in zip(recipes, rows, strict=True):
            self._write_recipe(recipe, lo, hi, directive[row, lo:hi])

    def _write_recipe(self, recipe: list, lo: int, hi: int, out: np.ndarray) -> None:
        """Frames lo..hi-1 of one recipe's directive into out (hi - lo, F)."""
        offset = 0
        for entry, start, count, a, px, py, gx, gy in recipe:
            a0, a1 = max(lo, offset), min(hi, offset + count)
            if a0 < a1:
                frames = self.mplus.get(entry).frames.numpy()
                copy_yawed(frames, start + a0 - offset, out[a0 - lo : a1 - lo], a, (px, py), (gx, gy))
            offset += count

    def _entries(self, n: int) -> np.ndarray:
        """n M+ entries drawn by weight: what rng.choice(len(weights), n, p=weights) draws (the same uniforms
        searched in the same normalised CDF; tested), without re-checking p at ~9 µs a call."""
        return self._cdf.searchsorted(self.rng.random(n), side="right")

    def _recipes(self, n: int) -> list[list[tuple]]:
        """n episodes' pieces, in order: (M+ entry, first frame, frames, yaw, pivot x, pivot y, goal x, goal y);
        each piece turns by its yaw about its first frame's root (the pivot) and starts at the goal, where the
        previous piece ended. Each episode has its 8 entries, lengths, yaws and first-frame uniforms drawn for the
        n at once (rarely more than 3 pieces are needed; a ninth reuses the first's draws but its first frame):
        one at a time, the draws were ~half of a recipe's ~30 us here."""
        entries = self._entries(8 * n).reshape(n, 8).tolist()
        lengths = self.rng.integers(self.piece_frames[0], self.piece_frames[1] + 1, size=(n, 8)).tolist()
        turns = self.rng.uniform(0.0, 2.0 * math.pi, size=(n, 8)).tolist()
        firsts = self.rng.random((n, 8)).tolist()
        return [self._recipe(*draws) for draws in zip(entries, lengths, turns, firsts, strict=True)]

    def _recipe(self, entries: list[int], lengths: list[int], turns: list[float], firsts: list[float]) -> list[tuple]:
        """One episode's pieces from its draws (see _recipes), in Python floats: a few scalar operations run ~3x
        faster on them than on numpy's."""
        pieces, filled, end_xy, k = [], 0, None, 0
        while filled < self.length:
            entry = entries[k % 8]
            xy = self._xy_cache.get(entry)
            if xy is None:
                xy = self._root_xy(entry)
            frames = len(xy) // 2
            count = min(lengths[k % 8], self.length - filled, frames)
            u = firsts[k] if k < 8 else self.rng.random()
            start = min(int(u * (frames - count + 1)), frames - count)
            end = start + count - 1
            x0, y0, x1, y1 = xy[2 * start], xy[2 * start + 1], xy[2 * end], xy[2 * end + 1]
            a = turns[k % 8]
            gx, gy = (x0, y0) if end_xy is None else end_xy
            pieces.append((entry, start, count, a, x0, y0, gx, gy))
            c, s = math.cos(a), math.sin(a)
            end_xy = (c * (x1 - x0) - s * (y1 - y0) + gx, s * (x1 - x0) + c * (y1 - y0) + gy)
            filled += count
            k += 1
        return pieces

    def _root_xy(self, entry: int) -> array:
        """Root x, y of M+ entry `entry`'s frames, interleaved (2T doubles, read as Python floats), cached by entry
        (pieces need only their two ends), without keeping the motion, which M+'s own cache may drop."""
        xy = self._xy_cache[entry] = array("d", self.mplus.get(entry).frames[:, _ROOT_XY].double().flatten().tolist())
        return xy

    def _initial_states(self, n: int, start_xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(n, F) initial states at the directive starts, and which are fallen poses."""
        fallen = self.rng.random(n) < self.p_fallen
        entries = self._entries(n)
        sources = []  # (frames as a numpy array, row) of each state, with the same draws in the same order as ever
        for i in range(n):
            if fallen[i]:
                sources.append((self.fallen.numpy(), int(self.rng.integers(0, self.fallen.shape[0]))))
            else:
                motion = self.mplus.get(int(entries[i]))
                sources.append((motion.frames.numpy(), int(self.rng.integers(0, motion.num_frames))))
        angle = self.rng.uniform(0.0, 2.0 * math.pi, n).astype(np.float32).tolist()  # float32, as torch turns them
        states, xy = torch.empty(n, LAYOUT.size), start_xy.tolist()
        out = states.numpy()
        for i, (frames, row) in enumerate(sources):
            pivot = (frames[row, _ROOT_XY[0]], frames[row, _ROOT_XY[1]])
            copy_yawed(frames, row, out[i : i + 1], angle[i], pivot, xy[i])
        return states, torch.from_numpy(fallen)

    def evaluation(
        self, entry: int, start: int = 0, mask: str | torch.Tensor = "full", length: int | None = None
    ) -> EpisodeBatch:
        """One episode with no randomness: M+ entry `entry` (a clip, or a pair for combine) from frame `start`,
        its first frame as the initial state. Looping clips are extended to `length`; others are cut at their end."""
        motion = self.mplus.get(entry)
        length = length or self.length
        if not 0 <= start < motion.num_frames:
            raise ValueError(f"start {start} outside entry {entry} ({motion.name}, {motion.num_frames} frames)")
        if motion.loop and motion.num_frames - start < length:
            motion = loop_to_length(motion, start + length)
        frames = motion.frames[start : start + length]
        m = preset_mask(mask) if isinstance(mask, str) else mask
        return EpisodeBatch(
            frames[:1].clone(), frames[None].clone(), m[None].clone(), torch.tensor([-1]), torch.tensor([False])
        )


class FixedEpisodes:
    """An episode source that hands out the rows of one EpisodeBatch in turn (evaluation, playback, tests)."""

    def __init__(self, batch: EpisodeBatch):
        self.batch, self.next = batch, 0

    def sample(self, n: int) -> EpisodeBatch:
        """The next n episodes, cycling."""
        rows = (torch.arange(n) + self.next) % self.batch.init.shape[0]
        self.next = int(rows[-1]) + 1
        return self.batch.select(rows)
