"""The vectorised humanoid env: directives in, batched torch observations and reward terms out.

Data flow per control step (all envs at once: numba loops by default, torch in the eager env, and the PyBullet calls
inside the physics pool):
actions → PD targets → physics (2 substeps at 60 Hz) → state → frames in the layout (FK) → rewards,
termination → auto-reset of finished envs from the episode source → observations.

Time index t of an env is the directive frame the humanoid should be at now; its lookahead is frames t+1..t+H.
Directives are padded with their last frame so the lookahead never runs off the end.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from mhc.env import observation_kernel, step_kernel
from mhc.env.actions import ActionMap, TorqueEstimate, action_array, checked_actions, env_list
from mhc.env.episode_queue import EpisodeQueue, ReadyEpisodes, draws_lazily, frame_mask, ready
from mhc.env.fused_step import FusedStep
from mhc.env.observations import LOOK_WIDTH, POSE_SIZE, look_block, lookahead_size, observation_of
from mhc.env.termination import detect_blowup, detect_fall
from mhc.episodes import EpisodeBatch
from mhc.layout import LAYOUT
from mhc.rewards import compute_energy_cost, compute_reward, compute_tracking_reward
from mhc.sim.pool import PhysicsPool
from mhc.sim.world import PhysicsConfig, frames_from_tensors, state_tensors


@dataclass(frozen=True)
class EnvConfig:
    """horizon: lookahead frames H; episode_length: directive frames L per episode; early_termination: end
    episodes on a fall; no_termination_fraction: share of envs (the last ones) that never end on a fall, for
    catch-up training; action_centre: "zero" or "mid" (see mhc.env.actions); episode_block: episodes drawn from
    the source at a time (at most num_envs from a source without draw; see mhc.env.episode_queue); head_frames:
    frames of a drawn episode's directive written when it starts (more than the horizon), chunk_frames: frames
    written at a time after that, as the episode reaches them (at N = 64 under random actions, heads of 32
    ran 2-3 % faster than 64, 24 and 16 1 % and 0 %: an episode that falls after ~18 steps reads ~28 frames);
    compiled: the action map, the post-physics work (after_physics) and the observations as numba loops
    (ActionMap.to_pd_targets_compiled, mhc.env.step_kernel, mhc.env.observation_kernel; the default), equal to the
    eager torch code (compiled=False, their reference) at float32 rounding, ~1.8x the env steps/s of an evaluation's
    32 envs: with the sampler's kernels ~45 s to compile on a machine's first use, ~1 s to load from numba's cache
    after that; fused_step: a compiled env whose physics is all in this process (workers = 1, the batched stable PD
    through PyBullet's C API) steps through one numba call of all of them (mhc.env.fused_step: the same outputs bit
    for bit, 1.08x the steps/s at N = 1); False: one call each (as over physics workers), for timing the parts."""

    horizon: int = 10
    episode_length: int = 300
    early_termination: bool = True
    no_termination_fraction: float = 0.0
    action_centre: str = "zero"
    episode_block: int = 32
    head_frames: int = 32
    chunk_frames: int = 64
    compiled: bool = True
    fused_step: bool = True
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

    def __post_init__(self):
        counts = {"horizon": self.horizon, "episode_length": self.episode_length, "episode_block": self.episode_block}
        for name, value in counts.items():
            if value < 1:
                raise ValueError(f"env {name} must be at least 1, got {value}")
        if not 0.0 <= self.no_termination_fraction <= 1.0:
            raise ValueError(f"env no_termination_fraction must be within [0, 1], got {self.no_termination_fraction}")
        if min(self.head_frames, self.chunk_frames) <= self.horizon:  # a step reads H frames past t, and writes one
            # chunk at most
            raise ValueError(f"env head_frames ({self.head_frames}) and chunk_frames ({self.chunk_frames}) must be "
                             f"more than the horizon ({self.horizon})")  # fmt: skip


# Top-ups (the next chunk of a drawn directive) also take the envs that would need theirs within this many steps,
# so that one call serves several. 32 was chosen when a call's cost was mostly its own (~0.6 ms for 1-2 envs);
# with the compiled frames and look blocks (stop 23) a call costs mostly its envs, and 32 took nearly every env
# still on its first frames, most of which fall before they read past them. Under random actions, top-ups took
# 0.059 ms a step at N = 16 with 8 ahead against 0.099 with 32 and 0.070 with none; at N = 64 0.25 with 8 against
# 0.39 with 32 and 0.33 with 16
TOP_UP_AHEAD = 8

# Between a sharded env's steps (prepare_ahead) the workers top up only the envs that a step within this many steps
# would need, a few at a time: all those within 32 steps (the in-step batch before stop 23) were ~23 envs, ~5 ms, a
# call at N = 64 under random actions, most of them for episodes that fall before reading it, and a call that long
# delayed the next step
GAP_TOP_UP_AHEAD = 8
GAP_TOP_UP_ENVS = 8


class BufferViews(NamedTuple):
    """numpy views of an env's buffers of the same names (HumanoidVecEnv)."""

    directive: np.ndarray
    look: np.ndarray
    mask: np.ndarray
    last_frame: np.ndarray
    written: np.ndarray
    t: np.ndarray
    terminate_on_fall: np.ndarray
    fallen_start: np.ndarray
    started: np.ndarray


