import numpy as np
import pytest
import torch

from mhc.augment import mplus_from_dataset
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler

gymnasium = pytest.importorskip("gymnasium")


def test_gymnasium_vector_api_with_same_step_autoreset(deepmimic_dataset):
    from mhc.env.gym_vector import GymVectorEnv

    sampler = EpisodeSampler(mplus_from_dataset(deepmimic_dataset, pairs=0), length=20, piece_frames=(10, 20), seed=0)
    env = GymVectorEnv(HumanoidVecEnv(4, sampler, EnvConfig(episode_length=20)))
    try:
        obs, _ = env.reset(seed=3)
        assert obs.shape == (4, env.env.observation_size) and obs.dtype == np.float32
        assert env.observation_space.contains(obs)
        first = obs.copy()
        ended = 0
        for _ in range(25):
            action = env.action_space.sample()
            obs, reward, terminated, truncated, infos = env.step(action)
            done = terminated | truncated
            assert reward.shape == (4,) and np.array_equal(infos["_final_obs"], done)
            assert np.allclose(reward, 0.5 * infos["tracking"] - infos["energy"], atol=1e-6)
            ended += int(done.sum())
        assert ended >= 4 and truncated.dtype == bool  # 20-frame directives: every env ended at least once
        obs_again, _ = env.reset(seed=3)
        assert np.allclose(obs_again, first, atol=1e-5)  # the same seed gives the same episodes
    finally:
        env.close()
    assert torch.is_tensor(env.env.frames)
