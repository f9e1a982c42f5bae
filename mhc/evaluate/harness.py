"""Roll policies out on fixed episodes and record what the humanoid did, frame by frame, for the metrics.

Policies map (observations (N, O), env) → actions (N, 28): the trained controller (its mean action), and the
two floors every report carries: zero actions, and PD tracking of the directive's joint angles where the
directive gives them. Evaluation runs without early termination so every clip plays to its end; an env that
blows up is recorded as infinitely far from its reference from then on (its frames all fail).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeBatch, FixedEpisodes
from mhc.layout import LAYOUT
from mhc.sim.world import PhysicsConfig
from mhc.train.checkpoint import load_checkpoint
from mhc.train.config import config_from_dict
from mhc.train.networks import Controller, RunningNorm, build_controller

_FAR = 1e3  # m: where a blown-up humanoid is recorded


class ControllerPolicy:
    """A controller with its observation normaliser, acting with its mean (no exploration noise)."""

    name = "controller"

    def __init__(self, controller: Controller, norm: RunningNorm, horizon: int, physics: PhysicsConfig | None = None):
        self.controller, self.norm, self.horizon = controller, norm, horizon
        self.physics = physics or PhysicsConfig()  # the physics it was trained in

    @classmethod
    def from_checkpoint(cls, checkpoint: str) -> ControllerPolicy:
        """The controller of a checkpoint file or run folder, on the CPU."""
        payload = load_checkpoint(checkpoint)
        config = config_from_dict(payload["config"], str(checkpoint))
        obs_size = int(payload["obs_size"])
        policy = cls(build_controller(config.model, obs_size), RunningNorm(obs_size), config.env.horizon,
                     config.env.physics())  # fmt: skip
        try:
            policy.controller.load_state_dict(payload["controller"])
            policy.norm.load_state_dict(payload["obs_norm"])
        except RuntimeError as exc:
            raise ValueError(f"{checkpoint}: controller weights do not fit its config ({str(exc)[:200]})") from None
        if not policy.acts_finitely():
            raise ValueError(f"{checkpoint}: the controller's weights, or its actions on the mean observation, are "
                             f"not finite (a run that diverged)")  # fmt: skip
        return policy

    @torch.no_grad()
    def acts_finitely(self) -> bool:
        """Whether every weight, and the actions on the observations' running mean, are finite: weights can all be
        finite while every action overflows float32."""
        weights = [*self.controller.state_dict().values(), *self.norm.state_dict().values()]
        if not all(torch.isfinite(w).all() for w in weights if w.is_floating_point()):
            return False
        return bool(torch.isfinite(self.controller(self.norm(self.norm.mean[None].float()))).all())

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor, env: HumanoidVecEnv) -> torch.Tensor:
        device = self.norm.mean.device
        return self.controller(self.norm(obs.to(device))).clamp(-1.0, 1.0).cpu()


class ZeroPolicy:
    """Zero actions: PD targets held at the action centre (the upright zero pose)."""

    name = "zero_actions"

    def __call__(self, obs: torch.Tensor, env: HumanoidVecEnv) -> torch.Tensor:
        return torch.zeros(obs.shape[0], 28)


class PDTrackingPolicy:
    """PD targets = the directive's next-frame joint angles, for envs whose directive gives joint rotations
    (zero actions elsewhere): what stable PD alone does with the reference."""

    name = "pd_tracking"

    def __call__(self, obs: torch.Tensor, env: HumanoidVecEnv) -> torch.Tensor:
        rows = torch.arange(env.num_envs)
        nxt = env.directive[rows, env.t + 1]
        has_angles = LAYOUT.view(env.mask[rows, env.t + 1], "joint_rot6d").any(-1).any(-1)
        action = env.actions.from_dof(LAYOUT.view(nxt, "dof_pos"))
        return torch.where(has_angles[:, None], action, torch.zeros_like(action))


@dataclass
class Recording:
    """One episode as played: sim (T, F), the reference ref (T, F) and mask (T, F); blew_up marks a blow-up."""

    sim: torch.Tensor
    ref: torch.Tensor
    mask: torch.Tensor
    blew_up: bool


def record(policy, episodes: EpisodeBatch, horizon: int = 10, workers: int = 1, progress=None,
           physics: PhysicsConfig | None = None) -> list[Recording]:  # fmt: skip
    """Play every episode (all of one length L) to its end in the given physics; returns one Recording each, in
    order."""
    n, length = episodes.directive.shape[:2]
    config = EnvConfig(horizon=horizon, episode_length=length, early_termination=False,
                       physics=physics or PhysicsConfig())  # fmt: skip
    sims = torch.zeros(n, length, episodes.directive.shape[2])
    blown = torch.full((n,), length, dtype=torch.long)  # first blown-up frame (length = never)
    with HumanoidVecEnv(n, FixedEpisodes(episodes), config, workers=max(1, min(workers, n))) as env:
        obs = env.reset()
        sims[:, 0] = env.frames
        for t in range(1, length):
            obs, _, _, info = env.step(policy(obs, env))
            sims[:, t] = info["frames"]
            blown = torch.where(info["invalid"] & (blown == length), torch.full_like(blown, t), blown)
            if progress is not None:
                progress.update(n)
    masks = episodes.mask if episodes.mask.ndim == 3 else episodes.mask[:, None].expand(-1, length, -1)
    out = []
    for i in range(n):
        start = int(blown[i])
        LAYOUT.view(sims[i], "global_pos")[start:] = _FAR
        out.append(Recording(sims[i], episodes.directive[i], masks[i], start < length))
    return out