STEP_FLOATS = step_kernel.FLOATS[1:]  # the info's: "tracking", "r_height", ..., "energy", "torque_l1"
STEP_FLAGS = ("fall", "timeout", "invalid", "fallen_start")
STEP_FLOAT_ROWS = step_kernel.FLOATS  # StepArrays.floats' rows: the reward, then STEP_FLOATS
STEP_FLAG_ROWS = ("fall", "invalid", "timeout", "done")  # StepArrays.flags' rows, as _after_physics writes them


class StepArrays(NamedTuple):
    """HumanoidVecEnv.step_arrays' outputs: obs (N, O) (of the new episode where one ended), final_obs (N, O)
    (before the auto-resets), frames (N, F), floats (8, N) (rows STEP_FLOAT_ROWS), flags (4, N) (rows
    STEP_FLAG_ROWS) and fallen_start (N,)."""

    obs: np.ndarray
    final_obs: np.ndarray
    frames: np.ndarray
    floats: np.ndarray
    flags: np.ndarray
    fallen_start: np.ndarray

    def write_final_obs(self, into: np.ndarray) -> None:
        """final_obs into `into` (N, O) only in the rows whose episode ended (elsewhere it is obs itself)."""
        ended = np.flatnonzero(self.flags[3])
        if len(ended):
            into[ended] = self.final_obs[ended]


def step_outputs(observation_size: int) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
    """Name -> (shape per env, dtype) of every tensor step returns: obs, reward, done and the info tensors."""
    per_env = {"obs": ((observation_size,), torch.float32), "reward": ((), torch.float32), "done": ((), torch.bool),
               "final_obs": ((observation_size,), torch.float32), "frames": ((LAYOUT.size,), torch.float32)}  # fmt: skip
    per_env.update({name: ((), torch.float32) for name in STEP_FLOATS})
    per_env.update({name: ((), torch.bool) for name in STEP_FLAGS})
    return per_env


def step_result(obs: torch.Tensor, floats: torch.Tensor, flags: torch.Tensor, final_obs: torch.Tensor,
                fallen_start: torch.Tensor, frames: torch.Tensor, blowups: int) -> tuple:  # fmt: skip
    """What step returns, from a step's tensors: floats (8, N) (rows STEP_FLOAT_ROWS) and flags (4, N) (rows
    STEP_FLAG_ROWS) handed out row by row as views (unbind: ~1.4 us a view after the physics, a tensor made from
    each numpy row ~2); the in-process and the sharded env's step both end here."""
    reward, *terms = floats.unbind()
    fall, invalid, timeout, done = flags.unbind()
    info = dict(zip(STEP_FLOATS, terms, strict=True))
    info.update({"fall": fall, "invalid": invalid, "timeout": timeout, "final_obs": final_obs,
                 "fallen_start": fallen_start, "frames": frames, "blowups": blowups})  # fmt: skip
    return obs, reward, done, info


