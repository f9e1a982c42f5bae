"""Env throughput vs the bare PyBullet loop, random actions, control steps/s per core.

Two bare loops, each per control step stable PD + stepSimulation per substep and the raw state read (base pose
and velocity, joint states, contacts) with no env logic, with PyBullet's own stable PD call per humanoid and
its Python functions (the bare loop is PyBullet's limit as its Python API reaches it; --bare-solver batched gives
them the env's batched stable PD instead; the env reads, sends torques and steps through PyBullet's C API,
mhc.sim.bullet_api, where it is reachable):
- replay (ReplayLoop, the reference for env / replay): the env's own PyBullet work replayed, its targets and its
  resets, recorded from an env of N stepping the same random actions, so its humanoids go through the env's
  physics states: upright starts, falls that end at their first touch of the ground;
- settled (BareLoop, the reference of stops 1-18): N humanoids with PD held at the zero pose, timed once they
  have fallen and lie still (2 s: while they fall it runs 5-10 % faster). Lying humanoids cost PyBullet more than
  the env's: at N = 64 the env's physics took 0.87 of this loop's, at N = 16 0.59 (bench_env_parts.py), so env /
  settled flatters the env.
env: the env's step with uniform random actions (observations, rewards, termination, auto-resets from the M+
sampler included); with P = 2 processes both ways of splitting it: "physics" (HumanoidVecEnv: this process
and a worker each run the PyBullet of N, the env logic of all runs here) and "sharded" (ShardedVecEnv: this
process and a worker each run a whole env of N with its own sampler); and "collect": the env (in process, or with
P = 2 sharded) stepped by its collect, 32 steps a call with the same random actions as its policy's inputs, as the
trainer's rollout runs it (in a sharded env each shard steps with no exchange between steps, mhc.env.collect).
deepmimic: pybullet's own DeepMimic env (pybullet_envs.deep_mimic, walk clip, stable PD, uniform random actions
in its bounds), stepped as its gym wrapper steps it (reward, action, physics substeps to 1/30 s, state, reset on
the episode's end) without the wrapper itself, which needs the old `gym` package; at 60 Hz and at its default 240.
Prints one row per (P workers, N envs per worker): the env, the two bare loops and DeepMimic's env at 60 Hz run
in turn in 0.5 s slices, so they share the machine's moments (its speed drifts by 10 % and more within a run),
and the ratios are medians over the slices. With P = 2 the reference loops run as P processes side by side too
(per core: their steps over P), since processes sharing the cores slow each other; the first row of each N also
runs one replay alone, and a line gives how fast the P side by side ran per core against it. Then the settled
loop with one PyBullet client per humanoid instead of all of a worker's humanoids in one client, interleaved the
same way.
The env computes stable PD as its config does (--solver: batched by default, mhc.sim.stable_pd; bullet: PyBullet's
call per humanoid, as the bare loops).
usage: python benchmarks/bench_env.py [--seconds 3] [--actuator stable_pd|servo] [--solver batched|bullet]
       [--bare-solver bullet|batched] [--eager] [--sizes 1 4 16 64] [--workers 1 2]
example: python benchmarks/bench_env.py --sizes 64 --workers 1   (one row, ~1 min)
"""

from __future__ import annotations

import argparse
import os
import pickle
import statistics
import sys
import tempfile
import time
from dataclasses import replace

import pybullet as p
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.collect import GivenActions
from mhc.env.sharded import ShardedVecEnv
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler, shard_seeds
from mhc.ipc import spawn_worker, stop_workers
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.quiet import silenced_output
from mhc.sim.world import ACTUATORS, STABLE_PD_SOLVERS, BulletWorld, PhysicsConfig, empty_state

SETTLE_SECONDS = 2.0
WARMUP_SECONDS = 0.1


def embedded_mplus() -> MPlus:
    """M+ of the embedded DeepMimic dataset with every entry built: entries are built on first use, and a benchmark
    builds them all before any timing."""
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    mplus = MPlus(dataset, build_pairs(dataset, 64))
    for entry in range(len(mplus)):
        mplus.get(entry)
    return mplus


def raw_reads(world: BulletWorld) -> None:
    """The state read with no conversions: what PyBullet gives of every humanoid's base, joints and contacts."""
    c = world.client
    for h in world.humanoids:
        p.getBasePositionAndOrientation(h.id, physicsClientId=c)
        p.getBaseVelocity(h.id, physicsClientId=c)
        p.getJointStatesMultiDof(h.id, world.joints, physicsClientId=c)
        p.getContactPoints(h.id, world.plane, physicsClientId=c)


