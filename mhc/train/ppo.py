"""PPO with a fixed action std: rollout storage, GAE(γ, λ) with timeout bootstrapping, the clipped update.

A step that timed out is bootstrapped from V(final observation); a fall is terminal (value 0). Steps of envs
that blew up ("invalid") carry weight 0 in every loss, so the learner never trains on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mhc.train.networks import Controller, Critic, bf16_autocast


@dataclass
class Rollout:
    """T steps of N envs: obs (T, N, O), actions, log-probs, values, rewards, done, bootstrap values (value
    of the final observation where an episode timed out, else 0) and weights (0 for invalid steps)."""

    obs: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor
    done: torch.Tensor
    bootstrap: torch.Tensor
    weight: torch.Tensor

    @classmethod
    def empty(cls, steps: int, num_envs: int, obs_size: int, action_size: int) -> Rollout:
        z = lambda *shape: torch.zeros(steps, num_envs, *shape)
        return cls(z(obs_size), z(action_size), z(), z(), z(), z(), z(), z())


def compute_gae(rollout: Rollout, last_value: torch.Tensor, gamma: float, lam: float):
    """Advantages and returns (T, N). At a done step the next value is the bootstrap value (timeouts) or 0."""
    steps = rollout.rewards.shape[0]
    advantages = torch.zeros_like(rollout.rewards)
    gae = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(steps)):
        done = rollout.done[t]
        target_value = torch.where(done > 0, rollout.bootstrap[t], next_value)
        delta = rollout.rewards[t] + gamma * target_value - rollout.values[t]
        gae = delta + gamma * lam * (1.0 - done) * gae
        advantages[t] = gae
        next_value = rollout.values[t]
    return advantages, advantages + rollout.values


@torch.no_grad()
def behaviour_log_probs(controller: Controller, obs: torch.Tensor, actions: torch.Tensor, chunk: int) -> torch.Tensor:
    """log π_old(a | s) recomputed with the update's bf16 forward pass, before its first step.

    With σ = 0.055, bf16's rounding of the action means (~1e-3 at |mean| ~0.4) moves a log-probability summed
    over 28 DoF by ~0.15, so a ratio against the rollout's fp32 log-probs starts 16-18 % off 1 at unchanged
    weights and a third of the samples clip. Against this baseline the first ratio is 1 and clipping measures
    only the update's own steps. The gradient hardly changes: the rounding is ~3 % of σ per DoF, and the
    surrogate's gradient at ratio 1 points the same way as fp32's (cosine 0.9988 measured at |mean| 0.4). The
    rollout acts in bf16 too (mhc.train.networks.ActingController), but bf16 means depend on the batch: at its
    batches of 128 they differed from those of 1,024 by up to 1e-3, so the baseline is recomputed all the same."""
    with bf16_autocast(obs.device, True):
        means = [controller(part) for part in obs.split(chunk)]
    return controller.log_prob(torch.cat(means).float(), actions)


def ppo_update(controller: Controller, critic: Critic, obs: torch.Tensor, optimizer: torch.optim.Optimizer,
               rollout: Rollout, advantages: torch.Tensor, returns: torch.Tensor, config, generator: torch.Generator,
               autocast: bool = False) -> dict:  # fmt: skip
    """Epochs of minibatch steps of the clipped surrogate + value loss + action-bound loss; mean statistics.
    obs: the rollout's observations, normalised and flattened (T·N, O), on the learner's device."""
    device = obs.device
    flat = lambda x: x.flatten(0, 1).to(device)
    actions, old_logp, adv, ret, weight = (flat(x) for x in (rollout.actions, rollout.log_probs, advantages,
                                                            returns, rollout.weight))  # fmt: skip
    keep = torch.nonzero(weight > 0).squeeze(1).cpu()
    size = keep.shape[0]
    if autocast:  # the ratio's baseline under the update's own numerics (see behaviour_log_probs)
        old_logp = behaviour_log_probs(controller, obs, actions, config.minibatch)
    stats = {"policy_loss": 0.0, "value_loss": 0.0, "bound_loss": 0.0, "clip_fraction": 0.0, "kl": 0.0}
    steps = 0
    for _ in range(config.epochs):
        order = keep[torch.randperm(size, generator=generator)]
        for start in range(0, size, config.minibatch):
            idx = order[start : start + config.minibatch]
            with bf16_autocast(device, autocast):
                mean = controller(obs[idx])
                value = critic(obs[idx])
            mean, value = mean.float(), value.float()
            logp = controller.log_prob(mean, actions[idx])
            a = adv[idx]
            a = (a - a.mean()) / (a.std() + 1e-8) if a.numel() > 1 else a
            ratio = torch.exp(logp - old_logp[idx])
            surrogate = torch.min(ratio * a, ratio.clamp(1 - config.clip, 1 + config.clip) * a)
            policy_loss = -surrogate.mean()
            value_loss = (value - ret[idx]).pow(2).mean()
            bound_loss = (mean.abs() - 1.0).clamp_min(0.0).pow(2).sum(-1).mean()  # keep means in the action range
            loss = policy_loss + config.value_coef * value_loss + config.bound_coef * bound_loss
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            # clipped apart: the critic's early large gradients would otherwise shrink the policy's step
            torch.nn.utils.clip_grad_norm_(controller.parameters(), config.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(critic.parameters(), config.max_grad_norm)
            optimizer.step()
            with torch.no_grad():
                stats["policy_loss"] += float(policy_loss)
                stats["value_loss"] += float(value_loss)
                stats["bound_loss"] += float(bound_loss)
                stats["clip_fraction"] += float(((ratio - 1).abs() > config.clip).float().mean())
                stats["kl"] += float((old_logp[idx] - logp).mean())
            steps += 1
    return {k: v / max(steps, 1) for k, v in stats.items()}
