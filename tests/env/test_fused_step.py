"""The fused step (one numba call of the action map, the physics, the post-physics kernel and the observations)
against the same env stepping through the separate calls: the same outputs bit for bit, the same errors."""

from __future__ import annotations

import re

import pytest
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler
from mhc.masks import MaskSampler
from mhc.sim.world import PhysicsConfig


def _env(dataset, fused: bool, n: int = 3, **physics) -> HumanoidVecEnv:
    """An env of n drawing every kind of episode: fallen starts, joint masks, directives written a chunk at a time."""
    sampler = EpisodeSampler(MPlus(dataset, build_pairs(dataset, 8, seed=0)), length=60, piece_frames=(20, 40),
                             p_fallen=0.3, masks=MaskSampler(p_joint=0.5), seed=2)  # fmt: skip
    config = EnvConfig(episode_length=60, head_frames=16, chunk_frames=16, fused_step=fused,
                       physics=PhysicsConfig(**physics))  # fmt: skip
    return HumanoidVecEnv(n, sampler, config)


def _assert_same(a, b, where: str) -> None:
    for name, x, y in zip(("obs", "reward", "done"), a[:3], b[:3], strict=True):
        assert torch.equal(x, y), f"{where}: {name}"
    assert a[3].keys() == b[3].keys()
    for name, x in a[3].items():
        y = b[3][name]
        assert torch.equal(x, y) if isinstance(x, torch.Tensor) else x == y, f"{where}: info {name}"


def test_the_fused_step_equals_the_separate_calls_bit_for_bit(deepmimic_dataset, tmp_path):
    """Along a random-action rollout with resets of every kind and top-ups of the directives (the fused step leaves
    the observations of a step with a top-up to the env), and across a snapshot's restore (a new world, so the pool's
    step call is made again)."""
    generator = torch.Generator().manual_seed(0)
    with _env(deepmimic_dataset, True) as fused, _env(deepmimic_dataset, False) as separate:
        assert fused._fused is not None and separate._fused is None
        assert torch.equal(fused.reset(), separate.reset())
        ended = topped_up = 0
        for k in range(160):
            written = fused.written.clone()
            if k == 80:
                for env, prefix in ((fused, tmp_path / "fused"), (separate, tmp_path / "separate")):
                    env.load_state_dict(env.state_dict(str(prefix)), str(prefix))
            action = torch.rand(3, 28, generator=generator) * 2.4 - 1.2  # some outside [-1, 1]: clipped
            a, b = fused.step(action), separate.step(action)
            _assert_same(a, b, f"step {k}")
            ended += int(a[2].sum())
            topped_up += int(((fused.written > written) & ~a[2]).any())
        assert ended >= 20 and topped_up >= 8  # resets and top-ups were both exercised
        assert torch.equal(fused.prev_action, separate.prev_action) and fused.prev_action.abs().max() <= 1.0


def test_a_failure_inside_the_fused_step_is_the_separate_calls_error(deepmimic_dataset):
    """Non-finite actions (caught before anything runs) and an env's clock outside its directive (caught by the
    post-physics kernel) read as they do when the calls are separate."""
    for fused in (True, False):
        with _env(deepmimic_dataset, fused) as env:
            env.reset()
            action = torch.zeros(3, 28)
            action[2, 5] = float("nan")
            t = env.t.clone()
            with pytest.raises(ValueError, match=re.escape("actions of env 2 are not finite")):
                env.step(action)
            assert torch.equal(env.t, t)
            frames = env.directive.shape[1]
            env.t[1] = frames - 1  # its next step would be past the padded directive
            message = f"step kernel: env 1 at time {frames} does not fit its {frames} directive frames"
            with pytest.raises(ValueError, match=re.escape(message)):
                env.step(torch.zeros(3, 28))


def test_without_a_one_call_physics_step_the_env_steps_through_the_separate_calls(deepmimic_dataset):
    """PyBullet's own stable PD is not one compiled call: the env falls back to the separate calls."""
    with _env(deepmimic_dataset, True, stable_pd_solver="bullet") as env:
        assert env.pool.step_call() is None and env._fused is None
        env.reset()
        _, reward, _, _ = env.step(torch.zeros(3, 28))
        assert torch.isfinite(reward).all()