def observation(frames, look, rows, t, horizon: int) -> torch.Tensor:
    """Observations (K, O) of envs `rows` (K,) at frames (K, F) and time t (K,), from every env's directive look
    blocks (N, L, LOOK_WIDTH): the pose, then the lookahead of frames t+1..t+H."""
    length, width = look.shape[1:]
    flat = (rows[:, None] * length + t[:, None] + torch.arange(1, horizon + 1)).view(-1)
    window = look.view(-1, width).index_select(0, flat).view(-1, horizon, width)  # one gather of whole rows
    return observation_of(frames, window)


def after_physics(state: tuple, contacts, directive, mask, look, t, action, prev_action, target_quat,
                  terminate_on_fall, torque_estimate: TorqueEstimate, horizon: int,
                  torque_l1: torch.Tensor | None = None) -> dict[str, torch.Tensor]:  # fmt: skip
    """Every env's work after the physics, as one pure function of tensors: frames of the state (FK), blow-ups,
    tracking terms, energy (from the applied |tau|_1 torque_l1 (N,) where the physics reports it, else the PD-law
    estimate), reward without style, falls, and the observations. state: state_tensors of the pool's state; t:
    each env's time after the step. The compiled env computes the same in numba (mhc.env.step_kernel and
    mhc.env.observation_kernel); this is the eager env's, and their reference."""
    rows = torch.arange(t.shape[0])
    target, given = directive[rows, t], mask[rows, t]
    frames = frames_from_tensors(*state)
    invalid = detect_blowup(frames)
    frames = torch.where(invalid[:, None], target, frames)  # keep NaN out of every kernel below; reset, dropped
    tracking = compute_tracking_reward(frames, target, given)
    torque = torque_estimate(target_quat, state[4], state[5]) if torque_l1 is None else torque_l1
    torque = torch.where(invalid, 0.0, torque)  # a blown-up env's torques are not trained on either
    energy = compute_energy_cost(action, prev_action, torque)
    return {
        "frames": frames, "obs": observation(frames, look, rows, t, horizon),
        "reward": compute_reward(tracking.total, torch.zeros_like(energy), energy),
        "tracking": tracking.total, "r_height": tracking.height, "r_orientation": tracking.orientation,
        "r_velocity": tracking.velocity, "r_joints": tracking.joints, "energy": energy, "torque_l1": torque,
        "fall": detect_fall(frames, target, given, contacts) & terminate_on_fall, "invalid": invalid,
    }  # fmt: skip