def record_commands(world: BulletWorld, steps: list) -> None:
    """From now on, each control step of `world` appends (its PD targets as PyBullet takes them, []) to `steps`,
    and each reset after it adds its PyBullet commands to that list (the world's methods wrapped on this instance)."""
    step_flat, reset_many = world.step_flat, world.reset_many

    def recorded_step(targets):
        steps.append((world.cut_targets(targets), []))
        step_flat(targets)

    def recorded_reset(indices, state, rows):
        steps[-1][1].extend(world.reset_commands(indices, state, rows))
        reset_many(indices, state, rows)

    world.step_flat, world.reset_many = recorded_step, recorded_reset


class ReplayLoop:
    """The env's own PyBullet work with none of its logic. An in-process env of n envs (eager; episodes from
    `source`, an episode source pickled with plain pickle: a copy, and one that reaches a spawned worker, whose own
    pickling would pass its tensors as shared file descriptors) steps uniform random actions for record_steps
    control steps, after warm_steps that stagger its episodes, while its world's commands are recorded: each step's
    PD targets, and the resets of the envs that ended after it. A world of n humanoids restored from the env
    world's snapshot then replays them, each step with the bare loop's raw reads, from the start again when they
    run out. Its humanoids go through the env's physics states, where the settled BareLoop's lie still."""

    def __init__(self, n: int, source: bytes, config: EnvConfig, record_steps: int = 300, warm_steps: int = 30):
        self.n, self.next, self.steps = n, 0, []
        env = HumanoidVecEnv(n, pickle.loads(source), replace(config, compiled=False))
        generator = torch.Generator().manual_seed(0)
        env.reset()
        for _ in range(warm_steps):
            env.step(torch.rand(n, 28, generator=generator) * 2 - 1)
        with tempfile.TemporaryDirectory() as scratch:
            snapshot = f"{scratch}/start.bullet"
            env.pool.world.save_snapshot(snapshot)
            record_commands(env.pool.world, self.steps)
            for _ in range(record_steps):
                env.step(torch.rand(n, 28, generator=generator) * 2 - 1)
            env.close()
            self.world = BulletWorld(n, config.physics, c_api=False)
            self.world.restore_snapshot(snapshot)
        self.start = p.saveState(physicsClientId=self.world.client)

    def run(self, seconds: float) -> tuple[int, float]:
        """Control steps (of all humanoids) and seconds taken, replaying for about `seconds`."""
        steps, start, world = 0, time.perf_counter(), self.world
        while time.perf_counter() - start < seconds:
            if self.next == len(self.steps):
                p.restoreState(self.start, physicsClientId=world.client)
                world.state_changed()
                self.next = 0
            targets, resets = self.steps[self.next]
            self.next += 1
            world.step_pd_targets(targets)
            raw_reads(world)
            world.apply_resets(resets)
            steps += 1
        return steps * self.n, time.perf_counter() - start

    def close(self) -> None:
        self.world.close()


