"""How well the physics holds the task, per actuator, physics rate, inertia scale (the armature stand-in) and
solver iterations.

- open loop: PD targets = the clip's next frame, from the clip's first state; control steps held before the
  pelvis drops below 0.5 m or a body other than the feet touches the ground.
- fall: the zero pose tipped 0.3 rad in 8 directions, PD held at the zero pose for 5 s; how many of the 8 falls
  diverge (a DoF faster than 60 rad/s; PyBullet clamps at 100).
- stand: the zero pose on the floor, PD held at it; seconds (up to 10) before the pelvis drops below 0.6 m or a
  body other than the feet touches the ground.
usage: python benchmarks/bench_replay.py
"""

from __future__ import annotations

import math

import numpy as np
import torch

from mhc.augment import loop_to_length
from mhc.kinematics import dof_to_joint_quat
from mhc.layout import LAYOUT
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.rotations import exp_map_to_quat
from mhc.sim.world import BulletWorld, PhysicsConfig, state_from_frames

DIVERGED = 60.0  # rad/s
STANDING_HEIGHT = 0.8815  # m: the zero pose's pelvis with the soles on the floor (0.8314 leg + 0.05 foot)


def held_steps(config: PhysicsConfig, frames: torch.Tensor) -> int:
    targets = dof_to_joint_quat(LAYOUT.view(frames, "dof_pos")).double().numpy()
    world = BulletWorld(1, config)
    try:
        world.reset(0, state_from_frames(frames[:1]))
        held = 0
        for t in range(1, len(targets)):
            world.step(targets[t : t + 1])
            state, contacts = world.read_state(), world.ground_contacts()
            contacts[:, [11, 14]] = False
            if state.root_pos[0, 2] < 0.5 or contacts.any() or state.root_pos[0, 2] > 2.5:  # fell, or blew up
                break
            held = t
        return held
    finally:
        world.close()


def diverged_falls(config: PhysicsConfig, directions: int = 8) -> int:
    frames = torch.zeros(directions, LAYOUT.size)
    LAYOUT.view(frames, "root_pos")[:, 2] = 0.95
    angle = torch.arange(directions) * 2 * math.pi / directions
    axis = torch.stack([angle.cos(), angle.sin(), torch.zeros_like(angle)], -1)
    LAYOUT.view(frames, "root_quat")[:] = exp_map_to_quat(axis * 0.3)
    world = BulletWorld(directions, config)
    try:
        state = state_from_frames(frames)
        for i in range(directions):
            world.reset(i, state, i)
        peak = np.zeros(directions)
        for _ in range(int(5 * config.control_hz)):
            world.step(state.joint_quat)
            peak = np.maximum(peak, np.abs(world.read_state().dof_vel).max(1))
        return int((peak > DIVERGED).sum())
    finally:
        world.close()


def standing_seconds(config: PhysicsConfig, seconds: float = 10.0) -> float:
    frames = torch.zeros(1, LAYOUT.size)
    LAYOUT.view(frames, "root_pos")[:, 2] = STANDING_HEIGHT
    LAYOUT.view(frames, "root_quat")[:, 3] = 1.0
    state = state_from_frames(frames)
    world = BulletWorld(1, config)
    try:
        world.reset(0, state)
        steps = int(seconds * config.control_hz)
        for t in range(steps):
            world.step(state.joint_quat)
            contacts = world.ground_contacts()
            contacts[:, [11, 14]] = False
            if world.read_state().root_pos[0, 2] < 0.6 or contacts.any():
                return t / config.control_hz
        return seconds
    finally:
        world.close()


CONFIGS = (  # (actuator, physics Hz, inertia scale, solver iterations)
    *(("stable_pd", hz, scale, 10) for hz in (60, 120, 240) for scale in (1.0, 3.0, 5.0, 10.0)),
    *(("servo", hz, 5.0, 10) for hz in (60, 120, 240)),
    ("servo", 60, 1.0, 10), ("servo", 60, 5.0, 50), ("servo", 60, 5.0, 150),
)  # fmt: skip
CLIPS = ("humanoid3d_walk", "humanoid3d_run", "humanoid3d_jump", "humanoid3d_spin")


def main() -> None:
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    clips = {c: loop_to_length(dataset.get(c), 300).frames for c in CLIPS}
    held_header = " ".join(f"{c.split('_')[1] + ' held':>10}" for c in CLIPS)
    head = f"{'actuator':>9} {'Hz':>4} {'inertia x':>9} {'iters':>5} {'falls diverged':>15}"
    print(f"{head} {held_header} {'stand s':>8}")
    for actuator, hz, scale, iterations in CONFIGS:
        config = PhysicsConfig(physics_hz=hz, inertia_scale=scale, solver_iterations=iterations, actuator=actuator)
        held = " ".join(f"{held_steps(config, frames):>10}" for frames in clips.values())
        print(f"{actuator:>9} {hz:>4} {scale:>9.0f} {iterations:>5} {diverged_falls(config):>11} / 8 {held} "
              f"{standing_seconds(config):>8.1f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
