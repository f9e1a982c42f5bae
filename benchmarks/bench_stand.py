"""Which dataset poses stand with PD held at them, per actuator, physics rate and solver iterations.

Candidates: every 2nd frame of the embedded clips with both feet within 12 cm of the floor, the pelvis above
0.7 m and moving slower than 0.3 m/s, reset with zero velocities. Each is held for 10 s; a pose falls when the
pelvis drops below 0.6 m or a body other than the feet touches the ground. Prints, per setting, how many stood
and the longest-standing frames.
usage: python benchmarks/bench_stand.py   (~90 s on 2 cores)
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mhc.humanoid.spec import body_index
from mhc.layout import LAYOUT
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.sim.world import BulletWorld, PhysicsConfig, state_from_frames

SECONDS = 10.0
FEET = [body_index("right_foot"), body_index("left_foot")]
# (actuator, physics Hz, solver iterations, gain scale)
CONFIGS = (("stable_pd", 60, 10, 1.0), ("stable_pd", 60, 10, 4.0), ("stable_pd", 120, 10, 1.0),
           ("stable_pd", 240, 50, 1.0), ("servo", 60, 10, 1.0), ("servo", 60, 150, 1.0), ("servo", 60, 200, 1.0),
           ("servo", 60, 300, 1.0), ("servo", 240, 150, 1.0))  # fmt: skip


def standing_candidates(dataset) -> tuple[torch.Tensor, list[str]]:
    frames, names = [], []
    for motion in dataset.motions:
        feet_z = LAYOUT.view(motion.frames, "global_pos")[:, FEET, 2]
        speed = LAYOUT.view(motion.frames, "root_lin_vel").norm(dim=-1)
        height = LAYOUT.view(motion.frames, "root_pos")[:, 2]
        for t in range(0, motion.num_frames, 2):
            if (feet_z[t] < 0.12).all() and speed[t] < 0.3 and height[t] > 0.7:
                frames.append(motion.frames[t])
                names.append(f"{motion.name}:{t}")
    frames = torch.stack(frames).clone()
    for channel in ("root_lin_vel", "root_ang_vel", "dof_vel"):
        LAYOUT.view(frames, channel)[:] = 0.0
    return frames, names


def seconds_standing(config: PhysicsConfig, frames: torch.Tensor) -> np.ndarray:
    state = state_from_frames(frames)
    world = BulletWorld(len(frames), config)
    try:
        for i in range(len(frames)):
            world.reset(i, state, i)
        up = np.full(len(frames), SECONDS)
        for t in range(int(SECONDS * config.control_hz)):
            world.step(state.joint_quat)
            contacts = world.ground_contacts()
            contacts[:, FEET] = False
            fell = (world.read_state().root_pos[:, 2] < 0.6) | contacts.any(1)
            up[fell & (up == SECONDS)] = t / config.control_hz
        return up
    finally:
        world.close()


def main() -> None:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    frames, names = standing_candidates(dataset)
    print(f"{len(frames)} candidate frames (both feet down, pelvis slow)")
    for actuator, hz, iterations, gain in CONFIGS:
        config = PhysicsConfig(actuator=actuator, physics_hz=hz, solver_iterations=iterations, gain_scale=gain)
        up = seconds_standing(config, frames)
        best = ", ".join(f"{names[i]} {up[i]:.1f} s" for i in np.argsort(-up, kind="stable")[:3])
        print(f"{actuator:>9} {hz:>4} Hz {iterations:>4} iterations gains x{gain:g}: "
              f"{int((up >= SECONDS).sum()):>2} stood {SECONDS:.0f} s; longest: {best}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
