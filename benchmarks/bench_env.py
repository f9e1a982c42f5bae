"""Env throughput vs the bare PyBullet loop, random actions, control steps/s per core.

bare loop: N humanoids in one client; per control step stable PD + stepSimulation per substep and the raw state
read (base pose and velocity, joint states, contacts), no env logic. env: the env's step with uniform
random actions (observations, rewards, termination, auto-resets from the M+ sampler included); with P = 2 workers
both ways of splitting it: "physics" (HumanoidVecEnv: the workers run PyBullet, the env logic runs here) and
"sharded" (ShardedVecEnv: each worker runs a whole env of N with its own sampler).
deepmimic: pybullet's own DeepMimic env (pybullet_envs.deep_mimic, walk clip, stable PD, uniform random actions
in its bounds), stepped as its gym wrapper steps it (reward, action, physics substeps to 1/30 s, state, reset on
the episode's end) without the wrapper itself, which needs the old `gym` package; at 60 Hz and at its default 240.
Prints one row per (P workers, N envs per worker), the ratio env / bare and env / DeepMimic at 60 Hz, and the bare
loop with one PyBullet client per humanoid instead of all of a worker's humanoids in one client.
usage: python benchmarks/bench_env.py [--seconds 3] [--actuator stable_pd|servo] [--compiled] [--sizes 1 4 16 64]
       [--workers 1 2]
example: python benchmarks/bench_env.py --compiled --sizes 64 --workers 1   (one row, ~1 min)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import pybullet as p
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.sharded import ShardedVecEnv
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler, shard_seeds
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.quiet import silenced_output
from mhc.sim.world import ACTUATORS, BulletWorld, PhysicsConfig, empty_state


def bare_loop(n: int, seconds: float, physics: PhysicsConfig, clients: int = 1) -> float:
    """The bare loop of n humanoids, all in one client (clients=1) or one humanoid per client (clients=n)."""
    worlds = [BulletWorld(n // clients, physics) for _ in range(clients)]
    state = empty_state(n // clients)
    state.root_pos[:, 2] = 0.9
    for world in worlds:
        for i in range(len(world.humanoids)):
            world.reset(i, state, i)
    targets = [[world.pd_targets(q) for q in state.joint_quat] for world in worlds]
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for world, world_targets in zip(worlds, targets, strict=True):
            world.step_pd_targets(world_targets)
            for h in world.humanoids:
                p.getBasePositionAndOrientation(h.id, physicsClientId=world.client)
                p.getBaseVelocity(h.id, physicsClientId=world.client)
                p.getJointStatesMultiDof(h.id, world.joints, physicsClientId=world.client)
                p.getContactPoints(h.id, world.plane, physicsClientId=world.client)
        steps += 1
    rate = steps * n / (time.perf_counter() - start)
    for world in worlds:
        world.close()
    return rate


def deepmimic_loop(time_step: float, seconds: float) -> float:
    """Control steps/s of pybullet's DeepMimic env at a physics step, one env in this process."""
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
        env = PyBulletDeepMimicEnv(args, False, time_step=time_step, init_strategy=InitializationStrategy.RANDOM)
    low, high = np.array(env.build_action_bound_min(-1)), np.array(env.build_action_bound_max(-1))
    rng = np.random.default_rng(0)
    substeps = int(round(1.0 / 30.0 / time_step))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.calc_reward(-1)
        env.set_action(-1, rng.uniform(low, high))
        for _ in range(substeps):
            env.update(time_step)
        env.record_state(-1)
        if env.is_episode_end():
            env.reset()
        steps += 1
    rate = steps / (time.perf_counter() - start)
    env._pybullet_client.disconnect()
    return rate


def env_loop(samplers: list, n: int, workers: int, seconds: float, config: EnvConfig, mode: str) -> tuple[float, float]:
    """Control steps/s of n * workers envs and the share of env steps that ended an episode. mode "in-process"
    (workers=1), "physics" (HumanoidVecEnv: PyBullet in the workers, env logic here) or "sharded" (whole envs in
    the workers, each with its own sampler)."""
    if mode == "sharded":
        env = ShardedVecEnv(n * workers, samplers[:workers], config)
    else:
        env = HumanoidVecEnv(n * workers, samplers[0], config, workers=workers)
    with env:
        env.reset()
        generator = torch.Generator().manual_seed(0)
        for _ in range(20):  # compiles the kernels (when asked to) outside the timed steps, the dynamic-shape ones
            # at one and at several resets a step
            env.step(torch.rand(env.num_envs, 28, generator=generator) * 2 - 1)
        steps, dones, start = 0, 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            _, _, done, _ = env.step(torch.rand(env.num_envs, 28, generator=generator) * 2 - 1)
            steps += 1
            dones += int(done.sum())
        elapsed = time.perf_counter() - start
    return steps * n * workers / elapsed, dones / max(1, steps * n * workers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--actuator", default="stable_pd", choices=ACTUATORS)
    parser.add_argument("--compiled", action="store_true", help="the env's post-physics work torch.compile'd")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 16, 64], help="N envs per worker")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], choices=[1, 2], help="P worker counts")
    args = parser.parse_args()
    if min(args.sizes) < 1:
        parser.error(f"--sizes must be at least 1 env per worker, got {min(args.sizes)}")
    torch.set_num_threads(1)
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    mplus = MPlus(dataset, build_pairs(dataset, 64))
    for entry in range(len(mplus)):  # M+ entries are built on first use: build them all before any timing
        mplus.get(entry)
    samplers = [EpisodeSampler(mplus, p_fallen=0.0, seed=seed) for seed in shard_seeds(0, 2)]
    deepmimic = {hz: deepmimic_loop(1.0 / hz, args.seconds) for hz in (60, 240)}
    print(f"cores available: {os.cpu_count()}; physics 60 Hz, control 30 Hz, solver iterations 10, {args.actuator}, "
          f"post-physics {'compiled' if args.compiled else 'eager'}")
    print(f"pybullet's DeepMimic env, control steps/s per core: {deepmimic[60]:.0f} at 60 Hz, "
          f"{deepmimic[240]:.0f} at 240 Hz")  # fmt: skip
    print(f"{'P':>2} {'N/worker':>8} {'env mode':>10} {'bare /s/core':>13} {'env /s/core':>12} {'env/bare':>9} "
          f"{'env/DeepMimic':>14} {'resets/step':>12}")  # fmt: skip
    physics = PhysicsConfig(actuator=args.actuator)
    bare = {n: bare_loop(n, args.seconds, physics) for n in args.sizes}
    own = {n: bare_loop(n, args.seconds, physics, clients=n) for n in args.sizes if n > 1}
    config = EnvConfig(compiled=args.compiled, physics=physics)
    for workers, modes in ((1, ("in-process",)), (2, ("physics", "sharded"))):
        if workers not in args.workers:
            continue
        for n in args.sizes:
            for mode in modes:
                rate, resets = env_loop(samplers, n, workers, args.seconds, config, mode)
                per_core = rate / workers
                print(f"{workers:>2} {n:>8} {mode:>10} {bare[n]:>13.0f} {per_core:>12.0f} {per_core / bare[n]:>9.2f} "
                      f"{per_core / deepmimic[60]:>14.2f} {resets:>12.3f}")  # fmt: skip
    print("bare loop, one client per humanoid instead of one per worker, steps/s: "
          + ", ".join(f"N={n} {own[n]:.0f} ({own[n] / bare[n]:.2f}x)" for n in own))  # fmt: skip


if __name__ == "__main__":
    main()