class HumanoidVecEnv:
    """num_envs humanoids over `workers` physics processes (the env logic stays in this process; see
    mhc.env.sharded for whole envs in workers); episodes come from `source.sample(k)` (anything returning an
    EpisodeBatch), or from `source.draw(k)` and `source.frames` where the source has them (an EpisodeSampler):
    then each directive is written chunk_frames at a time as its episode gets there (see mhc.env.episode_queue)."""

    def __init__(self, num_envs: int, source, config: EnvConfig = EnvConfig(), workers: int = 1):
        if num_envs < 1:
            raise ValueError(f"an env needs at least 1 humanoid, got num_envs {num_envs}")
        self.num_envs, self.source, self.config = num_envs, source, config
        # a drawn block writes only its directives' first frames; a sampled one whole directives, so a block of
        # those is kept to the envs' count (32 whole directives for 1 env would write 32x what a reset uses)
        block = config.episode_block if draws_lazily(source) else min(config.episode_block, num_envs)
        self.queue = EpisodeQueue(source, block)
        self.pool = PhysicsPool(num_envs, workers, config.physics)
        self.actions = ActionMap(config.action_centre)
        self.torque = TorqueEstimate(config.physics.gain_scale)
        n, length = num_envs, config.episode_length + config.horizon
        self.directive = torch.zeros(n, length, LAYOUT.size)
        self.mask = torch.zeros(n, length, LAYOUT.size, dtype=torch.bool)
        self.look = torch.zeros(n, length, LOOK_WIDTH)  # look_block of each directive frame, for observations
        self.last_frame = torch.zeros(n, dtype=torch.long)  # index of each directive's real last frame
        self.written = torch.zeros(n, dtype=torch.long)  # directive frames written so far (padding included)
        self.recipes: list = [None] * n  # a drawn episode's recipe, while frames of it are still to be written
        self.t = torch.zeros(n, dtype=torch.long)
        # every env's current pose and last (clipped) actions, as the arrays each step replaces (the frames and
        # prev_action properties view them): two tensors made each step cost ~5 us at N = 1 after the physics
        self._frames, self._prev_action = np.zeros((n, LAYOUT.size), np.float32), np.zeros((n, 28), np.float32)
        self.terminate_on_fall = torch.full((n,), config.early_termination)
        keep = int(round(n * config.no_termination_fraction))
        if keep:
            self.terminate_on_fall[n - keep :] = False
        self.fallen_start = torch.zeros(n, dtype=torch.bool)
        self.started = torch.zeros(n, dtype=torch.bool)  # envs given an episode; step needs them all
        self._all_started = False
        self.blowups = 0
        self.observation_size = self.observation_size_for(config)
        # numpy views of the buffers that are only ever written in place, made once: the compiled post-physics kernel
        # reads them (converted every step they were ~15 us of its ~70 at N = 16), and episode starts and top-ups
        # write rows through them (a numpy row write costs ~1 us, a torch index_put ~5-8)
        self._views = BufferViews(*(getattr(self, name).numpy() for name in BufferViews._fields))
        self._all_rows = np.arange(num_envs)
        fusable = config.compiled and config.fused_step and self.pool.step_call() is not None
        self._fused = None
        if fusable:
            self._fused = FusedStep(self.actions, self.pool, self._views, config.horizon, self.observation_size)

    @staticmethod
    def observation_size_for(config: EnvConfig) -> int:
        """Length of one observation under a config."""
        return POSE_SIZE + lookahead_size(config.horizon)

    @property
    def frames(self) -> torch.Tensor:
        """(N, F) every env's current pose in the layout (a view of this step's array; the next step makes another)."""
        return torch.from_numpy(self._frames)

    @property
    def prev_action(self) -> torch.Tensor:
        """(N, 28) the actions of the last step, clipped (zero after a reset); a view, as frames is."""
        return torch.from_numpy(self._prev_action)

    # -- episodes -------------------------------------------------------------------------------------------

    def reset(self) -> torch.Tensor:
        """Start a new episode in every env, with episodes drawn afresh from the source; returns the
        observations (N, O)."""
        self.queue.flush()
        return torch.from_numpy(self._start_next(self._all_rows))

    def _start_next(self, rows: np.ndarray) -> np.ndarray:
        """Start the queue's next episodes in envs rows (K,); returns their first observations (K, O)."""
        start = 0
        for chunk in self.queue.take(len(rows)):
            self._start_ready(rows[start : start + len(chunk)], chunk)
            start += len(chunk)
        if not self.config.compiled:
            return self.observe(rows).numpy()
        # the kernel without observe's checks and tensors (rows are this env's): ~50 us less a reset at N = 1
        obs = np.empty((len(rows), self.observation_size), np.float32)
        observation_kernel.observe_of_arrays(self._frames[rows], self._views.look, rows, self._views.t,
                                             self.config.horizon, obs)  # fmt: skip
        return obs

    def start_episodes(self, env_ids: torch.Tensor, episodes: EpisodeBatch) -> None:
        """Put episodes (K of them) into envs env_ids (K,): directive, mask, initial state, t = 0."""
        self._start_ready(env_ids.numpy(), ready(episodes))

    def _start_ready(self, rows: np.ndarray, chunk: ReadyEpisodes) -> None:
        """Start the chunk's episodes in envs rows (K,), written through numpy views: a torch index_put of a few
        rows cost ~20-50 us here after the physics."""
        episodes, length, views = chunk.episodes, chunk.length, self._views
        if length > self.config.episode_length:
            raise ValueError(f"directive of {length} frames is longer than episode_length {self.config.episode_length}")
        views.last_frame[rows], views.t[rows] = length - 1, 0
        views.fallen_start[rows], views.started[rows] = episodes.fallen.numpy(), True
        if chunk.drawn:
            for i, recipe in zip(rows.tolist(), episodes.recipes, strict=True):
                self.recipes[i] = recipe
            self._write_frames(rows, 0, min(self.config.head_frames, length), episodes.mask.numpy(), length)
        else:
            for i in rows.tolist():
                self.recipes[i] = None
            self._put_frames(rows, 0, chunk.directive, chunk.look, frame_mask(episodes), length)
        # prev_action and frames are replaced each step, so they have no lasting views; frames, which the last step
        # handed out as info["frames"] (not a copy), is written in a copy
        self._prev_action[rows] = 0.0
        frames = self._frames.copy()
        frames[rows] = episodes.init.numpy()
        self._frames = frames
        self.pool.reset(rows, chunk.init_state)

    def _write_ahead(self, env_ids: np.ndarray) -> None:
        """Write the next chunk_frames frames of drawn directives (and the padding after a directive's last
        frame); envs at the same point share one call to the source."""
        groups: dict[int, list[int]] = {}
        written, last_frame, mask = self._views.written, self._views.last_frame, self._views.mask
        for i in env_ids.tolist():
            groups.setdefault(int(written[i]), []).append(i)
        for lo, rows in groups.items():
            length = int(last_frame[rows[0]]) + 1  # drawn episodes of one source share their length
            rows = np.asarray(rows)
            self._write_frames(rows, lo, min(length, lo + self.config.chunk_frames), mask[rows, 0], length)

    def _write_frames(self, rows: np.ndarray, lo: int, hi: int, mask: np.ndarray, length: int) -> None:
        """Directive frames lo..hi-1 of the drawn episodes in envs rows (K,), under their masks (K, F), written
        straight into the buffers with their masks and look blocks; a directive that ends with them (of `length`
        frames) padded with its last frame."""
        views = self._views
        self.source.write_frames([self.recipes[i] for i in rows.tolist()], lo, hi, views.directive, rows)
        views.mask[rows, lo:hi] = mask[:, None]
        observation_kernel.write_look_blocks(views.directive, mask[:, None], rows, lo, hi, views.look)
        self._written(rows, hi, length)

    def _due_within(self, steps: int) -> np.ndarray:
        """(N,) bool: envs whose directive has frames still to write that a step within `steps` would read."""
        views = self._views
        return (views.t + (self.config.horizon + steps) >= views.written) & (views.written < views.directive.shape[1])

    def prepare_ahead(self, more: Callable[[], bool] | None = None) -> None:
        """Work later steps would do, done now in pieces, with the same results: the next chunk of the directives
        that a step within GAP_TOP_UP_AHEAD would read (most urgent first, GAP_TOP_UP_ENVS envs a piece), then
        pieces of the queue's next block of episodes, for as long as more() is true (checked before each piece;
        all of it when more is None). A sharded env's workers run it between steps, while the caller copies their
        outputs and computes the next actions, instead of inside a step that the other workers then wait for,
        and stop when the next step comes."""
        due, views = np.flatnonzero(self._due_within(GAP_TOP_UP_AHEAD)), self._views
        due = due[np.argsort((views.written - views.t)[due], kind="stable")]
        for start in range(0, len(due), GAP_TOP_UP_ENVS):
            if more is not None and not more():
                return
            self._write_ahead(due[start : start + GAP_TOP_UP_ENVS])
        self.queue.prefetch(more)

    def _put_frames(self, rows: np.ndarray, lo: int, frames: torch.Tensor, look: torch.Tensor, mask: torch.Tensor,
                    length: int) -> None:  # fmt: skip
        """Directive frames lo.. (K, W, F) of envs `rows`, their look blocks and masks (that broadcast against
        them) into the buffers; a directive that ends with them (of `length` frames) padded with its last frame."""
        hi, views = lo + frames.shape[1], self._views
        views.directive[rows, lo:hi], views.look[rows, lo:hi] = frames.numpy(), look.numpy()
        views.mask[rows, lo:hi] = mask.numpy()
        self._written(rows, hi, length)

    def _written(self, rows: np.ndarray, hi: int, length: int) -> None:
        """Envs rows have their directives written up to frame hi; one that ends there (of `length` frames) is
        padded with its last frame and has nothing left to write. Masks are written with their frames, not whole:
        at N = 64 under random actions a drawn episode reads ~28 of its 310 frames."""
        views = self._views
        if hi == length:
            for name in ("directive", "look", "mask"):
                buffer = getattr(views, name)
                buffer[rows, hi:] = buffer[rows, hi - 1 : hi]
            for i in rows.tolist():
                self.recipes[i] = None
            hi = views.directive.shape[1]
        views.written[rows] = hi

    # -- stepping -------------------------------------------------------------------------------------------

    def step(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """Advance every env one control step with actions (N, 28) in [-1, 1] (clipped to it; another shape or a
        non-finite value is a ValueError).

        Returns observations (N, O) (of the new episode where one ended), rewards (N,) without the style term,
        done (N,) bool, and info: per-term rewards, "fall", "timeout", "invalid" (blown up: reset, and not to be
        trained on), "final_obs" and "frames" (the observation and the frames before an auto-reset), the
        running "blowups" count."""
        _, floats, flags, obs, ended = self._advance(action)
        frames = self.frames  # the step's own tensor: a reset writes a copy of the buffer
        # the buffer's fallen_start, copied before a reset writes it (through numpy: a torch clone took ~6 us at N = 1)
        final_obs, fallen_start = torch.from_numpy(obs), torch.from_numpy(self._views.fallen_start.copy())
        obs = self._auto_reset(obs, flags, ended)
        obs = final_obs if ended == 0 else torch.from_numpy(obs)
        return step_result(obs, torch.from_numpy(floats), torch.from_numpy(flags), final_obs, fallen_start, frames,
                           self.blowups)  # fmt: skip

    def step_arrays(self, action) -> StepArrays:
        """step's outputs as the numpy arrays it wraps, new each step (for a caller that copies them elsewhere, a
        sharded env's shard: each tensor made after the physics cost ~2 us at N = 1)."""
        frames, floats, flags, obs, ended = self._advance(action)
        final_obs, fallen_start = obs, self._views.fallen_start.copy()
        return StepArrays(self._auto_reset(obs, flags, ended), final_obs, frames, floats, flags, fallen_start)

    def collect(self, obs: torch.Tensor, policy, inputs: torch.Tensor):
        """inputs.shape[0] control steps of every env from its current observations obs (N, O) (the last step's
        or reset's), each step's actions policy(obs, inputs[t]); returns a mhc.env.collect.Trajectory. The same
        as that many step calls with those actions."""
        from mhc.env import collect  # it imports this module's row names

        shapes = collect.rollout_shapes(obs, inputs, self.num_envs, self.observation_size)
        arrays = {name: np.empty(shape, dtype) for name, (shape, dtype) in shapes.items()}
        arrays["obs"][0], arrays["inputs"][:] = obs.numpy(), inputs.numpy()
        collect.run_rollout(self, policy, arrays)
        return collect.trajectory_from(arrays, copy=False)

    def _advance(self, action) -> tuple[np.ndarray, ...]:
        """The step up to its auto-resets: what _after_physics returns, with frames and the clipped actions kept
        as the env's frames and prev_action."""
        if not self._all_started:
            self._require_started()
        if self._fused is not None:
            clipped, frames, floats, flags, obs, ended = self._step_fused(action)
        else:
            if self.config.compiled:
                clipped, target_quat, targets = self.actions.to_pd_targets_compiled(action_array(action, self.num_envs))
            else:
                clipped = checked_actions(action, self.num_envs).clamp(-1.0, 1.0)
                target_quat, targets = self.actions.to_pd_targets(clipped)
                targets = targets.double().numpy()
                self._views.t[:] += 1  # the compiled step's post-physics kernel advances the clock itself
            self.pool.step(targets)
            # the step's bookkeeping in numpy and numba: after the physics has evicted their code from the caches,
            # torch's small operations ran ~3x slower
            frames, floats, flags, obs, ended = self._after_physics(clipped, target_quat)
            clipped = clipped.numpy()
        self._frames, self._prev_action = frames, clipped
        return frames, floats, flags, obs, ended

    def _auto_reset(self, obs: np.ndarray, flags: np.ndarray, ended: int) -> np.ndarray:
        """The observations (N, O) with the next episode's first in the rows of the envs done (a copy where any
        is), those envs reset."""
        if not ended:
            return obs
        ids = np.flatnonzero(flags[3])
        self.blowups += int(flags[1].sum())
        obs = obs.copy()
        obs[ids] = self._start_next(ids)
        return obs

    def _step_fused(self, action) -> tuple[np.ndarray, ...]:
        """The physics and everything after it as the fused step does them (one call; the top-up, where due, and the
        observations after it here); returns the clipped actions and what _after_physics returns."""
        clipped, frames, floats, flags, obs, ended, due = self._fused(action_array(action, self.num_envs),
                                                                      self._prev_action)  # fmt: skip
        if due:
            self._top_up()
            observation_kernel.observe_of_arrays(frames, self._views.look, self._all_rows, self._views.t,
                                                 self.config.horizon, obs)  # fmt: skip
        return clipped, frames, floats, flags, obs, int(ended)

    def _after_physics(self, action: torch.Tensor, target_quat: torch.Tensor) -> tuple[np.ndarray, ...]:
        """after_physics of the pool's new state (in numba when the config asks for compiled kernels, reading the
        pool's arrays as they are), with the directives' frames that the observations read written first: frames
        (N, F), the FLOATS (8, N), the end flags (4, N) (fall, invalid, timeout: the directive's end, not in a fall
        or a blow-up; done: any), observations (N, O) and how many envs are done."""
        pool, views = self.pool, self._views
        flags = np.empty((4, self.num_envs), np.bool_)
        if not self.config.compiled:
            if self._due_within(0).any():
                self._top_up()
            applied = torch.from_numpy(pool.torque_l1).float() if pool.reports_torques else None
            out = after_physics(state_tensors(pool.state), torch.from_numpy(pool.contacts.copy()), self.directive,
                                self.mask, self.look, self.t, action, self.prev_action, target_quat,
                                self.terminate_on_fall, self.torque, self.config.horizon, applied)  # fmt: skip
            flags[0], flags[1], end = out["fall"].numpy(), out["invalid"].numpy(), views.t >= views.last_frame
            flags[2], flags[3] = end & ~flags[0] & ~flags[1], end | flags[0] | flags[1]
            floats = np.stack([out[name].numpy() for name in step_kernel.FLOATS])
            return out["frames"].numpy(), floats, flags, out["obs"].numpy(), int(flags[3].sum())
        state = pool.state.arrays()
        if pool.reports_torques:
            torque = pool.torque_l1
        else:
            torque = self.torque(target_quat, *(torch.from_numpy(x).float() for x in state[4:])).numpy()
        # the kernels' unchecked entries: every array here is one of this env's, of the sizes it was built with.
        # The post-physics kernel reads each env's frame t, which is always written (a step's top-up writes the
        # frames up to t + horizon), so the top-up of the observations' frames t + 1..t + horizon comes after it
        frames, floats = step_kernel.after_physics_arrays((*state, pool.contacts, views.directive, views.mask, views.t,
                                                           action.numpy(), self._prev_action,
                                                           views.terminate_on_fall, torque), flags, True)  # fmt: skip
        ended, due = step_kernel.episode_ends(views.t, views.last_frame, views.written, views.directive.shape[1],
                                              self.config.horizon, flags)  # fmt: skip
        if due:
            self._top_up()
        obs = np.empty((self.num_envs, self.observation_size), np.float32)
        observation_kernel.observe_of_arrays(frames, views.look, self._all_rows, views.t, self.config.horizon, obs)
        return frames, floats, flags, obs, ended

    def _top_up(self) -> None:
        """Where frames t..t+H are read that are not yet written (the caller has found some), write them, and with
        them those of the envs that would need theirs within TOP_UP_AHEAD steps."""
        self._write_ahead(np.flatnonzero(self._due_within(TOP_UP_AHEAD)))

    def _require_started(self) -> None:
        """A RuntimeError naming the envs that have no episode yet (step before reset)."""
        waiting = torch.nonzero(~self.started).squeeze(1).tolist()
        if waiting:
            raise RuntimeError(f"{env_list(waiting)} {'has' if len(waiting) == 1 else 'have'} no episode yet: call "
                               f"reset() (or start_episodes) before step()")  # fmt: skip
        self._all_started = True

    def observe(self, env_ids: torch.Tensor | np.ndarray | None = None) -> torch.Tensor:
        """Observations (K, O) of some envs (all by default): pose, then the directive's lookahead; a compiled env's
        from its observation kernel, as its steps' are."""
        rows = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int64)
        if self.config.compiled:
            frames = torch.from_numpy(self._frames[rows])
            return observation_kernel.observe(frames, self.look, self.t, self.config.horizon, rows=rows)
        ids = torch.from_numpy(rows)
        return observation(self.frames[ids], self.look, ids, self.t[ids], self.config.horizon)

    # -- snapshots (exact resume) --------------------------------------------------------------------------

    _BUFFERS = ("directive", "mask", "written", "last_frame", "t", "frames", "prev_action", "terminate_on_fall",
                "fallen_start")

    def state_dict(self, scratch_prefix: str) -> dict:
        """Everything needed to continue exactly: env buffers, the episode source's RNG state, and each physics
        world's full state. The worlds are restored from that snapshot at once, so a run that continues and one
        resumed from the snapshot step through the same physics state bit for bit."""
        paths = self.pool.save_snapshot(scratch_prefix)
        self.pool.restore_snapshot(scratch_prefix)
        physics = [Path(path).read_bytes() for path in paths]
        for path in paths:
            Path(path).unlink()
        state = {name: getattr(self, name).clone() for name in self._BUFFERS}
        return {**state, "blowups": self.blowups, "physics": physics, "episodes": self.queue.state_dict(),
                "recipes": list(self.recipes)}  # fmt: skip

    def load_state_dict(self, state: dict, scratch_prefix: str) -> None:
        """Restore a state_dict of an env with the same num_envs, workers and config."""
        if "written" not in state:  # a snapshot from before drawn episodes: every directive written whole
            state = {**state, "written": torch.full_like(self.written, self.directive.shape[1]),
                     "recipes": [None] * self.num_envs}  # fmt: skip
        self._frames = self._frames.copy()  # the last step handed this one out as info["frames"]
        for name in self._BUFFERS:
            if getattr(self, name).shape != state[name].shape:
                raise ValueError(f"env {name} {tuple(state[name].shape)} does not fit this env's "
                                 f"{tuple(getattr(self, name).shape)}")  # fmt: skip
            getattr(self, name).copy_(state[name])
        self.look.copy_(look_block(self.directive, self.mask))  # derived, so not in the snapshot
        if len(state["recipes"]) != self.num_envs:
            raise ValueError(f"snapshot of {len(state['recipes'])} env recipes, this env has {self.num_envs} envs")
        self.recipes = list(state["recipes"])
        if len(state["physics"]) != len(self.pool.rows):
            raise ValueError(f"snapshot of {len(state['physics'])} physics workers, this env has {len(self.pool.rows)}")
        for path, data in zip(self.pool.snapshot_paths(scratch_prefix), state["physics"], strict=True):
            Path(path).write_bytes(data)
        self.pool.restore_snapshot(scratch_prefix)
        for path in self.pool.snapshot_paths(scratch_prefix):
            Path(path).unlink()
        self.blowups = int(state["blowups"])
        self.started[:] = True  # a snapshot is of a stepping env
        if "episodes" in state:
            self.queue.load_state_dict(state["episodes"])
        elif state.get("source") is not None:  # a snapshot from before the queue: the source's state alone
            self.queue.load_state_dict({"source": state["source"], "used": None})

    def close(self) -> None:
        """Stop the physics workers."""
        self.pool.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
