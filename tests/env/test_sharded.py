"""ShardedVecEnv: whole envs in worker processes agree bit for bit with the same envs in this process, resume
exactly from a state_dict, and report a worker's failure, or its death, as one clear error."""

from __future__ import annotations

import os
import re
import signal

import pytest
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.sharded import ShardedVecEnv
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv, step_outputs
from mhc.episodes import EpisodeSampler, shard_seeds
from mhc.ipc import WorkerError

CONFIG = EnvConfig(episode_length=120)


def _samplers(dataset, count: int) -> list[EpisodeSampler]:
    mplus = MPlus(dataset, build_pairs(dataset, 8, seed=0))
    return [EpisodeSampler(mplus, 120, (60, 90), p_fallen=0.0, seed=s) for s in shard_seeds(5, count)]


class _FramesFailAfterHead(EpisodeSampler):
    """A sampler whose directives cannot be written past their first frames (a source broken mid-run)."""

    def write_frames(self, recipes: list, lo: int, hi: int, directive, rows) -> None:
        if lo > 0:
            raise OSError(f"frames {lo}..{hi} unreadable")
        super().write_frames(recipes, lo, hi, directive, rows)


def _actions(steps: int, n: int) -> list[torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    return [torch.rand(n, 28, generator=generator) * 2 - 1 for _ in range(steps)]


def _outputs(step_result) -> dict[str, torch.Tensor]:
    obs, reward, done, info = step_result
    return {"obs": obs, "reward": reward, "done": done, **{k: v for k, v in info.items() if k != "blowups"}}


@pytest.mark.parametrize("caller_shard", [True, False])
def test_sharded_env_equals_its_shards_run_in_process(deepmimic_dataset, caller_shard):
    """Two shards of 3 envs (the first in this process, or both in workers) against two in-process envs of 3 with
    the same samplers: every output equal, over enough random-action steps that envs fall and reset from their
    own samplers."""
    actions = _actions(30, 6)
    with ShardedVecEnv(6, _samplers(deepmimic_dataset, 2), CONFIG, caller_shard) as sharded:
        assert len(sharded.procs) == (1 if caller_shard else 2)
        got_reset = sharded.reset()
        got = [_outputs(sharded.step(a)) for a in actions]
        blowups = sharded.blowups
    shards = [HumanoidVecEnv(3, sampler, CONFIG) for sampler in _samplers(deepmimic_dataset, 2)]
    try:
        assert torch.equal(got_reset, torch.cat([env.reset() for env in shards]))
        dones = 0
        for action, out in zip(actions, got, strict=True):
            parts = [_outputs(env.step(action[3 * k : 3 * k + 3])) for k, env in enumerate(shards)]
            assert set(out) == set(parts[0]) == set(step_outputs(1))  # the shared block carries every output
            for name, value in out.items():
                assert torch.equal(value, torch.cat([p[name] for p in parts])), name
            dones += int(out["done"].sum())
        assert dones >= 2  # resets happened, so each worker's own sampler was exercised
        assert blowups == sum(env.blowups for env in shards)
    finally:
        for env in shards:
            env.close()


def test_sharded_env_resumes_exactly_from_its_state_dict(deepmimic_dataset, tmp_path):
    actions = _actions(16, 4)
    with ShardedVecEnv(4, _samplers(deepmimic_dataset, 2), CONFIG) as env:
        env.reset()
        for a in actions[:8]:
            env.step(a)
        state = env.state_dict(str(tmp_path / "snap"))
        assert len(state["physics"]) == 2 and all(isinstance(b, bytes) for b in state["physics"])
        straight = [_outputs(env.step(a)) for a in actions[8:]]
    # restored with both shards in workers: a shard's state is the same wherever it ran
    with ShardedVecEnv(4, _samplers(deepmimic_dataset, 2), CONFIG, caller_shard=False) as resumed:
        resumed.reset()
        resumed.step(actions[0])  # diverge first, so the restore has to overwrite everything
        resumed.load_state_dict(state, str(tmp_path / "load"))
        again = [_outputs(resumed.step(a)) for a in actions[8:]]
    for a, b in zip(straight, again, strict=True):
        for name in a:
            assert torch.equal(a[name], b[name]), name


def test_an_env_over_physics_workers_resumes_exactly_from_its_state_dict(deepmimic_dataset, tmp_path):
    """The physics workers' snapshots go as pipe messages beside their doorbells' bare steps and resets."""
    actions = _actions(12, 4)
    with HumanoidVecEnv(4, _samplers(deepmimic_dataset, 1)[0], CONFIG, workers=2) as env:
        env.reset()
        for a in actions[:6]:
            env.step(a)
        state = env.state_dict(str(tmp_path / "snap"))
        straight = [_outputs(env.step(a)) for a in actions[6:]]
    with HumanoidVecEnv(4, _samplers(deepmimic_dataset, 1)[0], CONFIG, workers=2) as resumed:
        resumed.reset()
        resumed.step(actions[0])
        resumed.load_state_dict(state, str(tmp_path / "load"))
        again = [_outputs(resumed.step(a)) for a in actions[6:]]
    for a, b in zip(straight, again, strict=True):
        for name in a:
            assert torch.equal(a[name], b[name]), name


def test_sharded_env_reports_worker_errors_and_bad_snapshots(deepmimic_dataset, tmp_path):
    with pytest.raises(ValueError, match="at least one env per worker"):
        ShardedVecEnv(1, _samplers(deepmimic_dataset, 2), CONFIG)
    short = EnvConfig(episode_length=60)  # the samplers make 120-frame directives
    with ShardedVecEnv(2, _samplers(deepmimic_dataset, 2), short) as env:
        with pytest.raises(RuntimeError, match="env shard 0 failed: ValueError: directive of 120 frames"):
            env.reset()
        nan = torch.zeros(2, 28)
        nan[1, 0] = float("nan")  # refused in the caller, naming the env among all the workers' envs
        with pytest.raises(ValueError, match="actions of env 1 are not finite"):
            env.step(nan)
        with pytest.raises(ValueError, match="snapshot of 3 env shards, this env has 2"):
            env.load_state_dict({"shards": [{}, {}, {}], "physics": []}, str(tmp_path / "x"))


def test_a_failure_in_the_work_done_between_steps_comes_back_with_the_next_reply(deepmimic_dataset):
    """The workers write directive chunks ahead between steps (prepare_ahead): a source that fails there comes
    back as one clear error with the next step, and the worker stays up to report it (here after the first step,
    the step that needs the chunk itself being the second). Only shard 1's source fails: shard 0 runs in this
    process, which writes its chunks inside its steps."""
    mplus = MPlus(deepmimic_dataset, build_pairs(deepmimic_dataset, 8, seed=0))
    seeds = shard_seeds(5, 2)
    sources = [EpisodeSampler(mplus, 120, (60, 90), p_fallen=0.0, seed=seeds[0]),
               _FramesFailAfterHead(mplus, 120, (60, 90), p_fallen=0.0, seed=seeds[1])]  # fmt: skip
    config = EnvConfig(episode_length=120, early_termination=False, head_frames=12, chunk_frames=16)
    with ShardedVecEnv(2, sources, config) as env:
        env.reset()
        with pytest.raises(RuntimeError, match=r"env shard 1 failed: OSError: frames 12\.\.28 unreadable"):
            for action in _actions(12, 2):
                env.step(action)


class _ExitsWhenLoaded:
    """An episode source whose unpickling in the worker ends the worker's process (exit code 7), as a crash in C
    while the worker builds its env would."""

    def __reduce__(self):
        return os._exit, (7,)


def test_a_worker_that_dies_while_building_its_env_is_named_with_how_it_ended(deepmimic_dataset):
    sources = [_samplers(deepmimic_dataset, 1)[0], _ExitsWhenLoaded()]
    with pytest.raises(WorkerError) as caught:
        ShardedVecEnv(2, sources, CONFIG)
    message = str(caught.value)
    assert re.fullmatch(r"env worker failed to start: env worker 0 \(pid \d+\) exited with code 7 before it was "
                        r"ready", message), message  # fmt: skip


@pytest.mark.parametrize("kind", ["sharded", "physics workers"])
def test_a_killed_worker_is_one_clear_error_naming_it(deepmimic_dataset, kind):
    """A worker that dies (here SIGKILL, as the kernel's out-of-memory killer sends) is a WorkerError naming the
    worker, its pid and how it ended, for either split over workers, not the pipe's BrokenPipeError or EOFError."""
    if kind == "sharded":
        env = ShardedVecEnv(2, _samplers(deepmimic_dataset, 2), CONFIG)
        procs, role = env.procs, "env worker"
    else:
        env = HumanoidVecEnv(2, _samplers(deepmimic_dataset, 1)[0], CONFIG, workers=2)
        procs, role = env.pool.procs, "physics worker"
    with env:
        env.reset()
        env.step(torch.zeros(2, 28))
        last = len(procs) - 1  # the sharded env's shard 0 runs here: one worker
        os.kill(procs[last].pid, signal.SIGKILL)
        procs[last].join(timeout=10)
        message = rf"^{role} {last} \(pid {procs[last].pid}\) was killed by SIGKILL \(out of memory\?\)$"
        with pytest.raises(WorkerError, match=message):
            env.step(torch.zeros(2, 28))
