"""Env throughput vs the bare PyBullet loop, random actions, control steps/s per core.

bare loop: N humanoids in one client; per control step stable PD + stepSimulation per substep and the raw state
read (base pose and velocity, joint states, contacts), no env logic. env: HumanoidVecEnv.step with uniform
random actions (observations, rewards, termination, auto-resets from the M+ sampler included).
Prints one row per (P workers, N envs per worker) and the ratio env / bare.
usage: python benchmarks/bench_env.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import os
import time

import pybullet as p
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.sim.world import BulletWorld, PhysicsConfig, empty_state


def bare_loop(n: int, seconds: float) -> float:
    world = BulletWorld(n, PhysicsConfig())
    state = empty_state(n)
    state.root_pos[:, 2] = 0.9
    for i in range(n):
        world.reset(i, state, i)
    targets = [world.pd_targets(q) for q in state.joint_quat]
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        world.step_pd_targets(targets)
        for h in world.humanoids:
            p.getBasePositionAndOrientation(h.id, physicsClientId=world.client)
            p.getBaseVelocity(h.id, physicsClientId=world.client)
            p.getJointStatesMultiDof(h.id, world.joints, physicsClientId=world.client)
            p.getContactPoints(h.id, world.plane, physicsClientId=world.client)
        steps += 1
    rate = steps * n / (time.perf_counter() - start)
    world.close()
    return rate


def env_loop(sampler, n: int, workers: int, seconds: float) -> tuple[float, float]:
    with HumanoidVecEnv(n * workers, sampler, EnvConfig(), workers=workers) as env:
        env.reset()
        generator = torch.Generator().manual_seed(0)
        steps, dones, start = 0, 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            _, _, done, _ = env.step(torch.rand(env.num_envs, 28, generator=generator) * 2 - 1)
            steps += 1
            dones += int(done.sum())
        elapsed = time.perf_counter() - start
    return steps * n * workers / elapsed, dones / max(1, steps * n * workers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    sampler = EpisodeSampler(MPlus(dataset, build_pairs(dataset, 64)), p_fallen=0.0, seed=0)
    print(f"cores available: {os.cpu_count()}; physics 60 Hz, control 30 Hz, solver iterations 10")
    print(f"{'P':>2} {'N/worker':>8} {'bare /s/core':>13} {'env /s/core':>12} {'env/bare':>9} {'resets/step':>12}")
    bare = {n: bare_loop(n, args.seconds) for n in (1, 4, 16, 64)}
    for workers in (1, 2):
        for n in (1, 4, 16, 64):
            rate, resets = env_loop(sampler, n, workers, args.seconds)
            per_core = rate / workers
            print(f"{workers:>2} {n:>8} {bare[n]:>13.0f} {per_core:>12.0f} {per_core / bare[n]:>9.2f} {resets:>12.3f}")
    print(
        "reference, measured earlier on this machine class (issue 4): pybullet's DeepMimic env 1,550-1,650/s "
        "per core at 60 Hz, 612-662 at its default 240 Hz"
    )


if __name__ == "__main__":
    main()
