"""The batched stable PD (mhc.sim.stable_pd) against PyBullet's own STABLE_PD_CONTROL: how closely it agrees, and
what each costs.

Agreement: along the walk clip (its next frame as the targets), each 60 Hz substep run both ways from the same saved
state (the world's batched solver, then PyBullet's call), compared on joint rotations and DoF velocities; and
the mass matrices and bias forces (mhc.sim.dynamics) against PyBullet's calculateMassMatrix and
calculateInverseDynamics (flags=1) at random moving states.
Cost, per substep, N humanoids in one world (1 thread): PyBullet's stable PD calls for all of them, against the
batched solver's parts (the torques computed for all at once, their TORQUE_CONTROL sends, and the state read that
the second substep of a control step needs).
usage: python benchmarks/bench_stable_pd.py [--n 64]   (~5 s; longer the first time, while numba compiles)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p
import torch

from mhc.env.actions import ActionMap
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.sim.dynamics import mass_and_bias, pybullet_mass_and_bias, random_states
from mhc.sim.world import BulletWorld, PhysicsConfig, state_from_frames


def joint_state(world: BulletWorld) -> np.ndarray:
    """Every humanoid's joint rotations and DoF velocities, flat."""
    state = world.read_state()
    return np.concatenate([state.joint_quat.reshape(len(world.humanoids), -1), state.dof_vel], 1)


def along_the_walk(walk) -> tuple[int, float, float]:
    """Substeps compared and the largest difference, batched against PyBullet's, from the same states: on the
    first substep (right after the reset) and on the rest."""
    world = BulletWorld(1, PhysicsConfig(physics_hz=60.0, control_hz=60.0))  # one 60 Hz substep a step_flat
    c = world.client
    world.reset(0, state_from_frames(walk[10:11]))
    worst, steps, first = 0.0, 0, 0.0
    for k in range(11, walk.shape[0]):
        flat = world.flat_targets(state_from_frames(walk[k : k + 1]).joint_quat)
        for _ in range(2):  # the physics' two substeps a control step, each compared
            # both from a restored state: a restore leaves the contact solver's warm start behind (PyBullet's own
            # step from a saved state and from it restored differed by 0.019 rad/s at the walk's last frame)
            saved = p.saveState(physicsClientId=c)
            p.restoreState(saved, physicsClientId=c)
            world.state_changed()
            world.step_flat(flat)
            ours = joint_state(world)
            p.restoreState(saved, physicsClientId=c)
            world.state_changed()
            world._send_stable_pd(world.cut_targets(flat))
            p.stepSimulation(physicsClientId=c)
            world.state_changed()
            difference = float(np.abs(joint_state(world) - ours).max())
            first, worst = (difference, worst) if steps == 0 else (first, max(worst, difference))
            p.removeState(saved, physicsClientId=c)
            steps += 1
    world.close()
    return steps, first, worst


def dynamics_agreement(count: int = 8) -> tuple[float, float, float, float]:
    """Largest differences of M and C from PyBullet's at random moving states, and the largest entries."""
    world = BulletWorld(1)
    pd, body = world._batched_pd, world.humanoids[0].id
    base, positions, dof_vel = random_states(pd.tree, count, seed=7, speed=3.0)
    mass, bias = mass_and_bias(pd.tree, pd.inertia, base, positions, dof_vel)
    out = [0.0, 0.0, 0.0, 0.0]
    for i in range(count):
        theirs = pybullet_mass_and_bias(world.client, body, pd.tree, base[i], positions[i], dof_vel[i])
        for k, (ours, ref) in enumerate(zip((mass[i], bias[i]), theirs, strict=True)):
            out[k] = max(out[k], float(np.abs(ours - ref).max()))
            out[k + 2] = max(out[k + 2], float(np.abs(ref).max()))
    world.close()
    return tuple(out)


def costs(walk, n: int, repeats: int = 200) -> dict[str, float]:
    """ms a substep for n humanoids: PyBullet's stable PD calls, and the batched solver's parts."""
    world = BulletWorld(n)
    world.reset_many(list(range(n)), state_from_frames(walk[np.arange(n) % 30 + 3]), list(range(n)))
    action = (torch.rand(n, 28, generator=torch.Generator().manual_seed(0)) * 2 - 1) * 0.2
    flat = ActionMap("zero").to_pd_targets(action)[1].double().numpy()
    cut, rows = world.cut_targets(flat), np.arange(n)
    world._read_raw(rows)
    torques = world._batched_pd.torques(*world._raw, flat)
    parts = {
        "PyBullet's stable PD calls": lambda: world._send_stable_pd(cut),
        "batched: torques computed": lambda: world._batched_pd.torques(*world._raw, flat, world._torques),
        "batched: torque sends": lambda: world._send_torques(torques),
        "batched: state read (second substep)": lambda: world._read_raw(rows),
    }
    out = {}
    for name, part in parts.items():
        part()
        start = time.perf_counter()
        for _ in range(repeats):
            part()
        out[name] = 1e3 * (time.perf_counter() - start) / repeats
    world.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=64, help="humanoids in the timed world")
    args = parser.parse_args()
    if args.n < 1:
        parser.error(f"--n must be at least 1, got {args.n}")
    torch.set_num_threads(1)
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    walk = dataset.get("humanoid3d_walk").frames
    steps, first, worst = along_the_walk(walk)
    mass, bias, mass_scale, bias_scale = dynamics_agreement()
    print(f"{steps} substeps along the walk, batched against PyBullet's stable PD from the same states, joint "
          f"rotations and DoF velocities: the first (after the reset) within {first:.2g}, the rest within "
          f"{worst:.2g}")  # fmt: skip
    print(f"M and C at 8 random moving states against PyBullet's: M within {mass:.2g} (largest entry "
          f"{mass_scale:.3g}), C within {bias:.2g} (largest {bias_scale:.3g})")  # fmt: skip
    timings = costs(walk, args.n)
    print(f"ms a substep at N = {args.n}, 1 thread:")
    for name, ms in timings.items():
        print(f"  {name:<38} {ms:6.2f}")
    batched = sum(ms for name, ms in timings.items() if name.startswith("batched: torq"))
    read = timings["batched: state read (second substep)"]
    print(f"a control step of two substeps: PyBullet's {2 * timings[next(iter(timings))]:.2f} ms, batched "
          f"{2 * batched + read:.2f} (two torque computations and sends, one more state read)")  # fmt: skip


if __name__ == "__main__":
    main()
