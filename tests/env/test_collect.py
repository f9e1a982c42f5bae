"""collect: a rollout an env runs itself equals the same actions given step by step, in process and in a sharded
env's shards (the policy pickled to the worker), and bad inputs or a failing policy are one clear error."""

from __future__ import annotations

import os

import pytest
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.collect import GivenActions
from mhc.env.sharded import ShardedVecEnv
from mhc.env.vec_env import STEP_FLAG_ROWS, STEP_FLOAT_ROWS, EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler, shard_seeds
from mhc.ipc import WorkerError

CONFIG = EnvConfig(episode_length=120)
STEPS = 30


def _samplers(dataset, count: int) -> list[EpisodeSampler]:
    mplus = MPlus(dataset, build_pairs(dataset, 8, seed=0))
    return [EpisodeSampler(mplus, 120, (60, 90), p_fallen=0.0, seed=s) for s in shard_seeds(5, count)]


class _Feedback:
    """Actions that depend on the observations (so each shard must run it on its own envs' rows) and on state
    that only a pickled copy carries to a worker."""

    def __init__(self, gain: float):
        self.gain = gain

    def __call__(self, obs: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.gain * obs[:, 3:31]) * 0.5 + 0.6 * inputs


class _FailsInAWorker:
    """A policy that breaks on its fifth call in any process but the one that made it."""

    def __init__(self):
        self.calls, self.maker = 0, os.getpid()

    def __call__(self, obs: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        if self.calls == 5 and os.getpid() != self.maker:
            raise RuntimeError("the policy broke")
        return inputs


def _inputs(steps: int, n: int) -> torch.Tensor:
    return torch.rand(steps, n, 28, generator=torch.Generator().manual_seed(3)) * 2 - 1


def _stepped(envs: list, obs: torch.Tensor, policy, inputs: torch.Tensor) -> dict[str, torch.Tensor]:
    """The rollout by hand: each env (a share of the rows, in order) stepped with policy's actions of its rows."""
    sizes = [env.num_envs for env in envs]
    got = {"obs": [obs], "actions": [], "final_obs": [], **{row: [] for row in (*STEP_FLOAT_ROWS, *STEP_FLAG_ROWS)}}
    for t in range(inputs.shape[0]):
        parts = []
        for env, rows, given in zip(envs, obs.split(sizes), inputs[t].split(sizes), strict=True):
            action = policy(rows, given)
            parts.append((action, env.step(action)))
        got["actions"].append(torch.cat([action for action, _ in parts]))
        obs = torch.cat([out[0] for _, out in parts])
        got["obs"].append(obs)
        got["reward"].append(torch.cat([out[1] for _, out in parts]))
        got["done"].append(torch.cat([out[2] for _, out in parts]))
        for name in ("final_obs", *STEP_FLOAT_ROWS[1:], *STEP_FLAG_ROWS[:3]):
            got[name].append(torch.cat([out[3][name] for _, out in parts]))
    return {name: torch.stack(values) for name, values in got.items()}


def _assert_same(trajectory, expected: dict[str, torch.Tensor]) -> None:
    assert torch.equal(trajectory.obs, expected["obs"])
    assert torch.equal(trajectory.actions, expected["actions"])
    for name in (*STEP_FLOAT_ROWS, *STEP_FLAG_ROWS):
        assert torch.equal(trajectory.row(name), expected[name]), name
    for t in range(trajectory.actions.shape[0]):
        assert torch.equal(trajectory.final_obs(t), expected["final_obs"][t]), t
        assert trajectory.info(t)["tracking"].equal(expected["tracking"][t])
    assert int(expected["done"].sum()) >= 2  # episodes ended mid-rollout: final_obs and the resets were exercised
    assert not torch.equal(expected["final_obs"], expected["obs"][1:])


def test_collect_equals_the_same_actions_stepped_one_by_one(deepmimic_dataset):
    inputs, policy = _inputs(STEPS, 4), _Feedback(0.7)
    collecting, stepping = (HumanoidVecEnv(4, _samplers(deepmimic_dataset, 1)[0], CONFIG) for _ in range(2))
    try:
        obs = collecting.reset()
        assert torch.equal(obs, stepping.reset())
        trajectory = collecting.collect(obs, policy, inputs)
        _assert_same(trajectory, _stepped([stepping], obs, policy, inputs))
        # the env goes on from where its rollout left it
        assert torch.equal(collecting.step(inputs[0])[0], stepping.step(inputs[0])[0])
    finally:
        collecting.close()
        stepping.close()


@pytest.mark.parametrize("caller_shard", [True, False])
def test_a_sharded_collect_equals_its_shards_stepped_in_process(deepmimic_dataset, caller_shard):
    """Two shards of 3 envs: each runs the policy on its own rows, the worker's a pickled copy."""
    inputs, policy = _inputs(STEPS, 6), _Feedback(0.7)
    shards = [HumanoidVecEnv(3, sampler, CONFIG) for sampler in _samplers(deepmimic_dataset, 2)]
    try:
        with ShardedVecEnv(6, _samplers(deepmimic_dataset, 2), CONFIG, caller_shard) as sharded:
            obs = sharded.reset()
            assert torch.equal(obs, torch.cat([env.reset() for env in shards]))
            first = sharded.collect(obs, policy, inputs[:10])
            second = sharded.collect(first.obs[-1], policy, inputs[10:])  # the same block, written again
            expected = _stepped(shards, obs, policy, inputs)
            assert torch.equal(first.obs[-1], second.obs[0])
            _assert_same(_joined(first, second), expected)
            short = sharded.collect(second.obs[-1], GivenActions(), inputs[:3])  # another shape: a new block
            assert torch.equal(short.obs[1:], _stepped(shards, second.obs[-1], GivenActions(), inputs[:3])["obs"][1:])
    finally:
        for env in shards:
            env.close()


def _joined(a, b):
    """Two consecutive trajectories as one (their ended observations in step order)."""
    return type(a)(torch.cat([a.obs, b.obs[1:]]), torch.cat([a.actions, b.actions]), torch.cat([a.floats, b.floats]),
                   torch.cat([a.flags, b.flags]), torch.cat([a.ended_obs, b.ended_obs]))  # fmt: skip


def test_collect_refuses_bad_inputs_and_names_a_worker_whose_policy_fails(deepmimic_dataset):
    with ShardedVecEnv(2, _samplers(deepmimic_dataset, 2), CONFIG) as sharded:
        obs = sharded.reset()
        with pytest.raises(ValueError, match=r"policy inputs of shape \(5, 3, 28\), expected \(steps >= 1, 2"):
            sharded.collect(obs, GivenActions(), torch.zeros(5, 3, 28))
        with pytest.raises(ValueError, match=r"rollout observations of shape \(2, 7\)"):
            sharded.collect(obs[:, :7], GivenActions(), torch.zeros(5, 2, 28))
        nan = torch.zeros(5, 2, 28)
        nan[2, 1, 4] = float("nan")
        with pytest.raises(ValueError, match="NaN or inf"):
            sharded.collect(obs, GivenActions(), nan)
        with pytest.raises(WorkerError, match="env shard 1 failed: RuntimeError: the policy broke"):
            sharded.collect(obs, _FailsInAWorker(), torch.zeros(8, 2, 28))
        with pytest.raises(WorkerError, match="env shard 0 failed: ValueError: .*(NaN|finite)"):
            sharded.collect(obs, _Feedback(float("nan")), torch.zeros(4, 2, 28))
