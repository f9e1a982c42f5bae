"""Evidence that the learner learns: ~100k samples on the embedded walk clip raise the deterministic tracking
reward of the controller (mean action, 8 fixed starts, 90 frames, no early termination) above the initial
policy's.

The run isolates the PPO learner: tracking reward only (style weight 0; the discriminators still train), lr 3e-4,
8 epochs, fp32. Measured on the 2-core dev machine, 98 iterations (~1.5 min): seed 0 0.0455 -> 0.0582, seed 1
0.0460 -> 0.0549, seed 2 0.0462 -> 0.0638 (rises of 0.013, 0.009, 0.018). The rises move with any change to
the draws or to the physics' rounding: 0.008, 0.013, 0.009 with the episode queue before the batched resets,
0.018, 0.013, 0.012 before the queue. The control, lr 0 (the observation normaliser still updates, so the
policy's outputs still move): 0.0006 and 0.0002 (seeds 0, 1). The margin asserted, 0.005, is over 8x the
control's change and below every rise measured; the run is deterministic for a torch build and thread count. With the default mix (style 0.5) the same budget moves it by
under 0.001.
"""

from __future__ import annotations

import pytest
import torch

from mhc.augment import loop_to_length
from mhc.episodes import EpisodeBatch
from mhc.evaluate.harness import ControllerPolicy, record
from mhc.masks import preset_mask
from mhc.rewards import compute_tracking_reward
from mhc.train.config import load_config
from mhc.train.trainer import Trainer
from tests.conftest import REPO

WALK_ONLY = {
    "data.clips": ["humanoid3d_walk"], "env.envs_per_worker": 32, "env.masks": False, "env.p_fallen": 0.0,
    "env.no_termination_fraction": 0.0, "model.encoder": [128], "model.policy": [128, 128],
    "model.critic": [128, 128], "model.discriminator": [128], "ppo.rollout": 32, "ppo.epochs": 8, "ppo.lr": 3e-4,
    "ppo.minibatch": 256, "amp.replay": 8192, "amp.batch": 256, "amp.steps": 2, "amp.style_weight": 0.0,
    "amp.tracking_weight": 1.0, "run.max_samples": 100_000,
    "run.checkpoint_every": 10**6,
}  # fmt: skip


def _walk_episodes(trainer, length: int = 90) -> EpisodeBatch:
    frames = loop_to_length(trainer.dataset.motions[0], 200).frames
    starts = range(0, 80, 10)
    n = len(starts)
    return EpisodeBatch(torch.stack([frames[s] for s in starts]), torch.stack([frames[s : s + length] for s in starts]),
                        preset_mask("full")[None].expand(n, -1).clone(), torch.full((n,), -1),
                        torch.zeros(n, dtype=torch.bool))  # fmt: skip


def _tracking(trainer, episodes) -> float:
    policy = ControllerPolicy(trainer.controller, trainer.obs_norm, trainer.config.env.horizon)
    recordings = record(policy, episodes, policy.horizon)
    scores = [compute_tracking_reward(r.sim, r.ref, r.mask.expand(r.sim.shape[0], -1)).total.mean() for r in recordings]
    return float(torch.stack(scores).mean())


@pytest.mark.slow
def test_training_on_the_walk_raises_the_tracking_reward(tmp_path):
    config = load_config(REPO / "configs" / "smoke.yaml", WALK_ONLY)
    trainer = Trainer(config, tmp_path, tensorboard=False)
    try:
        episodes = _walk_episodes(trainer)
        before = _tracking(trainer, episodes)
        trainer.train()
        after = _tracking(trainer, episodes)
    finally:
        trainer.close()
    assert after > before + 0.005, f"tracking reward {before:.4f} -> {after:.4f}"
