"""The PyBullet world: exact state round trip, humanoids that ignore each other, stable PD that holds a replay."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mhc.augment import loop_to_length
from mhc.kinematics import dof_to_joint_quat
from mhc.layout import LAYOUT
from mhc.sim.world import BulletWorld, PhysicsConfig, frames_from_state, state_from_frames, state_from_frames_torch


def test_reset_then_read_back_round_trips_every_channel(deepmimic_dataset):
    frames = deepmimic_dataset.get("humanoid3d_cartwheel").frames[[5, 30, 60]]
    world = BulletWorld(3)
    try:
        state = state_from_frames(frames)
        for i in range(3):
            world.reset(i, state, i)
        back = frames_from_state(world.read_state())
        # each humanoid really sits at its state plus its grid offset in PyBullet (the offset never shows outside)
        import pybullet as p

        for i in (1, 2):
            pelvis, _ = p.getBasePositionAndOrientation(world.humanoids[i].id, physicsClientId=world.client)
            com = world.humanoids[i].base_com
            expected = state.root_pos[i] + world.offsets[i]
            assert np.linalg.norm(world.offsets[i][:2]) >= 20.0 - 1e-9
            assert np.linalg.norm(np.asarray(pelvis) - expected) < np.linalg.norm(com) + 1e-6
    finally:
        world.close()
    for name in LAYOUT.names:  # velocities included: PyBullet's base velocity is taken at the COM, ours at the pelvis
        assert (LAYOUT.view(back, name) - LAYOUT.view(frames, name)).abs().max() < 1e-5, name


def test_reset_commands_sent_later_put_the_humanoids_in_the_states_they_were_made_from(deepmimic_dataset):
    """reset_commands converts resets for sending later (bench_env's replay of an env's PyBullet work): made, then
    the state arrays overwritten, then sent, they put each humanoid in its row's state (read back within 1e-5, as
    the round trip above) and leave the others where they were (fails if a velocity, a row or an index is lost,
    or if the commands still read the arrays)."""
    frames = deepmimic_dataset.get("humanoid3d_walk").frames[[3, 17, 30]]
    state = state_from_frames(frames)
    world = BulletWorld(4)
    try:
        commands = world.reset_commands([3, 0, 2], state, [0, 1, 2])
        for array in (state.root_pos, state.root_lin_vel, state.root_ang_vel, state.dof_vel, state.joint_quat):
            array[:] = 0.0
        before = world.read_state().root_pos[1].copy()
        world.apply_resets(commands)
        back = world.read_state()
    finally:
        world.close()
    got = frames_from_state(back)
    for name in LAYOUT.names:
        assert (LAYOUT.view(got[[3, 0, 2]], name) - LAYOUT.view(frames, name)).abs().max() < 1e-5, name
    assert np.array_equal(back.root_pos[1], before)


def _walk_open_loop(world: BulletWorld, motion, count: int) -> tuple[int, np.ndarray]:
    """Drive every humanoid with PD targets = the clip's next frame; steps until the first falls, and root paths."""
    targets = dof_to_joint_quat(motion.channel("dof_pos")).double().numpy()
    state = state_from_frames(motion.frames[:1])
    for i in range(count):
        world.reset(i, state)
    roots, held = [], 0
    for t in range(1, motion.num_frames):
        world.step(np.repeat(targets[t : t + 1], count, axis=0))
        s = world.read_state()
        contacts = world.ground_contacts()
        contacts[:, [11, 14]] = False  # feet may touch
        roots.append(s.root_pos.copy())
        if (s.root_pos[:, 2] < 0.5).any() or contacts.any():
            break
        held = t
    return held, np.stack(roots)


@pytest.mark.parametrize("config", [PhysicsConfig(physics_hz=240), PhysicsConfig(physics_hz=60, actuator="servo")],
                         ids=["stable_pd-240Hz", "servo-60Hz"])  # fmt: skip
def test_open_loop_walk_replay_holds_as_long_as_deepmimic_at_240_hz(deepmimic_dataset, config):
    """PyBullet's own DeepMimic humanoid lasts 24-33 control steps this way at 240 Hz; ours must reach 24: with
    stable PD at 240 Hz, and with the servo actuator already at 60 Hz (stable PD at 60 Hz holds 12)."""
    walk = loop_to_length(deepmimic_dataset.get("humanoid3d_walk"), 120)
    world = BulletWorld(1, config)
    try:
        held, roots = _walk_open_loop(world, walk, 1)
    finally:
        world.close()
    assert held >= 24
    assert np.linalg.norm(roots[held - 1, 0, :2] - roots[0, 0, :2]) > 0.3  # it walked, not stood


def test_humanoids_in_one_client_do_not_interact(deepmimic_dataset):
    """Two humanoids on the same spot move exactly as one alone: no collisions between humanoids."""
    walk = loop_to_length(deepmimic_dataset.get("humanoid3d_walk"), 40)
    alone, pair = BulletWorld(1, PhysicsConfig(physics_hz=240)), BulletWorld(2, PhysicsConfig(physics_hz=240))
    try:
        _, one = _walk_open_loop(alone, walk, 1)
        _, two = _walk_open_loop(pair, walk, 2)
    finally:
        alone.close()
        pair.close()
    n = min(len(one), len(two))
    assert np.allclose(two[:n, 0], two[:n, 1], atol=1e-9) and np.allclose(two[:n, 0], one[:n, 0], atol=1e-6)


