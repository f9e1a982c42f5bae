"""The learner's networks: running observation normaliser, controller (directive encoder + policy head) and critic.

Observations are [current pose (POSE_SIZE) | directive lookahead (H frames of values and mask)], the env's layout
(mhc.env.observations). The controller encodes the lookahead with its own MLP, concatenates the current pose and
maps both to 28 action means; the action std is fixed (not learned). The critic sees the same inputs.
"""

from __future__ import annotations

import copy
import functools
import itertools
import math
import platform
import time

import torch
from torch import nn

from mhc.env.observations import POSE_SIZE
from mhc.humanoid import spec


class RunningNorm(nn.Module):
    """Running mean/variance of inputs (parallel Welford), normalised and clipped to ±clip. Its statistics are
    buffers, so they travel with state_dict into checkpoints."""

    def __init__(self, size: int, clip: float = 5.0, eps: float = 1e-4):
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(0.0, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch (B, size) into the statistics."""
        x = x.reshape(-1, self.mean.shape[0]).to(self.mean.device)
        n = x.shape[0]
        if n == 0:
            return
        # the batch's moments in its own precision (accurate at these batch sizes, 2x faster), merged in float64
        var, mean = (m.double() for m in torch.var_mean(x, 0, correction=0))
        total = self.count + n
        delta = mean - self.mean
        self.mean += delta * n / total
        self.var = (self.var * self.count + var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = (self.var + self.eps).rsqrt()
        shift = -self.mean * scale
        # one fused multiply-add and an in-place clamp: 2.4x faster than subtract, divide, clamp on a rollout
        return torch.addcmul(shift.to(x.dtype), x, scale.to(x.dtype)).clamp_(-self.clip, self.clip)


def native_bf16(device: torch.device) -> bool:
    """Whether `device` computes bfloat16 matmuls natively: a CUDA device that supports them; an x86 CPU with AMX
    or AVX512-BF16 (elsewhere torch emulates them: a 1,024 x 512 layer's forward and backward at batch 1,024 took
    1,452 ms against 48 in float32 on an AVX2-only EPYC); another CPU where a bfloat16 matmul is faster than a
    float32 one, timed once."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return True
    checks = [getattr(torch.cpu, name, None) for name in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")]
    if platform.machine().lower() in ("x86_64", "amd64") and all(checks):
        return any(check() for check in checks)
    return _bf16_matmul_faster()


@functools.cache
def _bf16_matmul_faster() -> bool:
    x = torch.randn(512, 512)
    seconds = {}
    for dtype in (torch.float32, torch.bfloat16):
        a = x.to(dtype)
        times = []
        for _ in range(4):
            start = time.perf_counter()
            a @ a
            times.append(time.perf_counter() - start)
        seconds[dtype] = min(times[1:])  # the first one warms up
    return seconds[torch.bfloat16] < seconds[torch.float32]


def bf16_autocast(device: torch.device, enabled: bool) -> torch.autocast:
    """bfloat16 autocast on the learner's device when `enabled` (the ppo.bf16 and amp.bf16 switches)."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=enabled)


def mlp(sizes: list[int], out: int | None = None) -> nn.Sequential:
    """Linear + SiLU layers through `sizes`, then an optional linear output layer."""
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), nn.SiLU()]
    if out is not None:
        layers.append(nn.Linear(sizes[-1], out))
    return nn.Sequential(*layers)


class DirectedMLP(nn.Module):
    """Lookahead → encoder MLP; [encoding | current pose] → head MLP → `out` values."""

    def __init__(self, obs_size: int, encoder: list[int], head: list[int], out: int):
        super().__init__()
        self.encoder = mlp([obs_size - POSE_SIZE, *encoder])
        self.head = mlp([encoder[-1] + POSE_SIZE, *head], out)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        pose, lookahead = obs[..., :POSE_SIZE], obs[..., POSE_SIZE:]
        return self.head(torch.cat((self.encoder(lookahead), pose), dim=-1))


class Controller(nn.Module):
    """The policy: a Gaussian over the 28 PD set points with learned means and a fixed std."""

    def __init__(self, obs_size: int, encoder: list[int], head: list[int], log_std: float):
        super().__init__()
        self.net = DirectedMLP(obs_size, encoder, head, spec.NUM_DOFS)
        nn.init.uniform_(self.net.head[-1].weight, -0.01, 0.01)  # start near the mid-range pose
        nn.init.zeros_(self.net.head[-1].bias)
        self.log_std = log_std

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Action means (B, 28)."""
        return self.net(obs)

    def log_prob(self, mean: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log π(a | s) (B,) under the fixed std."""
        return self.noise_log_prob((action - mean) / math.exp(self.log_std))

    def noise_log_prob(self, noise: torch.Tensor) -> torch.Tensor:
        """log π(a | s) (...) of the actions a = mean + std * noise (..., 28), from the noise alone (the same
        whatever the means)."""
        return (-0.5 * noise**2 - self.log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


class ActingController:
    """The controller as the rollout runs it: itself, or with bf16 a bfloat16 copy of it (kept in step by sync
    after every change of its weights), the precision of the update's forward passes.

    Why a copy: on this machine's CPU (AVX-512 BF16, AMX) the rollout's forward pass of 128 envs took 3.0 ms in
    bf16 weights against 6.3 in fp32, and 4.3 under autocast, which casts the weights on every call; its means
    are the autocast ones bit for bit. It also samples the actions around the means that the update's
    behaviour_log_probs recomputes in bf16."""

    def __init__(self, controller: Controller, bf16: bool):
        self.controller = controller
        self.bf16_copy = copy.deepcopy(controller).to(torch.bfloat16).requires_grad_(False) if bf16 else None

    def sync(self) -> None:
        """Copy the controller's weights into the bf16 copy (after an update or a load)."""
        if self.bf16_copy is not None:
            with torch.no_grad():
                for mine, theirs in zip(self.bf16_copy.parameters(), self.controller.parameters(), strict=True):
                    mine.copy_(theirs)

    def __call__(self, normed: torch.Tensor) -> torch.Tensor:
        """Action means (B, 28), fp32, of normalised observations."""
        if self.bf16_copy is None:
            return self.controller(normed)
        return self.bf16_copy(normed.to(torch.bfloat16)).float()


class ActingPolicy:
    """The rollout's policy as an env's collect runs it (mhc.env.collect): actions = mean + std * noise, the
    means those of the acting controller on the normalised observations, computed where the normaliser lives.
    Picklable: a sharded env runs it in every shard (on_cpu: the copy for shards that have no accelerator)."""

    def __init__(self, norm: RunningNorm, acting: ActingController, std: float):
        self.norm, self.acting, self.std = norm, acting, std

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        device = self.norm.mean.device
        mean = self.acting(self.norm(obs.to(device)))
        return (mean + self.std * noise.to(device)).cpu()

    def on_cpu(self) -> ActingPolicy:
        """Itself where it already runs on the CPU, else a copy that does: in bf16 only where this CPU computes it
        natively (an accelerator's learner acts in bf16 for its own sake; emulated on a CPU it is ~30x slower; the
        bf16 update recomputes its baseline either way, mhc.train.ppo.behaviour_log_probs)."""
        if self.norm.mean.device.type == "cpu":
            return self
        bf16 = self.acting.bf16_copy is not None and native_bf16(torch.device("cpu"))
        acting = ActingController(copy.deepcopy(self.acting.controller).cpu(), bf16)
        return ActingPolicy(copy.deepcopy(self.norm).cpu(), acting, self.std)


def build_controller(model, obs_size: int) -> Controller:
    """The controller of a config's model section (what training and playback both build)."""
    return Controller(obs_size, model.encoder, model.policy, model.log_std)


class Critic(nn.Module):
    """The value function V(s) (B,)."""

    def __init__(self, obs_size: int, encoder: list[int], head: list[int]):
        super().__init__()
        self.net = DirectedMLP(obs_size, encoder, head, 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).squeeze(-1)
