"""Training configuration: nested dataclasses read from YAML, with dotted overrides ("ppo.lr=1e-4").

Unknown keys and wrong types are errors naming the file and the key, so a typo never silently trains the
default. The resolved config (file + overrides) is saved beside every checkpoint.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from mhc.sim.world import ACTUATORS, STABLE_PD_SOLVERS, PhysicsConfig


@dataclass
class DataConfig:
    """dataset: a prepared dataset .npz or a manifest name ("deepmimic"); clips: keep only these clip names
    (empty = all); mplus: add M+'s upper/lower-body combinations (rotations are always applied by the sampler);
    fallen_bank: a bank .npz, or empty to build `fallen_count` poses into the run folder."""

    dataset: str = "deepmimic"
    clips: list = field(default_factory=list)
    mplus: bool = True
    fallen_bank: str = ""
    fallen_count: int = 128


@dataclass
class EnvSection:
    """envs_per_worker × workers envs; the rest as in mhc.env.vec_env.EnvConfig. p_fallen: share of episodes
    starting from a fallen pose; masks: sample the paper's masks (off = always the `full` preset); p_joint_mask:
    share of masks with joint-level masking; piece_min/max: directive piece lengths in frames; actuator,
    solver_iterations: the physics' (mhc.sim.world.PhysicsConfig), kept with the checkpoint so evaluation and
    playback run the controller in the physics it was trained in; stable_pd_solver: who computes stable PD
    ("batched": all humanoids in one compiled call, the energy cost from the applied torques; "bullet": PyBullet's
    call per humanoid, the same physics within 1e-9, the energy from the PD-law estimate); compiled: the env's
    compiled kernels (EnvConfig.compiled: the action map, the post-physics work and the observations as numba
    loops; a checkpoint written before the key loads with them off, as it ran); caller_shard: with workers > 1,
    the trainer's process steps one worker's share of the envs itself (mhc.env.sharded; the results are the same
    either way)."""

    envs_per_worker: int = 32
    workers: int = 1
    horizon: int = 10
    episode_length: int = 300
    no_termination_fraction: float = 0.1
    p_fallen: float = 0.1
    masks: bool = True
    p_joint_mask: float = 0.5
    piece_min: int = 120
    piece_max: int = 240
    actuator: str = "stable_pd"
    stable_pd_solver: str = "batched"
    solver_iterations: int = 10
    compiled: bool = True
    caller_shard: bool = True

    def physics(self) -> PhysicsConfig:
        """The physics settings of this env section."""
        return PhysicsConfig(solver_iterations=self.solver_iterations, actuator=self.actuator,
                             stable_pd_solver=self.stable_pd_solver)  # fmt: skip


@dataclass
class ModelConfig:
    """Hidden sizes of the controller (directive encoder → policy head), the critic and the discriminators;
    log_std: the fixed action log-std; separate_discriminators: one network per part instead of one scored
    under the five part masks."""

    encoder: list = field(default_factory=lambda: [1024, 512])
    policy: list = field(default_factory=lambda: [1024, 1024])
    critic: list = field(default_factory=lambda: [1024, 1024])
    discriminator: list = field(default_factory=lambda: [1024, 512])
    log_std: float = -2.9
    separate_discriminators: bool = False


@dataclass
class PPOConfig:
    """rollout: control steps per env per iteration; bf16: run the update's forward and backward passes in
    bfloat16 autocast where the learner's device computes bfloat16 natively (2.7x faster at batch 1,024 on an
    AMX unit; elsewhere float32, see run.slow_bf16), with the ratio's baseline
    log-probabilities recomputed in bf16 first (mhc.train.ppo.behaviour_log_probs), and act in the rollout with a
    bf16 copy of the controller (mhc.train.networks.ActingController: the rollout 12-13 % faster)."""

    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    lr: float = 2e-5
    rollout: int = 32
    epochs: int = 5
    minibatch: int = 4096
    max_grad_norm: float = 1.0
    value_coef: float = 2.5
    bound_coef: float = 10.0
    bf16: bool = False


@dataclass
class AMPConfig:
    """window: frames per discriminator input; replay: windows kept of the controller's past; batch: windows
    per side per discriminator step; steps: discriminator steps per iteration; clamp_reward: floor the total
    reward at 0, as a negative step reward with early termination teaches the controller to fall sooner;
    energy_weight: scales the energy cost c (1 = the paper's 0.01 |Δa| + 0.0002 |τ|); bf16: score and train
    the discriminators in bfloat16 autocast (where native, as ppo.bf16)."""

    window: int = 10
    lr: float = 1e-5
    grad_penalty: float = 5.0
    logit_reg: float = 0.05
    weight_decay: float = 1e-4
    replay: int = 100_000
    batch: int = 512
    steps: int = 4
    tracking_weight: float = 0.5
    style_weight: float = 0.5
    clamp_reward: bool = True
    energy_weight: float = 1.0
    bf16: bool = False


@dataclass
class RunConfig:
    """Stopping (max_samples, max_time seconds; 0 = no limit), checkpoint period in iterations, threads (0 =
    torch's default), rollout_threads (torch threads for the rollout's forward passes, 0 = threads: on 2 cores
    one thread was 7 % faster end to end, as a second one competes with the env workers), device ("cpu",
    "cuda" or "auto"), slow_bf16 (run ppo.bf16 and amp.bf16 even where the learner's device has no native
    bfloat16, mhc.train.networks.native_bf16: emulated, a layer's forward and backward took 30x float32's on an
    AVX2-only CPU; off, such a run trains in float32 and logs so)."""

    max_samples: int = 0
    max_time: float = 0.0
    checkpoint_every: int = 10
    threads: int = 0
    rollout_threads: int = 1
    device: str = "cpu"
    slow_bf16: bool = False


@dataclass
class TrainConfig:
    seed: int = 0
    data: DataConfig = field(default_factory=DataConfig)
    env: EnvSection = field(default_factory=EnvSection)
    model: ModelConfig = field(default_factory=ModelConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    amp: AMPConfig = field(default_factory=AMPConfig)
    run: RunConfig = field(default_factory=RunConfig)

    @property
    def num_envs(self) -> int:
        return self.env.envs_per_worker * self.env.workers


def _build(cls, values: dict, where: str):
    """An instance of dataclass cls from a dict, recursing into nested sections; errors name the key."""
    if not isinstance(values, dict):
        raise ValueError(f"{where or 'top level'}: expected a mapping, got {type(values).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        section = f"in {where} " if where else ""
        raise ValueError(f"unknown key(s) {section}{unknown}; valid: {sorted(known)}")
    kwargs = {}
    defaults = cls()
    for name, value in values.items():
        default = getattr(defaults, name)
        key = f"{where}.{name}" if where else name
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, key)
        else:
            kwargs[name] = _coerce(value, default, key)
    return cls(**kwargs)


def _coerce(value, default, key: str):
    """value checked against the default's type (ints accepted for floats)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{key}: expected true/false, got {value!r}")
        return value
    if isinstance(default, (int, float)):
        if isinstance(value, str):  # YAML reads "1e-3" (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key}: expected a number, got {value!r}")
        if isinstance(default, int) and not float(value).is_integer():
            raise ValueError(f"{key}: expected an integer, got {value!r}")
        return type(default)(value)
    if isinstance(default, list):
        if not isinstance(value, list):
            raise ValueError(f"{key}: expected a list, got {value!r}")
        return value
    return "" if value is None else str(value)


def _set_dotted(tree: dict, dotted: str, value) -> None:
    node = tree
    *parents, leaf = dotted.split(".")
    for part in parents:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ValueError(f"override {dotted}: {part} is not a section")
    node[leaf] = value


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> TrainConfig:
    """The config of a YAML file (defaults where it is silent) with dotted-key overrides applied on top."""
    tree: dict = {}
    where = str(path) if path else "config"
    if path:
        try:
            tree = yaml.safe_load(Path(path).read_text()) or {}
        except FileNotFoundError:
            raise ValueError(f"{path}: no such config file") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML ({exc})".replace("\n", " ")) from None
    try:
        for key, value in (overrides or {}).items():
            _set_dotted(tree, key, yaml.safe_load(value) if isinstance(value, str) else value)
        config = _build(TrainConfig, tree, "")
        _check(config)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return config


def _check(config: TrainConfig) -> None:
    problems = []
    if config.env.envs_per_worker < 1 or config.env.workers < 1:
        problems.append("env.envs_per_worker and env.workers must be at least 1")
    if config.ppo.rollout < 1 or config.ppo.epochs < 1 or config.ppo.minibatch < 1:
        problems.append("ppo.rollout, ppo.epochs and ppo.minibatch must be at least 1")
    if config.amp.window < 2:
        problems.append("amp.window must be at least 2")
    if config.env.actuator not in ACTUATORS:
        problems.append(f"env.actuator must be one of {', '.join(ACTUATORS)}, got {config.env.actuator!r}")
    if config.env.stable_pd_solver not in STABLE_PD_SOLVERS:
        problems.append(f"env.stable_pd_solver must be one of {', '.join(STABLE_PD_SOLVERS)}, got "
                        f"{config.env.stable_pd_solver!r}")  # fmt: skip
    if config.env.solver_iterations < 1:
        problems.append("env.solver_iterations must be at least 1")
    if config.run.device not in ("cpu", "cuda", "auto"):
        problems.append(f"run.device must be cpu, cuda or auto, got {config.run.device!r}")
    if problems:
        raise ValueError("; ".join(problems))


def config_to_dict(config: TrainConfig) -> dict:
    """Plain data (what is saved as config.yaml and inside checkpoints)."""
    return dataclasses.asdict(config)


def config_from_dict(values: dict, where: str = "checkpoint") -> TrainConfig:
    """The inverse of config_to_dict, checked. A config saved before env.compiled (its runs ran the eager env)
    loads with it off: a resumed run steps the env as it did."""
    env = values.get("env") if isinstance(values, dict) else None
    if isinstance(env, dict) and "compiled" not in env:
        values = {**values, "env": {**env, "compiled": False}}
    try:
        return _build(TrainConfig, values, "")
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
