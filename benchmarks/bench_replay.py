"""Open-loop replay and standing at several physics rates: how long the humanoid holds the task.

Open loop: PD targets = the clip's next frame, from the clip's first state. Standing: the zero pose on flat feet,
PD targets held. A run ends when the pelvis drops below 0.5 m or a body other than the feet touches the ground.
Prints control steps held (of the clip) and the highest pelvis height seen: above 2.5 m the run has blown up and
stops there. usage: python benchmarks/bench_replay.py
"""

from __future__ import annotations

import numpy as np
import torch

from mhc.augment import loop_to_length
from mhc.kinematics import dof_to_joint_quat
from mhc.layout import LAYOUT
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.sim.world import BulletWorld, PhysicsConfig, state_from_frames


def held_steps(config: PhysicsConfig, frames: torch.Tensor, targets: np.ndarray) -> tuple[int, float]:
    world = BulletWorld(1, config)
    try:
        world.reset(0, state_from_frames(frames[:1]))
        held, top = 0, 0.0
        for t in range(1, len(targets)):
            world.step(targets[t : t + 1])
            state, contacts = world.read_state(), world.ground_contacts()
            contacts[:, [11, 14]] = False
            top = max(top, float(state.root_pos[0, 2]))
            if state.root_pos[0, 2] < 0.5 or contacts.any() or state.root_pos[0, 2] > 2.5:  # fell, or blew up
                break
            held = t
        return held, top
    finally:
        world.close()


def main() -> None:
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    stand = torch.zeros(300, LAYOUT.size)
    LAYOUT.view(stand, "root_quat")[:, 3] = 1.0
    LAYOUT.view(stand, "root_pos")[:, 2] = 0.421546 + 0.40987 + 0.05 + 0.002
    cases = {"stand (zero pose)": stand}
    for clip in ("humanoid3d_walk", "humanoid3d_run"):
        cases[clip] = loop_to_length(dataset.get(clip), 300).frames
    print(f"{'task':<20} {'physics Hz':>10} {'solver it':>9} {'held / of':>12} {'max pelvis z':>13}")
    for name, frames in cases.items():
        targets = dof_to_joint_quat(LAYOUT.view(frames, "dof_pos")).double().numpy()
        for hz in (60, 120, 240):
            for solver in (10, 50):
                held, top = held_steps(PhysicsConfig(physics_hz=hz, solver_iterations=solver), frames, targets)
                print(f"{name:<20} {hz:>10} {solver:>9} {held:>6} / {len(frames) - 1:<4} {top:>13.2f}")


if __name__ == "__main__":
    main()
