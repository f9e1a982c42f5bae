"""The batched stable PD against PyBullet's own: its mass matrices, bias forces and substeps."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest
import torch

from mhc.env.actions import ActionMap
from mhc.sim.dynamics import BodyTree, fitted_inertia, mass_and_bias, pybullet_mass_and_bias, random_states
from mhc.sim.world import BulletWorld, PhysicsConfig, state_from_frames


def test_mass_matrices_and_bias_forces_equal_pybullets_at_random_moving_states():
    """At states the inertia fit never saw (another seed, with velocities), M and C equal PyBullet's flags=1
    calculateMassMatrix and calculateInverseDynamics (entries up to ~50 and ~2,000)."""
    world = BulletWorld(1)
    try:
        body = world.humanoids[0].id
        tree = BodyTree.of(world.client, body)
        inertia = fitted_inertia(world.client, body, tree)
        base, positions, dof_vel = random_states(tree, 6, seed=123, speed=3.0)
        mass, bias = mass_and_bias(tree, inertia, base, positions, dof_vel)
        for i in range(6):
            theirs_mass, theirs_bias = pybullet_mass_and_bias(
                world.client, body, tree, base[i], positions[i], dof_vel[i]
            )
            assert np.abs(theirs_bias).max() > 50.0  # the velocities matter here
            assert np.abs(mass[i] - theirs_mass).max() < 1e-9
            assert np.abs(bias[i] - theirs_bias).max() < 1e-8
    finally:
        world.close()


def test_the_fit_is_needed_pybullets_stable_pd_inertias_are_not_the_simulated_ones():
    """With the simulation's own link inertias (getDynamicsInfo) M departs from PyBullet's: the fit is not a
    no-op, so the test above could fail."""
    world = BulletWorld(1)
    try:
        body = world.humanoids[0].id
        tree = BodyTree.of(world.client, body)
        com_frame = np.zeros((1, len(tree.mass), 3, 3))
        com_frame[0, :, [0, 1, 2], [0, 1, 2]] = tree.inertia_diagonal.T
        base, positions, dof_vel = random_states(tree, 1, seed=5)
        mass, _ = mass_and_bias(tree, com_frame, base, positions, dof_vel)
        theirs, _ = pybullet_mass_and_bias(world.client, body, tree, base[0], positions[0], dof_vel[0])
        assert np.abs(mass[0] - theirs).max() > 0.1
    finally:
        world.close()


def _substep_both_ways(world: BulletWorld, flat: np.ndarray) -> tuple:
    """From the same saved state: one substep with the batched stable PD, one with PyBullet's; the read states."""
    saved = p.saveState(physicsClientId=world.client)
    world.read_state()
    world.step_flat(flat)
    ours = world.read_state()
    ours = {name: getattr(ours, name).copy() for name in ("root_pos", "root_quat", "joint_quat", "dof_vel")}
    p.restoreState(saved, physicsClientId=world.client)
    world.state_changed()
    world._send_stable_pd(world.cut_targets(flat))
    p.stepSimulation(physicsClientId=world.client)
    world.state_changed()
    theirs = world.read_state()
    p.removeState(saved, physicsClientId=world.client)
    return ours, theirs


@pytest.mark.parametrize("scale", [0.1, 1.0])
def test_a_batched_substep_equals_pybullets_stable_pd_from_the_same_state(deepmimic_dataset, scale):
    """Eight walk states, random actions over part or all of each joint's range (float32 targets, so ball targets
    ~1e-7 off unit length; at full range some torques saturate): one substep of each gives the same state."""
    walk = deepmimic_dataset.get("humanoid3d_walk").frames
    world = BulletWorld(8, PhysicsConfig(physics_hz=30.0))  # one substep a control step
    try:
        world.reset_many(list(range(8)), state_from_frames(walk[3:35:4]), list(range(8)))
        action = (torch.rand(8, 28, generator=torch.Generator().manual_seed(1)) * 2 - 1) * scale
        flat = ActionMap("zero").to_pd_targets(action)[1].double().numpy()
        ours, theirs = _substep_both_ways(world, flat)
        saturated = np.abs(world._torques) >= np.concatenate(world.max_force) - 1e-9
        assert saturated.any() == (scale == 1.0)
        for name, value in ours.items():
            assert np.abs(value - getattr(theirs, name)).max() < 1e-9, name
        assert np.abs(ours["dof_vel"] - world.read_state().dof_vel).max() < 1e-9
    finally:
        world.close()


