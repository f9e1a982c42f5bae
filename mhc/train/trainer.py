"""The training loop: PPO on the vectorised env with the AMP part-discriminator ensemble.

One iteration: roll out `ppo.rollout` control steps of every env with the current controller (actions sampled
at the fixed std); score the controller's windows with the discriminators for the style reward; train the
discriminators on dataset windows against fresh and replayed controller windows; one PPO update; fold the
rollout into the observation normaliser; log; checkpoint every `run.checkpoint_every` iterations.

Reward per step: r = 0.5 r_tr + 0.5 r_st - c (weights in the amp section).
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mhc.augment import mplus_from_dataset
from mhc.dataset import Dataset, load_dataset
from mhc.env.fallen import build_fallen_bank
from mhc.env.observations import POSE_SIZE
from mhc.env.sharded import ShardedVecEnv
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler, load_fallen_bank, save_fallen_bank, shard_seeds
from mhc.jit import first_compile_note
from mhc.masks import MaskSampler
from mhc.rewards import compute_reward
from mhc.train.amp import DemoWindows, PartDiscriminators, PoseFrames, ReplayBuffer, discriminator_loss, style_reward
from mhc.train.checkpoint import load_checkpoint, save_checkpoint
from mhc.train.config import TrainConfig, config_from_dict, config_to_dict
from mhc.train.logger import TrainLogger
from mhc.train.networks import (
    ActingController,
    ActingPolicy,
    Critic,
    RunningNorm,
    bf16_autocast,
    build_controller,
    native_bf16,
)
from mhc.train.ppo import Rollout, compute_gae, ppo_update

CHECKPOINT = "checkpoint.pt"
REWARD_TERMS = ("tracking", "r_height", "r_orientation", "r_velocity", "r_joints", "energy")


def load_training_dataset(data) -> Dataset:
    """The dataset of data.dataset (a prepared .npz, or a manifest name/path prepared in memory), cut to data.clips."""
    if str(data.dataset).endswith(".npz"):
        dataset = load_dataset(data.dataset)
    else:
        from mhc.prepare import expand_inputs, prepare, resolve_manifest

        dataset, _ = prepare(expand_inputs([str(resolve_manifest(data.dataset))]))
    if data.clips:
        motions = [dataset.get(name) for name in data.clips]
        weights = [dataset.weights[dataset.names().index(m.name)] for m in motions]
        dataset = Dataset(motions, weights)
    return dataset


def build_models(config: TrainConfig, obs_size: int):
    """Controller, critic, observation normaliser and discriminators of a config."""
    m = config.model
    controller = build_controller(m, obs_size)
    critic = Critic(obs_size, m.encoder, m.critic)
    return controller, critic, RunningNorm(obs_size), PartDiscriminators(config.amp.window, m.discriminator,
                                                                          m.separate_discriminators)  # fmt: skip


@dataclass
class EpisodeStats:
    """Running return and length per env, and what the episodes that ended this iteration reached."""

    returns: torch.Tensor
    lengths: torch.Tensor

    @classmethod
    def zeros(cls, n: int) -> EpisodeStats:
        return cls(torch.zeros(n), torch.zeros(n))


class Trainer:
    """Builds everything from a config and a run folder; `train()` runs until a limit or a stop request."""

    def __init__(self, config: TrainConfig, run_dir: str | Path, resume: bool = False, log=None,
                 tensorboard: bool = True):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.log = log or (lambda message: None)
        payload = None
        if resume:
            payload = load_checkpoint(self.run_dir / CHECKPOINT)
            saved = config_from_dict(payload["config"], f"{self.run_dir / CHECKPOINT}")
            config = _merge_for_resume(saved, config, self.run_dir / CHECKPOINT)
        self.config = config
        self._seed(config.seed)
        if config.run.threads:
            torch.set_num_threads(config.run.threads)
        self.dataset = load_training_dataset(config.data)
        self._build_env()
        self.device = _pick_device(config.run.device)
        models = build_models(config, self.env.observation_size)
        self.controller, self.critic, self.obs_norm, self.disc = (m.to(self.device) for m in models)
        self.ppo_bf16, self.amp_bf16 = _bf16_switches(config, self.device, self.log)
        self.acting = ActingController(self.controller, self.ppo_bf16)  # the rollout's forward passes
        self.disc_norm = RunningNorm(POSE_SIZE).to(self.device)
        self.demo = DemoWindows(self.dataset, config.amp.window)
        self.disc_norm.update(self.demo.features)  # fixed statistics of the dataset's poses
        self.optimizer = adam([*self.controller.parameters(), *self.critic.parameters()], lr=config.ppo.lr)
        self.disc_optimizer = adam(list(self.disc.parameters()), lr=config.amp.lr, weight_decay=config.amp.weight_decay)
        self.replay = ReplayBuffer(config.amp.replay, config.amp.window)
        self.frames = PoseFrames(_frame_capacity(config), config.num_envs, config.amp.window)
        self.episodes = EpisodeStats.zeros(self.config.num_envs)
        self.iteration, self.samples, self.elapsed = 0, 0, 0.0
        self.stop_requested = False
        if payload is None:
            self.obs = self.env.reset()
            self.obs_norm.update(self.obs)
            self.frames.start(torch.arange(self.config.num_envs), self.obs[:, :POSE_SIZE])
        else:
            self._load(payload)
        self.logger = TrainLogger(self.run_dir, self.iteration if payload is not None else None, tensorboard)

    # -- setup ----------------------------------------------------------------------------------------------

    def _seed(self, seed: int) -> None:
        torch.manual_seed(seed)  # all of the trainer's own draws use self.generator; the sampler has its own
        self.generator = torch.Generator().manual_seed(seed)

    def _build_env(self) -> None:
        c = self.config
        note = first_compile_note()
        if note:  # numba compiles silently: say why the start takes ~35 s
            self.log(note)
        fallen = self._fallen_bank() if c.env.p_fallen > 0 else None
        masks = MaskSampler(p_joint=c.env.p_joint_mask) if c.env.masks else MaskSampler({"full": 1.0}, p_joint=0.0)
        mplus = mplus_from_dataset(self.dataset, pairs="all" if c.data.mplus else 0)
        samplers = [EpisodeSampler(mplus, c.env.episode_length, (c.env.piece_min, c.env.piece_max), c.env.p_fallen,
                                   fallen, masks, seed=seed) for seed in shard_seeds(c.seed, c.env.workers)]  # fmt: skip
        env_config = EnvConfig(c.env.horizon, c.env.episode_length, True, c.env.no_termination_fraction,
                               compiled=c.env.compiled, physics=c.env.physics())  # fmt: skip
        if c.env.workers == 1:
            self.env = HumanoidVecEnv(c.num_envs, samplers[0], env_config)
        else:  # whole envs in the workers: their env logic runs in parallel (see mhc.env.sharded)
            self.env = ShardedVecEnv(c.num_envs, samplers, env_config, c.env.caller_shard)

    def _fallen_bank(self) -> torch.Tensor:
        c = self.config.data
        if c.fallen_bank:
            return load_fallen_bank(c.fallen_bank)
        path = self.run_dir / "fallen.npz"
        if not path.is_file():
            self.log(f"building a fallen-pose bank of {c.fallen_count} poses into {path}")
            frames, _ = build_fallen_bank(self.dataset, c.fallen_count, seed=self.config.seed)
            save_fallen_bank(path, frames)
        return load_fallen_bank(path)

    # -- the loop -------------------------------------------------------------------------------------------

    def train(self, progress=None) -> dict:
        """Iterate until max_samples or max_time (run section) or request_stop(); checkpoints at the end."""
        run = self.config.run
        start = time.perf_counter() - self.elapsed
        last = {}
        try:
            while not self._limit_reached(time.perf_counter() - start) and not self.stop_requested:
                last = self.iterate()
                self.elapsed = time.perf_counter() - start
                self.logger.log(self.iteration, {**last, "elapsed_seconds": self.elapsed})
                if progress is not None:
                    progress(self, last)
                if self.iteration % run.checkpoint_every == 0:
                    self.save()
        finally:
            self.elapsed = time.perf_counter() - start
        self.save()
        return last

    def _limit_reached(self, elapsed: float) -> bool:
        run = self.config.run
        return bool((run.max_samples and self.samples >= run.max_samples) or (run.max_time and elapsed >= run.max_time))

    def request_stop(self) -> None:
        """Finish the current iteration, checkpoint and return (SIGINT/SIGTERM handlers call this)."""
        self.stop_requested = True

    def iterate(self) -> dict:
        """One rollout, discriminator and PPO update; returns the iteration's scalars (also logged by the caller)."""
        t0 = time.perf_counter()
        rollout, window_numbers, valid, timeouts, stats = self._rollout()
        t1 = time.perf_counter()
        c = self.config
        style, disc_stats = self._style_and_discriminator(window_numbers, valid)
        energy = c.amp.energy_weight * stats.pop("energy_steps")
        rollout.rewards = compute_reward(stats.pop("tracking_steps"), style, energy,
                                         c.amp.tracking_weight, c.amp.style_weight)  # fmt: skip
        if c.amp.clamp_reward:  # measured: unclamped, episodes on the walk fell from 24 to 9 steps in 128k samples
            rollout.rewards.clamp_(min=0.0)
        normed = self.obs_norm(rollout.obs.flatten(0, 1).to(self.device))
        last_value = self._values(rollout, normed, timeouts)
        advantages, returns = compute_gae(rollout, last_value, c.ppo.gamma, c.ppo.lam)
        ppo_stats = ppo_update(self.controller, self.critic, normed, self.optimizer, rollout, advantages,
                               returns, c.ppo, self.generator, autocast=self.ppo_bf16)  # fmt: skip
        self._require_finite_weights()
        self.acting.sync()
        self.obs_norm.update(rollout.obs[rollout.weight > 0])
        t2 = time.perf_counter()
        steps = rollout.rewards.numel()
        self.samples += steps
        self.iteration += 1
        return {
            "samples": self.samples, "reward": float(rollout.rewards.mean()), "style": float(style.mean()),
            **stats, **disc_stats, **ppo_stats, "rollout_seconds": t1 - t0, "update_seconds": t2 - t1,
            "samples_per_second": steps / (t2 - t0), "blowups": self.env.blowups,
        }  # fmt: skip

    def _rollout(self):
        """One rollout (see _collect) on run.rollout_threads torch threads."""
        threads = torch.get_num_threads()
        torch.set_num_threads(self.config.run.rollout_threads or threads)
        try:
            return self._collect()
        finally:
            torch.set_num_threads(threads)

    @torch.no_grad()
    def _collect(self):
        """The rollout: the env runs ppo.rollout steps with the acting controller itself (collect; in a sharded env
        every shard on its own envs, in parallel, with no exchange between steps), its actions' noise drawn here
        first; then each step's windows, timeouts and episode ends, in step order."""
        c, env = self.config, self.env
        steps, n = c.ppo.rollout, c.num_envs
        noise = torch.randn((steps, n, 28), generator=self.generator)
        policy = ActingPolicy(self.obs_norm, self.acting, math.exp(self.controller.log_std))
        trajectory = env.collect(self.obs, policy if isinstance(env, HumanoidVecEnv) else policy.on_cpu(), noise)
        done, weight = trajectory.row("done").float(), (~trajectory.row("invalid")).float()
        z = lambda: torch.zeros(steps, n)  # values, rewards and bootstrap values: filled after the rollout
        rollout = Rollout(trajectory.obs[:-1], trajectory.actions, self.controller.noise_log_prob(noise), z(), z(),
                          done, z(), weight)  # fmt: skip
        tracking = trajectory.row("tracking")
        window_numbers, timeouts, ended = self._per_step(trajectory, tracking)
        self.obs = trajectory.obs[-1].clone()  # not a view: a checkpoint would save the whole rollout's storage
        stats = {f"mean_{k}": float(trajectory.row(k).mean()) for k in REWARD_TERMS}
        # NaN in an iteration where no episode ended: the log still has the columns (its first row fixes them)
        count = ended["episodes"]
        stats["episode_length"] = float(np.mean(ended["lengths"])) if count else math.nan
        stats["episode_tracking_return"] = float(np.mean(ended["returns"])) if count else math.nan
        stats["fall_rate"] = ended["falls"] / count if count else math.nan
        stats["tracking_steps"], stats["energy_steps"] = tracking, trajectory.row("energy")
        return rollout, window_numbers, rollout.weight > 0, timeouts, stats

    def _per_step(self, trajectory, tracking: torch.Tensor) -> tuple:
        """Each step's bookkeeping, in step order: its windows' frame numbers into self.frames (T, N, W), the
        timed-out episodes' (step, envs, final observations), and what the episodes that ended reached."""
        steps, n = tracking.shape
        window_numbers = torch.zeros(steps, n, self.config.amp.window, dtype=torch.long)
        ended = {"returns": [], "lengths": [], "falls": 0, "episodes": 0}
        timeouts = []
        for t in range(steps):
            info = trajectory.info(t)
            window_numbers[t] = self.frames.push(info["final_obs"][:, :POSE_SIZE])
            if info["timeout"].any():
                timeouts.append((t, info["timeout"], info["final_obs"][info["timeout"]]))
            self._count_episodes(info["done"], info, tracking[t], ended)
            if info["done"].any():
                ids = torch.nonzero(info["done"]).squeeze(1)
                self.frames.start(ids, trajectory.obs[t + 1, ids, :POSE_SIZE])
        return window_numbers, timeouts, ended

    @torch.no_grad()
    def _values(self, rollout: Rollout, normed: torch.Tensor, timeouts: list) -> torch.Tensor:
        """The critic's values of the rollout's observations, of the timed-out episodes' final observations
        (their bootstrap values) and of the current observations (returned), in batches of ppo.minibatch after
        the rollout: one large matmul per layer instead of one per step. The critic and the normaliser do not
        change during a rollout, so these are the values the rollout's steps saw."""
        c = self.config.ppo
        last = self.obs_norm(torch.cat((*(final for _, _, final in timeouts), self.obs)).to(self.device))
        with bf16_autocast(self.device, self.ppo_bf16):
            values = torch.cat([self.critic(x).float().cpu() for x in (*normed.split(c.minibatch), last)])
        steps = rollout.values.numel()
        rollout.values[:] = values[:steps].reshape(rollout.values.shape)
        start = steps
        for t, envs, final in timeouts:
            rollout.bootstrap[t, envs] = values[start : start + final.shape[0]]
            start += final.shape[0]
        return values[start:]

    def _count_episodes(self, done, info, tracking, ended) -> None:
        self.episodes.returns += tracking
        self.episodes.lengths += 1
        if done.any():
            ended["returns"] += self.episodes.returns[done].tolist()
            ended["lengths"] += self.episodes.lengths[done].tolist()
            ended["falls"] += int(info["fall"].sum())
            ended["episodes"] += int(done.sum())
            self.episodes.returns[done] = 0.0
            self.episodes.lengths[done] = 0.0

    def _normalise_windows(self, windows: torch.Tensor) -> torch.Tensor:
        """Windows on the learner's device, each frame normalised with the dataset's pose statistics."""
        windows = windows.to(self.device)
        shape = windows.shape
        return self.disc_norm(windows.reshape(*shape[:-1], -1, POSE_SIZE)).reshape(shape)

    def _style_and_discriminator(self, window_numbers: torch.Tensor, valid: torch.Tensor):
        """Style rewards (T, N) of the rollout's windows (frame numbers (T, N, W)) under the current
        discriminators, then their update on fresh and replayed windows against the dataset's."""
        c = self.config.amp
        with torch.no_grad(), self._disc_autocast():
            logits = self.disc(self._normalise_windows(self.frames.windows(window_numbers.flatten(0, 1))))
            style = style_reward(logits.float()).reshape(window_numbers.shape[:2]).cpu()
        fresh = window_numbers[valid]
        stats: dict = {}
        for _ in range(c.steps if fresh.shape[0] else 0):
            replayed = self.replay.sample(c.batch // 2, self.generator, self.frames)
            size = c.batch - (0 if replayed is None else replayed.shape[0])
            negative = self.frames.windows(fresh[torch.randint(0, fresh.shape[0], (size,), generator=self.generator)])
            if replayed is not None:
                negative = torch.cat((negative, replayed))
            positive = self.demo.sample(c.batch, self.generator)
            with self._disc_autocast():
                loss, stats = discriminator_loss(self.disc, self._normalise_windows(positive),
                                                 self._normalise_windows(negative), c.grad_penalty, c.logit_reg)  # fmt: skip
            self.disc_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.disc_optimizer.step()
        self.replay.add(fresh)
        return style, stats

    def _disc_autocast(self) -> torch.autocast:
        return bf16_autocast(self.device, self.amp_bf16)

    # -- checkpoints ----------------------------------------------------------------------------------------

    def _require_finite_weights(self) -> None:
        """A ValueError naming the networks this iteration's updates left with non-finite weights (a diverged run),
        raised before anything acts on them or saves them over the last checkpoint."""
        networks = {"controller": self.controller, "critic": self.critic, "discriminator": self.disc}
        bad = [name for name, net in networks.items() if not all(torch.isfinite(p).all() for p in net.parameters())]
        if bad:
            raise ValueError(f"its updates left non-finite weights in the {' and '.join(bad)}")

    def save(self) -> Path:
        """Write the run's checkpoint (atomically) and the resolved config beside it."""
        import yaml

        with tempfile.TemporaryDirectory(dir=self.run_dir) as scratch:
            env_state = self.env.state_dict(str(Path(scratch) / "physics"))
        env_state["physics"] = [torch.frombuffer(bytearray(b), dtype=torch.uint8) for b in env_state["physics"]]
        payload = {
            "config": config_to_dict(self.config), "iteration": self.iteration, "samples": self.samples,
            "elapsed": self.elapsed, "obs_size": self.env.observation_size,
            "controller": self.controller.state_dict(), "critic": self.critic.state_dict(),
            "obs_norm": self.obs_norm.state_dict(), "disc": self.disc.state_dict(),
            "disc_norm": self.disc_norm.state_dict(), "optimizer": self.optimizer.state_dict(),
            "disc_optimizer": self.disc_optimizer.state_dict(), "replay": self.replay.state_dict(),
            "env": env_state, "obs": self.obs, "pose_frames": self.frames.state_dict(),
            "episodes": {"returns": self.episodes.returns, "lengths": self.episodes.lengths},
            "rng": {"trainer": self.generator.get_state(), "torch": torch.get_rng_state()},
        }  # fmt: skip
        path = self.run_dir / CHECKPOINT
        save_checkpoint(path, payload)
        tmp = self.run_dir / ".config.yaml.tmp"
        tmp.write_text(yaml.safe_dump(config_to_dict(self.config), sort_keys=False))
        tmp.replace(self.run_dir / "config.yaml")
        return path

    def _load(self, payload: dict) -> None:
        where = self.run_dir / CHECKPOINT
        if payload.get("obs_size") != self.env.observation_size:
            raise ValueError(f"{where}: observations of {payload.get('obs_size')} values, this env gives "
                             f"{self.env.observation_size}")  # fmt: skip
        try:
            for name in ("controller", "critic", "obs_norm", "disc", "disc_norm"):
                getattr(self, name).load_state_dict(payload[name])
            for name in ("optimizer", "disc_optimizer"):
                load_optimizer(getattr(self, name), payload[name])
            self.replay.load_state_dict(payload["replay"])
            self.frames.load_state_dict(payload["pose_frames"])
            env_state = dict(payload["env"])
            env_state["physics"] = [t.numpy().tobytes() for t in env_state["physics"]]
            with tempfile.TemporaryDirectory(dir=self.run_dir) as scratch:
                self.env.load_state_dict(env_state, str(Path(scratch) / "physics"))
        except (KeyError, RuntimeError, ValueError) as exc:
            raise ValueError(f"{where}: does not fit this config ({type(exc).__name__}: {str(exc)[:300]})") from None
        self.acting.sync()
        self.obs = payload["obs"]
        self.episodes = EpisodeStats(payload["episodes"]["returns"], payload["episodes"]["lengths"])
        self.iteration, self.samples, self.elapsed = payload["iteration"], payload["samples"], payload["elapsed"]
        rng = payload["rng"]
        self.generator.set_state(rng["trainer"])
        torch.set_rng_state(rng["torch"])

    def close(self) -> None:
        self.logger.close()
        self.env.close()


def adam(params: list, **settings) -> torch.optim.Adam:
    """Adam, fused where torch has it for the parameters' device (torch 2.4+ on the CPU): one step over the
    controller's and critic's 3.9 M weights took 1.6 ms on this CPU against 12.8 for torch's default there, a loop
    over the tensors (10.2 with foreach), and a PPO update takes 8 of them an iteration."""
    try:
        return torch.optim.Adam(params, fused=True, **settings)
    except (RuntimeError, TypeError, ValueError):  # no fused kernel for this device or torch
        return torch.optim.Adam(params, **settings)


def load_optimizer(optimizer: torch.optim.Optimizer, state: dict) -> None:
    """Load an optimizer's state_dict but keep its own implementation switches: a saved group carries its
    `fused` and `foreach`, and a checkpoint from an unfused run would otherwise turn the fused kernel off."""
    switches = [{k: group[k] for k in ("fused", "foreach") if k in group} for group in optimizer.param_groups]
    optimizer.load_state_dict(state)
    for group, own in zip(optimizer.param_groups, switches, strict=True):
        group.update(own)


def _frame_capacity(config: TrainConfig) -> int:
    """Pose frames the ring must hold so no window in use is overwritten: a step writes at most 2 frames per
    env (its new frame, and an initial pose if it reset), and the windows in use span the replay's amp.replay
    windows (amp.replay / N steps when every step is valid), the rollout and one window."""
    n = config.num_envs
    return 2 * (config.amp.replay + (config.amp.window + config.ppo.rollout) * n)


def _pick_device(name: str) -> torch.device:
    """The learner's device: the networks run there; physics and env logic stay on CPU workers."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("run.device is cuda, but torch sees no CUDA device")
    return torch.device(name)


def _bf16_switches(config: TrainConfig, device: torch.device, log) -> tuple[bool, bool]:
    """ppo.bf16 and amp.bf16 as this run uses them: off, with one logged line, where the learner's device has no
    native bfloat16 (emulated, it is many times slower than float32) unless run.slow_bf16."""
    wanted = [name for name, on in (("ppo.bf16", config.ppo.bf16), ("amp.bf16", config.amp.bf16)) if on]
    if not wanted or config.run.slow_bf16 or native_bf16(device):
        return config.ppo.bf16, config.amp.bf16
    log(f"{' and '.join(wanted)}: the learner's {device.type} has no native bfloat16 (an x86 CPU needs AMX or "
        f"AVX512-BF16; emulated it ran ~30x slower than float32), so this run trains in float32 "
        f"(run.slow_bf16=true keeps bfloat16)")  # fmt: skip
    return False, False


def _merge_for_resume(saved: TrainConfig, given: TrainConfig, where: Path) -> TrainConfig:
    """The checkpoint's config with the given run section (limits, checkpoint period, threads, device); any
    other difference is an error, as it would not continue the same run."""
    for section in ("seed", "data", "env", "model", "ppo", "amp"):
        if getattr(saved, section) != getattr(given, section):
            raise ValueError(f"{where}: --resume with a different {section} section than the checkpoint's; "
                             f"resume with the same config, or start a new run folder")  # fmt: skip
    saved.run = given.run
    return saved
