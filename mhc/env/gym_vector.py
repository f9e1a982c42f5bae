"""The env as a gymnasium VectorEnv, for RL libraries that speak that API (needs the `gymnasium` package).

Auto-reset happens in the same step (gymnasium's SAME_STEP mode): an env that ended returns the first
observation of its next episode, and infos carry "final_obs" (with the "_final_obs" mask) as gymnasium
defines. A fall or a blow-up is a termination; the directive's end is a truncation. infos also carry every
reward term of mhc's env ("tracking", "r_height", ..., "energy"), batched.
"""

from __future__ import annotations

import numpy as np
import torch

try:
    import gymnasium
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as exc:  # the wrapper is optional; the env itself needs no gymnasium
    raise ImportError("mhc.env.gym_vector needs gymnasium: pip install gymnasium") from exc

from mhc.env.vec_env import HumanoidVecEnv
from mhc.humanoid import spec

_TERMS = ("tracking", "r_height", "r_orientation", "r_velocity", "r_joints", "energy", "fall", "timeout", "invalid")


class GymVectorEnv(VectorEnv):
    """Wraps a HumanoidVecEnv; observations and actions are float32 numpy arrays."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, env: HumanoidVecEnv):
        self.env = env
        self.num_envs = env.num_envs
        self.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (spec.NUM_DOFS,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and hasattr(self.env.source, "reseed"):
            self.env.source.reseed(seed)
        return self.env.reset().numpy().astype(np.float32), {}

    def step(self, actions):
        obs, reward, done, info = self.env.step(torch.as_tensor(np.asarray(actions), dtype=torch.float32))
        terminated = (info["fall"] | info["invalid"]).numpy()
        truncated = info["timeout"].numpy()
        infos = {k: info[k].numpy() for k in _TERMS}
        infos["final_obs"] = info["final_obs"].numpy().astype(np.float32)
        infos["_final_obs"] = done.numpy()
        return obs.numpy().astype(np.float32), reward.numpy().astype(np.float32), terminated, truncated, infos

    def close_extras(self, **kwargs) -> None:
        self.env.close()
