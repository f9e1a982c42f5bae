"""Rollouts an env runs itself: `steps` control steps of every env with the actions of a policy, in one call.

A policy is a picklable callable policy(obs (n, O), inputs (n, ...)) -> actions (n, 28), where inputs are its
per-step, per-env numbers drawn by the caller beforehand (a trainer's action noise, a benchmark's random
actions), so the rollout is the same wherever it runs. In a sharded env each shard runs the policy on its own
envs in its own process: its steps need no exchange with the caller between them, where step() has the caller
and every worker meet twice a control step (see docs/architecture.md for what that cost at 2 x 1 envs).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from mhc.env.vec_env import STEP_FLAG_ROWS, STEP_FLOAT_ROWS

_BY_ENV_AXIS = {"obs": 1, "actions": 1, "final_obs": 1, "inputs": 1, "floats": 2, "flags": 2}  # the env axis


class Trajectory(NamedTuple):
    """A rollout of T steps of N envs: obs (T + 1, N, O) (obs[0] the given ones, obs[t + 1] those after step t:
    of the new episode where one ended), actions (T, N, 28) (the policy's, before the env clips them), floats
    (T, 8, N) and flags (T, 4, N) (each step's rows STEP_FLOAT_ROWS and STEP_FLAG_ROWS, as StepArrays), and
    ended_obs (K, O): the last observations of the K episodes that ended, in step then env order (final_obs(t)
    puts them in place; a whole (T, N, O) of them took 25 ms at 32 x 128 envs, a tenth of a rollout's env time)."""

    obs: torch.Tensor
    actions: torch.Tensor
    floats: torch.Tensor
    flags: torch.Tensor
    ended_obs: torch.Tensor

    def final_obs(self, t: int) -> torch.Tensor:
        """(N, O) step t's observations before its auto-resets: obs[t + 1], but a new tensor with the ended
        episodes' last observations where any ended."""
        done = self.flags[:, 3]
        ids = torch.nonzero(done[t]).squeeze(1)
        if not len(ids):
            return self.obs[t + 1]
        start = int(done[:t].sum())
        final = self.obs[t + 1].clone()
        final[ids] = self.ended_obs[start : start + len(ids)]
        return final

    def row(self, name: str) -> torch.Tensor:
        """(T, N) every step's row `name` of STEP_FLOAT_ROWS or STEP_FLAG_ROWS."""
        if name in STEP_FLOAT_ROWS:
            return self.floats[:, STEP_FLOAT_ROWS.index(name)]
        return self.flags[:, STEP_FLAG_ROWS.index(name)]

    def info(self, t: int) -> dict[str, torch.Tensor]:
        """Step t's per-env rows by name: those of STEP_FLOAT_ROWS and STEP_FLAG_ROWS, and final_obs."""
        rows = dict(zip(STEP_FLOAT_ROWS, self.floats[t].unbind(), strict=True))
        rows.update(zip(STEP_FLAG_ROWS, self.flags[t].unbind(), strict=True))
        rows["final_obs"] = self.final_obs(t)
        return rows


class GivenActions:
    """The policy that plays its inputs as the actions (open-loop actions, a benchmark's random ones)."""

    def __call__(self, obs: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        return inputs


def rollout_shapes(obs: torch.Tensor, inputs: torch.Tensor, num_envs: int, obs_size: int) -> dict:
    """Name -> (shape, numpy dtype) of the arrays of a rollout from obs with inputs: a Trajectory's, and the
    policy's inputs (T, N, ...); a ValueError unless obs is (N, O) and inputs (T, N, ...) with T >= 1, both
    finite."""
    _check_rollout_inputs(obs, inputs, num_envs, obs_size)
    steps, input_shape = inputs.shape[0], tuple(inputs.shape[2:])
    return {
        "obs": ((steps + 1, num_envs, obs_size), np.float32), "actions": ((steps, num_envs, 28), np.float32),
        "floats": ((steps, len(STEP_FLOAT_ROWS), num_envs), np.float32),
        "flags": ((steps, len(STEP_FLAG_ROWS), num_envs), np.bool_),
        "final_obs": ((steps, num_envs, obs_size), np.float32),
        "inputs": ((steps, num_envs, *input_shape), np.float32),
    }  # fmt: skip


def env_rows(arrays: dict[str, np.ndarray], rows: slice) -> dict[str, np.ndarray]:
    """Views of envs `rows` of a rollout's arrays (a shard's share)."""
    return {name: array[(slice(None),) * _BY_ENV_AXIS[name] + (rows,)] for name, array in arrays.items()}


def _check_rollout_inputs(obs: torch.Tensor, inputs: torch.Tensor, num_envs: int, obs_size: int) -> None:
    if tuple(obs.shape) != (num_envs, obs_size):
        raise ValueError(f"rollout observations of shape {tuple(obs.shape)}, expected ({num_envs}, {obs_size})")
    if inputs.dim() < 2 or inputs.shape[0] < 1 or inputs.shape[1] != num_envs:
        raise ValueError(f"policy inputs of shape {tuple(inputs.shape)}, expected (steps >= 1, {num_envs}, ...)")
    if not (torch.isfinite(obs).all() and torch.isfinite(inputs).all()):
        raise ValueError("rollout observations or policy inputs hold NaN or inf")


def run_rollout(env, policy, arrays: dict[str, np.ndarray]) -> None:
    """Step env (a HumanoidVecEnv) through arrays' steps with policy's actions, from the observations in
    arrays["obs"][0]; writes every other array but the inputs. final_obs is written only where an episode
    ended (see trajectory_from)."""
    obs, inputs, actions = arrays["obs"], arrays["inputs"], arrays["actions"]
    floats, flags, final_obs = arrays["floats"], arrays["flags"], arrays["final_obs"]
    for t in range(inputs.shape[0]):
        actions[t] = policy(torch.from_numpy(obs[t]), torch.from_numpy(inputs[t]))
        out = env.step_arrays(actions[t])
        obs[t + 1], floats[t], flags[t] = out.obs, out.floats, out.flags
        out.write_final_obs(final_obs[t])


def trajectory_from(arrays: dict[str, np.ndarray], copy: bool) -> Trajectory:
    """The Trajectory of a rollout's arrays (copied out of them with copy: a shared block's, which the next
    rollout writes)."""
    take = np.copy if copy else np.asarray
    ended_obs = arrays["final_obs"][arrays["flags"][:, 3]]  # a gather: a new array either way
    return Trajectory(*(torch.from_numpy(take(arrays[name])) for name in ("obs", "actions", "floats", "flags")),
                      torch.from_numpy(ended_obs))  # fmt: skip