def _held_pose_stands(frames: torch.Tensor, config: PhysicsConfig) -> None:
    """Reset to `frames` (one frame, at rest), hold PD at its pose for 10 s: only the feet touch the ground, and
    the pelvis ends up where it stood."""
    state = state_from_frames(frames)
    world = BulletWorld(1, config)
    try:
        world.reset(0, state)
        for _ in range(int(10 * config.control_hz)):
            world.step(state.joint_quat)
            contacts = world.ground_contacts()
            assert not contacts[0, [b for b in range(15) if b not in (11, 14)]].any()
        final = world.read_state()
    finally:
        world.close()
    assert final.root_pos[0, 2] > state.root_pos[0, 2] - 0.05  # upright: the pelvis sank under 5 cm
    assert np.linalg.norm(final.root_pos[0, :2] - state.root_pos[0, :2]) < 0.05  # and stayed where it stood


def test_stiff_servos_keep_the_zero_pose_standing_for_10_s():
    """With PD held at the zero pose, servos solved to convergence (150 iterations) stand for 10 s without a
    controller: the model, its feet and the contacts can carry a static pose. (Neither stable PD nor servos at
    10-50 iterations do: stable PD's torques ignore the contact loads, and unconverged joint rows sag; see
    benchmarks/bench_replay.py.)"""
    frames = torch.zeros(1, LAYOUT.size)
    LAYOUT.view(frames, "root_pos")[:, 2] = 0.8815  # soles on the floor: 0.8314 of leg + 0.05 of foot
    LAYOUT.view(frames, "root_quat")[:, 3] = 1.0
    _held_pose_stands(frames, PhysicsConfig(actuator="servo", solver_iterations=150))


def test_stiff_servos_keep_a_standing_dataset_pose_standing_for_10_s(deepmimic_dataset):
    """The backflip clip's last frame (upright again after the landing, both feet flat) with its velocities
    zeroed (the clip's finite differences at its end are no rest state) stands for 10 s with PD held at it,
    under servos solved to convergence at 60 Hz. Measured: 300 and 200 iterations stand 10 s, 150 tip after
    4.9 s; of the 20 dataset frames with both feet down and the pelvis slow, only this closing stance (frames
    50 and 52) stands in any setting of benchmarks/bench_stand.py."""
    frames = deepmimic_dataset.get("humanoid3d_backflip").frames[-1:].clone()
    for channel in ("root_lin_vel", "root_ang_vel", "dof_vel"):
        LAYOUT.view(frames, channel)[:] = 0.0
    _held_pose_stands(frames, PhysicsConfig(actuator="servo", solver_iterations=300))


def test_physics_config_checks_the_rates():
    assert PhysicsConfig(physics_hz=60, control_hz=30).substeps == 2
    with pytest.raises(ValueError, match="whole multiple"):
        _ = PhysicsConfig(physics_hz=50, control_hz=30).substeps
    with pytest.raises(ValueError, match="actuator must be one of"):
        PhysicsConfig(actuator="torque")


def test_ground_contacts_match_pybullets_contacts_of_each_humanoid():
    """The plane's contacts in one call, against PyBullet's query per humanoid and plane (humanoids driven with
    random targets until some lie on the ground)."""
    import pybullet as p

    rng = np.random.default_rng(0)
    world = BulletWorld(6, PhysicsConfig())
    try:
        for _ in range(40):
            world.step_flat(
                world.flat_targets(np.tile([0.0, 0.0, 0.0, 1.0], (6, 15, 1)) + rng.normal(0, 0.5, (6, 15, 4)))
            )
        expected = np.zeros((6, 15), dtype=bool)
        for i, h in enumerate(world.humanoids):
            for contact in p.getContactPoints(h.id, world.plane, physicsClientId=world.client):
                expected[i, h.body_of_link.get(contact[3], 0)] = True
        got = world.ground_contacts()
    finally:
        world.close()
    assert np.array_equal(got, expected)
    assert expected[:, [b for b in range(15) if b not in (11, 14)]].any()  # bodies other than the feet touch


def test_the_compiled_state_of_frames_equals_torchs(deepmimic_dataset):
    """state_from_frames (numba, the queue's) against state_from_frames_torch on every clip's frames and a zero
    frame (rotation vectors of zero length): copies equal, quaternions to float64 rounding, unit length."""
    frames = torch.cat([motion.frames[::9] for motion in deepmimic_dataset.motions] + [torch.zeros(1, LAYOUT.size)])
    got, expected = state_from_frames(frames), state_from_frames_torch(frames)
    for name in ("root_pos", "root_quat", "root_lin_vel", "root_ang_vel", "dof_vel"):
        assert np.array_equal(getattr(got, name), getattr(expected, name)), name
    assert np.abs(got.joint_quat - expected.joint_quat).max() < 1e-15
    assert np.allclose(np.linalg.norm(got.joint_quat, axis=-1), 1.0, atol=1e-6)
    with pytest.raises(ValueError, match=r"frames \(3, 5\) must be"):
        state_from_frames(torch.zeros(3, 5))