class BareLoop:
    """The settled bare loop of n humanoids, all in one client (clients=1) or one humanoid per client (clients=n):
    PD held at the zero pose, timed once the humanoids have fallen and lie still."""

    def __init__(self, n: int, physics: PhysicsConfig, clients: int = 1):
        self.n = n
        self.worlds = [BulletWorld(n // clients, physics, c_api=False) for _ in range(clients)]
        state = empty_state(n // clients)
        state.root_pos[:, 2] = 0.9
        for world in self.worlds:
            for i in range(len(world.humanoids)):
                world.reset(i, state, i)
        self.targets = [[world.pd_targets(q) for q in state.joint_quat] for world in self.worlds]
        # the humanoids fall and settle first: while they fall (~1 s) the loop runs 5-10 % faster than once they
        # lie, and rows interleave with whatever state the loop has reached, so every timed slice sees it settled
        self.run(SETTLE_SECONDS)

    def run(self, seconds: float) -> tuple[int, float]:
        """Control steps (of all humanoids) and seconds taken, stepping for about `seconds`."""
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            for world, world_targets in zip(self.worlds, self.targets, strict=True):
                world.step_pd_targets(world_targets)
                raw_reads(world)
            steps += 1
        return steps * self.n, time.perf_counter() - start

    def close(self) -> None:
        for world in self.worlds:
            world.close()


class DeepMimicLoop:
    """pybullet's DeepMimic env at a physics step, one env in this process."""

    def __init__(self, time_step: float):
        import importlib.util
        import types

        import numpy as np
        import pybullet_data

        if "pybullet_envs" not in sys.modules:  # its __init__ registers gym envs and needs the old `gym`; skip it
            package = types.ModuleType("pybullet_envs")
            package.__path__ = list(importlib.util.find_spec("pybullet_envs").submodule_search_locations)
            sys.modules["pybullet_envs"] = package
        from pybullet_envs.deep_mimic.env.pybullet_deep_mimic_env import InitializationStrategy, PyBulletDeepMimicEnv
        from pybullet_utils.arg_parser import ArgParser

        with silenced_output():  # it prints its settings, and its URDF importer warns on the C side
            args = ArgParser()
            args.load_file(f"{pybullet_data.getDataPath()}/args/run_humanoid3d_walk_args.txt")
            self.env = PyBulletDeepMimicEnv(args, False, time_step=time_step,
                                            init_strategy=InitializationStrategy.RANDOM)  # fmt: skip
        self.low = np.array(self.env.build_action_bound_min(-1))
        self.high = np.array(self.env.build_action_bound_max(-1))
        self.rng = np.random.default_rng(0)
        self.time_step, self.substeps = time_step, round(1.0 / 30.0 / time_step)

    def run(self, seconds: float) -> tuple[int, float]:
        """Control steps and seconds taken, stepping as its gym wrapper steps it, for about `seconds`."""
        env, steps, start = self.env, 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            env.calc_reward(-1)
            env.set_action(-1, self.rng.uniform(self.low, self.high))
            for _ in range(self.substeps):
                env.update(self.time_step)
            env.record_state(-1)
            if env.is_episode_end():
                env.reset()
            steps += 1
        return steps, time.perf_counter() - start

    def close(self) -> None:
        self.env._pybullet_client.disconnect()


def _loop_worker(conn, loop_class, args: tuple) -> None:
    """One loop_class(*args) in this process: runs it for the seconds it is sent, answers (steps, seconds)."""
    try:
        loop = loop_class(*args)
    except Exception as error:  # noqa: BLE001 (the worker's output goes nowhere: reported through the pipe)
        conn.send(f"{loop_class.__name__} failed in its worker: {type(error).__name__}: {error}")
        return
    conn.send(None)
    try:
        while (seconds := conn.recv()) is not None:
            conn.send(loop.run(seconds))
    finally:
        loop.close()


class LoopWorkers:
    """`workers` copies of loop_class(*args), each in its own process, run side by side: what P env workers are
    compared with, since loops sharing this machine's cores slow each other (the bare loop's two workers on 2
    cores ran 93 % as fast each as one alone, the issue measured). run() gives the steps of all of them."""

    def __init__(self, loop_class, args: tuple, workers: int):
        self.procs, self.conns = [], []
        for _ in range(workers):
            proc, conn = spawn_worker(_loop_worker, loop_class, args)
            self.procs.append(proc)
            self.conns.append(conn)
        failed = [error for error in (conn.recv() for conn in self.conns) if error is not None]
        if failed:
            self.close()
            raise RuntimeError(failed[0])

    def run(self, seconds: float) -> tuple[int, float]:
        start = time.perf_counter()
        for conn in self.conns:
            conn.send(seconds)
        steps = sum(conn.recv()[0] for conn in self.conns)
        return steps, time.perf_counter() - start

    def close(self) -> None:
        stop_workers(self.conns, self.procs, None, timeout=10)


ACTION_BANK_STEPS = 256


class EnvLoop:
    """An env (any with HumanoidVecEnv's reset and step) stepped with uniform random actions, drawn ahead for
    ACTION_BANK_STEPS steps and cycled (episodes last ~20 steps under them): drawn each step (torch.rand, its
    scaling, a torch sum of the dones) they took ~30 us of a step at N = 1 in a live loop (after the physics, small
    torch calls run several times slower), which is the harness's work, not the env's; the replay draws nothing."""

    def __init__(self, env):
        self.env = env
        self.env.reset()
        generator = torch.Generator().manual_seed(0)
        self.actions = list((torch.rand(ACTION_BANK_STEPS, env.num_envs, 28, generator=generator) * 2 - 1).unbind(0))
        self.steps, self.dones, self._next = 0, 0, 0
        for _ in range(20):  # compiles the kernels (when asked to) outside the timed steps
            self._step()

    def _step(self) -> int:
        action, self._next = self.actions[self._next], (self._next + 1) % ACTION_BANK_STEPS
        _, _, done, _ = self.env.step(action)
        return int(done.numpy().sum())

    def run(self, seconds: float) -> tuple[int, float]:
        """Env steps (of all envs) and seconds taken, stepping for about `seconds`."""
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            self.dones += self._step()
            steps += 1
        self.steps += steps * self.env.num_envs
        return steps * self.env.num_envs, time.perf_counter() - start

    def close(self) -> None:
        self.env.close()


COLLECT_STEPS = 32  # the default config's rollout


class CollectLoop(EnvLoop):
    """An env stepped by collect (mhc.env.collect), COLLECT_STEPS steps a call, with the same random actions as
    EnvLoop's as the policy's inputs (GivenActions): in a sharded env each shard steps its envs with no exchange
    between steps; the trainer's rollout runs this way."""

    def __init__(self, env):
        super().__init__(env)
        self.inputs = torch.stack(self.actions).split(COLLECT_STEPS)
        self.obs, self._chunk = env.reset(), 0

    def run(self, seconds: float) -> tuple[int, float]:
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            inputs, self._chunk = self.inputs[self._chunk], (self._chunk + 1) % len(self.inputs)
            trajectory = self.env.collect(self.obs, GivenActions(), inputs)
            self.obs = trajectory.obs[-1]
            self.dones += int(trajectory.flags[:, 3].sum())
            steps += inputs.shape[0]
        self.steps += steps * self.env.num_envs
        return steps * self.env.num_envs, time.perf_counter() - start


def build_env(samplers: list, n: int, workers: int, config: EnvConfig, mode: str):
    """n * workers envs: mode "in-process" (workers=1), "physics" (HumanoidVecEnv: PyBullet split over this
    process and workers - 1 spawned, env logic here), "sharded" (whole envs, each with its own sampler, one
    here and workers - 1 in spawned workers) or "collect" (the sharded env with workers > 1, else the in-process
    one, stepped by CollectLoop)."""
    if mode == "sharded" or (mode == "collect" and workers > 1):
        return ShardedVecEnv(n * workers, samplers[:workers], config)
    return HumanoidVecEnv(n * workers, samplers[0], config, workers=workers)


def interleaved(loops: dict, seconds: float, slice_seconds: float = 0.5,
                warmup_seconds: float = WARMUP_SECONDS) -> dict[str, list[float]]:  # fmt: skip
    """Rates (steps/s) of each loop in alternating slices of ~slice_seconds, ~seconds of each in all: this
    machine's speed drifts by 10 % and more between runs, so loops compared in one row share its moments. Each
    slice starts with warmup_seconds of untimed steps: worker processes idle while the other loops run, and this
    VM's idle virtual CPUs come back slow (see mhc.ipc.receive)."""
    rates = {name: [] for name in loops}
    for _ in range(max(1, round(seconds / slice_seconds))):
        for name, loop in loops.items():
            loop.run(warmup_seconds)
            steps, elapsed = loop.run(slice_seconds)
            rates[name].append(steps / elapsed)
    return rates


def _ratio(rates: dict[str, list[float]], a: str, b: str) -> float:
    """The median over slices of loop a's rate over loop b's (slices of one round run back to back)."""
    return statistics.median(x / y for x, y in zip(rates[a], rates[b], strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--actuator", default="stable_pd", choices=ACTUATORS)
    parser.add_argument("--solver", default="batched", choices=STABLE_PD_SOLVERS, help="the env's stable PD")
    parser.add_argument("--bare-solver", default="bullet", choices=STABLE_PD_SOLVERS, help="the bare loops' stable PD")
    parser.add_argument("--eager", action="store_true", help="the env's eager torch kernels, not its numba ones")
    parser.add_argument("--compiled", action="store_true", help=argparse.SUPPRESS)  # the default; older commands
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 16, 64], help="N envs per worker")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], choices=[1, 2], help="P worker counts")
    args = parser.parse_args()
    if min(args.sizes) < 1:
        parser.error(f"--sizes must be at least 1 env per worker, got {min(args.sizes)}")
    torch.set_num_threads(1)
    mplus = embedded_mplus()
    samplers = [EpisodeSampler(mplus, p_fallen=0.0, seed=seed) for seed in shard_seeds(0, 2)]
    physics = PhysicsConfig(actuator=args.actuator, stable_pd_solver=args.bare_solver)  # the bare loops'
    config = EnvConfig(compiled=not args.eager, physics=replace(physics, stable_pd_solver=args.solver))
    bare_config = replace(config, physics=physics)
    deepmimic, bare = DeepMimicLoop(1.0 / 60.0), {n: BareLoop(n, physics) for n in args.sizes}
    recorded = pickle.dumps(samplers[0])  # the replays' episode source
    replay = {n: ReplayLoop(n, recorded, bare_config) for n in args.sizes}
    deepmimic_240 = DeepMimicLoop(1.0 / 240.0)
    steps, elapsed = deepmimic_240.run(args.seconds)
    deepmimic_240.close()
    print(f"cores available: {os.cpu_count()}; physics 60 Hz, control 30 Hz, solver iterations 10, {args.actuator} "
          f"(the env's stable PD: {args.solver}; the bare loops': {args.bare_solver}), "
          f"env kernels {'eager' if args.eager else 'compiled'}; each row interleaves the env, the replay of its "
          f"PyBullet work, the settled bare loop and DeepMimic's env at 60 Hz in 0.5 s slices ({args.seconds:g} s of "
          f"each), ratios are medians over the slices")  # fmt: skip
    print(f"pybullet's DeepMimic env at its default 240 Hz: {steps / elapsed:.0f} control steps/s")
    print(f"{'P':>2} {'N/worker':>8} {'env mode':>10} {'env /s/core':>12} {'replay /s/core':>15} {'env/replay':>11} "
          f"{'settled /s/core':>16} {'env/settled':>12} {'DeepMimic /s/core':>18} {'env/DeepMimic':>14} "
          f"{'resets/step':>12}")  # fmt: skip
    median = statistics.median
    scaling = {}
    for workers, modes in ((1, ("in-process", "collect")), (2, ("physics", "sharded", "collect"))):
        if workers not in args.workers:
            continue
        # P > 1: P copies of each reference loop side by side, each in its own process, as the env's workers run
        side = LoopWorkers(DeepMimicLoop, (1.0 / 60.0,), workers) if workers > 1 else deepmimic
        for n in args.sizes:
            replay_side = LoopWorkers(ReplayLoop, (n, recorded, bare_config), workers) if workers > 1 else replay[n]
            bare_side = LoopWorkers(BareLoop, (n, physics), workers) if workers > 1 else bare[n]
            for mode in modes:
                env = (CollectLoop if mode == "collect" else EnvLoop)(build_env(samplers, n, workers, config, mode))
                loops = {"env": env, "replay": replay_side, "bare": bare_side, "deepmimic": side}
                if workers > 1 and mode == modes[0]:
                    loops["replay alone"] = replay[n]
                rates = interleaved(loops, args.seconds)
                env.close()
                per_core = {name: [rate / (1 if name == "replay alone" else workers) for rate in r]
                            for name, r in rates.items()}  # fmt: skip
                if "replay alone" in per_core:
                    scaling[(workers, n)] = _ratio(per_core, "replay", "replay alone")
                print(f"{workers:>2} {n:>8} {mode:>10} {median(per_core['env']):>12.0f} "
                      f"{median(per_core['replay']):>15.0f} {_ratio(per_core, 'env', 'replay'):>11.2f} "
                      f"{median(per_core['bare']):>16.0f} {_ratio(per_core, 'env', 'bare'):>12.2f} "
                      f"{median(per_core['deepmimic']):>18.0f} {_ratio(per_core, 'env', 'deepmimic'):>14.2f} "
                      f"{env.dones / max(1, env.steps):>12.3f}")  # fmt: skip
            if workers > 1:
                replay_side.close()
                bare_side.close()
        if workers > 1:
            side.close()
    if scaling:
        print("replays side by side, per core against one alone: "
              + ", ".join(f"P={w} N={n} {r:.2f}" for (w, n), r in scaling.items()))  # fmt: skip
    own = {}
    for n in (n for n in args.sizes if n > 1):
        loop = BareLoop(n, physics, clients=n)
        rates = interleaved({"own": loop, "bare": bare[n]}, args.seconds)
        loop.close()
        own[n] = (median(rates["own"]), median(o / b for o, b in zip(rates["own"], rates["bare"], strict=True)))
    print("settled loop, one client per humanoid instead of one per worker, steps/s: "
          + ", ".join(f"N={n} {rate:.0f} ({ratio:.2f}x)" for n, (rate, ratio) in own.items()))  # fmt: skip
    for loop in (deepmimic, *bare.values(), *replay.values()):
        loop.close()


if __name__ == "__main__":
    main()