def test_worlds_with_either_solver_step_alike_for_several_control_steps(deepmimic_dataset):
    """Two worlds from the same states under the same random actions, one per solver, 60 Hz physics: after 8 control
    steps (16 substeps, the batched one reading its state back between them) they still agree within 1e-8."""
    walk = deepmimic_dataset.get("humanoid3d_walk").frames
    worlds = [BulletWorld(4, PhysicsConfig(stable_pd_solver=solver)) for solver in ("batched", "bullet")]
    try:
        state = state_from_frames(walk[5:30:7])
        for world in worlds:
            world.reset_many(list(range(4)), state, list(range(4)))
        generator = torch.Generator().manual_seed(2)
        for _ in range(8):
            flat = ActionMap("zero").to_pd_targets(torch.rand(4, 28, generator=generator) * 2 - 1)[1].double().numpy()
            for world in worlds:
                world.step_flat(flat)
        ours, theirs = (world.read_state() for world in worlds)
        assert np.abs(ours.joint_quat - theirs.joint_quat).max() < 1e-8
        assert np.abs(ours.root_pos - theirs.root_pos).max() < 1e-8
    finally:
        for world in worlds:
            world.close()


def test_an_unknown_stable_pd_solver_is_refused():
    with pytest.raises(ValueError, match="stable_pd_solver must be one of batched, bullet"):
        PhysicsConfig(stable_pd_solver="gpu")


def test_the_world_reports_the_mean_applied_torque_over_a_control_steps_substeps(deepmimic_dataset):
    """torque_l1 is the mean over the two substeps of each humanoid's |tau|_1, each substep's torques from its own
    state: recomputed here on a twin world stepped by PyBullet's own stable PD (the same physics, test above).
    Under PyBullet's own stable PD the world knows no torques (NaN); limp, none are applied (0)."""
    walk = deepmimic_dataset.get("humanoid3d_walk").frames
    ours, twin = BulletWorld(3), BulletWorld(3, PhysicsConfig(stable_pd_solver="bullet"))
    try:
        for world in (ours, twin):
            world.reset_many([0, 1, 2], state_from_frames(walk[[4, 14, 24]]), [0, 1, 2])
        flat = ActionMap("zero").to_pd_targets(torch.rand(3, 28, generator=torch.Generator().manual_seed(4)) * 2 - 1)
        flat = flat[1].double().numpy()
        ours.step_flat(flat)
        expected = np.zeros(3)
        for _ in range(2):
            raw = twin._read_raw(np.arange(3))
            expected += np.abs(ours._batched_pd.torques(*raw, flat)).sum(1) / 2
            twin._send_stable_pd(twin.cut_targets(flat))
            p.stepSimulation(physicsClientId=twin.client)
        assert np.abs(ours.torque_l1 - expected).max() < 1e-6 * expected.max()
        twin.step_flat(flat)
        assert np.isnan(twin.torque_l1).all()
        ours.step_flat(None)
        assert (ours.torque_l1 == 0.0).all()
    finally:
        ours.close()
        twin.close()


def test_a_blown_up_humanoid_gets_no_torque_and_the_others_theirs():
    """A non-finite state (a blow-up, which the env resets after the step) gives that humanoid zero torques, not
    NaN sent to PyBullet; the other humanoids' torques are what they are alone."""
    world = BulletWorld(3)
    try:
        pd = world._batched_pd
        base, positions, dof_vel = random_states(pd.tree, 3, seed=9, speed=1.0)
        flat = world.flat_targets(np.tile([0.0, 0.0, 0.0, 1.0], (3, 15, 1)))
        alone = pd.torques(base, positions, dof_vel, flat)
        base[1, 7], dof_vel[1, 4] = np.nan, np.inf
        torques = pd.torques(base, positions, dof_vel, flat)
        assert (torques[1] == 0.0).all()
        assert np.array_equal(torques[[0, 2]], alone[[0, 2]]) and np.abs(alone[1]).max() > 1.0
    finally:
        world.close()
