"""The vectorised env: action scaling, torque estimate, heading-frame observations, masks, resets, termination,
determinism, and workers that agree with the in-process world."""

from __future__ import annotations

import functools
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import torch

from mhc.augment import MPlus, build_pairs, yaw_frames
from mhc.env.actions import ActionMap, TorqueEstimate, dof_ranges
from mhc.env.observations import (
    LOOK_INDEX,
    LOOK_SIZE,
    MASK_BITS,
    MASK_BLOCKS,
    POSE_SIZE,
    lookahead_features,
    pose_features,
)
from mhc.env.termination import detect_blowup, detect_fall
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeBatch, EpisodeSampler, FixedEpisodes
from mhc.humanoid import spec
from mhc.kinematics import dof_to_joint_quat
from mhc.layout import LAYOUT
from mhc.masks import preset_mask
from mhc.rotations import heading_angle
from mhc.sim.world import BulletWorld, PhysicsConfig, frames_from_state
from tests.conftest import REPO

KNEE = list(spec.dof_names()).index("right_knee")


def _episodes(motion, start: int = 0, length: int = 60, mask: str = "full") -> EpisodeBatch:
    frames = motion.frames[start : start + length]
    return EpisodeBatch(frames[:1].clone(), frames[None].clone(), preset_mask(mask)[None], torch.tensor([-1]),
                        torch.tensor([False]))  # fmt: skip


@pytest.mark.parametrize("centre", ["mid", "zero"])
def test_actions_scale_to_the_joint_ranges(centre):
    lower, upper = dof_ranges()
    actions = ActionMap(centre)
    assert torch.allclose(actions.to_dof(-torch.ones(1, 28)), lower[None])
    assert torch.allclose(actions.to_dof(torch.ones(1, 28)), upper[None])
    knee_at_zero = math.radians(80) if centre == "mid" else 0.0  # knee 0..160 deg
    assert actions.to_dof(torch.zeros(1, 28))[0, KNEE] == pytest.approx(knee_at_zero, abs=1e-6)
    dof = lower + (upper - lower) * torch.rand(5, 28)
    assert torch.allclose(actions.to_dof(actions.from_dof(dof)), dof, atol=1e-6)
    assert torch.allclose(actions.to_dof(torch.full((1, 28), 3.0)), upper[None])  # clipped, never past the range


def test_flat_pd_targets_are_the_worlds_own_conversion_of_the_target_rotations():
    """The action map's flat targets (gathered in pd_target_sources's layout, hinges from their DoF values) equal
    what the world derives from the target rotations with the column map of its loaded PyBullet model (hinges by
    their twist)."""
    joint_quat, flat = ActionMap().to_pd_targets(torch.rand(6, 28, generator=torch.Generator().manual_seed(3)) * 2 - 1)
    world = BulletWorld(1)
    try:
        expected = world.flat_targets(joint_quat.double().numpy())
    finally:
        world.close()
    assert flat.shape == expected.shape == (6, 36)  # 8 ball joints of 4 values, 4 hinges of 1
    np.testing.assert_allclose(flat.double().numpy(), expected, atol=2e-6)


def test_torque_estimate_is_the_pd_law_by_hand():
    target = torch.zeros(1, 28)
    target[0, KNEE] = 0.1
    vel = torch.zeros(1, 28)
    vel[0, KNEE] = 0.2
    joint_quat = dof_to_joint_quat(torch.zeros(1, 28))
    # knee: kp 500, kd 50 -> |500 * 0.1 - 50 * 0.2| = 40 N·m; nothing else moves
    assert TorqueEstimate()(dof_to_joint_quat(target), joint_quat, vel).item() == pytest.approx(40.0, abs=1e-3)
    target[0, KNEE] = 1.0  # 500 N·m asked, the knee's effort limit is 150
    vel[0, KNEE] = 0.0
    assert TorqueEstimate()(dof_to_joint_quat(target), joint_quat, vel).item() == pytest.approx(150.0, abs=1e-3)


def test_observations_do_not_change_when_the_whole_world_turns(deepmimic_dataset):
    frames = deepmimic_dataset.get("humanoid3d_run").frames[:12]
    current, window = frames[:1], frames[None, 1:11]
    mask = preset_mask("full+keypoints").expand(1, 10, -1)
    angle = torch.tensor([1.1])
    pivot, goal = torch.zeros(1, 2), torch.tensor([[3.0, -2.0]])
    turned_current = yaw_frames(current, angle, pivot, goal)
    turned_window = yaw_frames(window[0], angle.expand(10), pivot.expand(10, 2), goal.expand(10, 2))[None]
    assert torch.allclose(pose_features(current), pose_features(turned_current), atol=1e-4)
    a = lookahead_features(current, window, mask)
    b = lookahead_features(turned_current, turned_window, mask)
    assert (a - b).abs().max() < 1e-4


def test_the_current_frame_as_its_own_lookahead_sits_at_the_origin(deepmimic_dataset):
    frame = deepmimic_dataset.get("humanoid3d_walk").frames[7:8]
    values = lookahead_features(frame, frame[None], preset_mask("full")[None, None])[0, :LOOK_SIZE]
    root = values[:3]
    assert torch.allclose(root[:2], torch.zeros(2), atol=1e-6) and root[2] == pytest.approx(float(frame[0, 2]))
    assert torch.allclose(values[15:17], torch.tensor([1.0, 0.0]), atol=1e-6)  # heading relative to itself


@pytest.mark.parametrize(("preset", "expected"), [
    # root bits: root_pos x y z, root_rot6d x6, root_lin_vel x y z, root_ang_vel x y z, heading cos sin
    ("root", {2, 9, 10, 15, 16}),
    # then 15 joint_rot6d bits, 15 local_pos bits and 15 global_pos bits, one per body in the spec's order
    ("vr", {17 + 30 + spec.body_index(b) for b in ("head", "right_hand", "left_hand")}),
    ("proprio", set(range(17 + 15))),
    ("upper_body", {17 + k * 15 + spec.body_index(b) for k in (0, 1) for b in
                    ("torso", "head", "right_upper_arm", "right_lower_arm", "right_hand", "left_upper_arm",
                     "left_lower_arm", "left_hand")}),
])  # fmt: skip
def test_the_lookahead_mask_bits_are_one_per_root_value_and_one_per_body(deepmimic_dataset, preset, expected):
    frames = deepmimic_dataset.get("humanoid3d_walk").frames[:2]
    out = lookahead_features(frames[:1], frames[None, 1:], preset_mask(preset)[None, None])
    assert out.shape[1] == LOOK_SIZE + MASK_BITS == LOOK_SIZE + 17 + 3 * 15
    bits = out[0, LOOK_SIZE:]
    assert set(torch.nonzero(bits).flatten().tolist()) == expected


def test_masked_directive_values_never_reach_the_observation(deepmimic_dataset):
    frames = deepmimic_dataset.get("humanoid3d_walk").frames[:11]
    mask = preset_mask("vr").expand(1, 10, -1)
    window = frames[None, 1:].clone()
    garbage = window.clone()
    garbage[~mask] = float("nan")
    a, b = lookahead_features(frames[:1], window, mask), lookahead_features(frames[:1], garbage, mask)
    assert torch.equal(a, b)
    assert POSE_SIZE == pose_features(frames[:1]).shape[1]


def _reference_lookahead(current, window, mask):
    """The lookahead by the augmentation's own yaw over whole frames: masked values zeroed, every world-frame
    vector turned by -yaw about the current root, the lookahead's channels picked, masked ones zeroed again."""
    n, h, f = window.shape
    yaw = heading_angle(LAYOUT.view(current, "root_quat"))
    values = torch.where(mask, window, torch.zeros(())).reshape(n * h, f)
    values = yaw_frames(values, (-yaw).repeat_interleave(h), LAYOUT.view(current, "root_pos")[:, :2]
                        .repeat_interleave(h, 0), torch.zeros(n * h, 2))  # fmt: skip
    given = mask[..., LOOK_INDEX]
    picked = torch.where(given, values[:, LOOK_INDEX].reshape(n, h, -1), torch.zeros(()))
    bits = torch.cat([given[..., s : s + c * w].reshape(n, h, c, w).any(-1) for s, c, w in MASK_BLOCKS], -1)
    return torch.cat((picked, bits.float()), -1).reshape(n, -1)


def test_the_env_lookahead_equals_the_whole_frame_yaw_under_shared_and_per_frame_masks(deepmimic_dataset):
    """The env turns precomputed look blocks; the reference turns whole frames. Per-frame masks include pairs
    with only x given (a point and a direction), whose turned y must stay zero."""
    walk, run = (deepmimic_dataset.get(f"humanoid3d_{name}").frames[:24] for name in ("walk", "run"))
    directive = torch.stack((walk, run))
    odd = preset_mask("full+keypoints").expand(24, -1).clone()
    odd[::2, LAYOUT.indices("global_pos", ["head"])[1]] = False  # the head's y
    odd[1::3, LAYOUT.indices("root_lin_vel", components=[1])] = False
    masks = torch.stack((preset_mask("vr").expand(24, -1), odd))
    fixed = EpisodeBatch(directive[:, 0].clone(), directive, masks, torch.tensor([-1, -1]), torch.tensor([False] * 2))
    shared = EpisodeBatch(fixed.init, directive, preset_mask("keypoints")[None].expand(2, -1).clone(),
                          fixed.preset, fixed.fallen)  # fmt: skip
    for episodes in (fixed, shared):
        with HumanoidVecEnv(2, FixedEpisodes(episodes), EnvConfig(episode_length=24, horizon=5)) as env:
            obs = env.reset()
            for step in range(8):
                rows, idx = torch.arange(2)[:, None], env.t[:, None] + torch.arange(1, 6)
                expected = _reference_lookahead(env.frames, env.directive[rows, idx], env.mask[rows, idx])
                assert (obs[:, POSE_SIZE:] - expected).abs().max() < 1e-6, step
                obs = env.step(torch.zeros(2, 28))[0]


def test_the_first_observation_of_a_directive_shorter_than_the_horizon_repeats_its_last_frame(deepmimic_dataset):
    """The env makes each episode's first observation from its buffers, padded past the directive's end with its
    last frame as for every later step."""
    walk = deepmimic_dataset.get("humanoid3d_walk")
    with HumanoidVecEnv(1, FixedEpisodes(_episodes(walk, length=3, mask="keypoints")),
                        EnvConfig(episode_length=24, horizon=5)) as env:  # fmt: skip
        obs = env.reset()
        padded = torch.cat((walk.frames[1:3], walk.frames[2:3].expand(3, -1)))[None]
        mask = preset_mask("keypoints").expand(1, 5, -1)
        assert (obs[:, POSE_SIZE:] - _reference_lookahead(walk.frames[:1], padded, mask)).abs().max() < 1e-6
        assert torch.equal(obs, env.observe())


def test_drawn_directives_are_written_a_chunk_ahead_and_equal_the_samplers_own(deepmimic_dataset):
    """The env writes a drawn episode's first head_frames when it starts, the rest chunk_frames at a time, always
    past the H frames a step reads; what it has written is the sampler's sample of the same draws, and the end is
    padded with the last frame."""
    mplus = MPlus(deepmimic_dataset, build_pairs(deepmimic_dataset, 8, seed=0))
    sampler, reference = (EpisodeSampler(mplus, 60, (20, 40), p_fallen=0.0, seed=7) for _ in range(2))
    config = EnvConfig(episode_length=60, horizon=5, early_termination=False, episode_block=2, head_frames=12,
                       chunk_frames=16)  # fmt: skip
    expected = reference.sample(2).directive
    with HumanoidVecEnv(2, sampler, config) as env:
        env.reset()
        assert env.written.tolist() == [12, 12]
        for _ in range(58):
            env.step(torch.zeros(2, 28))
            written = int(env.written[0])
            assert (env.written > env.t + 5).all()
            assert torch.equal(env.directive[:, : min(written, 60)], expected[:, : min(written, 60)])
        assert env.written.tolist() == [65, 65] and torch.equal(env.directive[:, 60:], expected[:, -1:].expand(-1, 5, -1))


def test_work_prepared_ahead_between_steps_leaves_every_output_as_it_was(deepmimic_dataset):
    """prepare_ahead (what a sharded env's workers run between steps) writes directive chunks and draws the next
    block of episodes early, in pieces, stopping when more() is false (a worker: when the next step comes); the
    steps' outputs stay those of an env that does it all inside its steps."""
    mplus = MPlus(deepmimic_dataset, build_pairs(deepmimic_dataset, 8, seed=0))
    config = EnvConfig(episode_length=60, horizon=5, episode_block=2, head_frames=12, chunk_frames=16)
    generator = torch.Generator().manual_seed(2)
    plain, ahead = (HumanoidVecEnv(4, EpisodeSampler(mplus, 60, (20, 40), p_fallen=0.0, seed=7), config)
                    for _ in range(2))  # fmt: skip
    with plain, ahead:
        assert torch.equal(plain.reset(), ahead.reset())
        earlier, dones = 0, 0
        for step in range(60):
            action = torch.rand(4, 28, generator=generator) * 2 - 1
            got, expected = (dict(zip(("obs", "reward", "done", "info"), env.step(action), strict=True))
                             for env in (ahead, plain))  # fmt: skip
            for name in ("obs", "reward", "done"):
                assert torch.equal(got[name], expected[name]), name
            for name, value in expected["info"].items():
                assert torch.equal(torch.as_tensor(got["info"][name]), torch.as_tensor(value)), name
            allowed = iter([True] * (step % 3))  # 0-2 pieces, or (None) all
            ahead.prepare_ahead(None if step % 4 == 3 else functools.partial(next, allowed, False))
            earlier += int((ahead.written > plain.written).any())
            dones += int(expected["done"].sum())
        assert earlier > 0 and dones > 0  # it did write ahead, and episodes ended and restarted


def test_blowups_are_detected_by_hand_built_cases():
    frames = torch.zeros(3, LAYOUT.size)
    frames[1, 0] = float("nan")
    LAYOUT.view(frames, "dof_vel")[2, 5] = 99.0
    assert detect_blowup(frames).tolist() == [False, True, True]


def test_fall_fires_on_a_body_contact_unless_the_directive_is_near_the_ground(deepmimic_dataset):
    walk = deepmimic_dataset.get("humanoid3d_walk").frames[:1]
    contacts = torch.zeros(1, spec.NUM_BODIES, dtype=torch.bool)
    contacts[0, spec.body_index("head")] = True
    full = preset_mask("full")[None]
    assert detect_fall(walk, walk, full, contacts).item()
    contacts[0, spec.body_index("head")] = False
    contacts[0, spec.body_index("right_foot")] = True
    assert not detect_fall(walk, walk, full, contacts).item()
    lying = deepmimic_dataset.get("humanoid3d_getup_facedown").frames[:1]
    contacts[0, spec.body_index("torso")] = True
    assert not detect_fall(lying, lying, full, contacts).item()
    dropped = walk.clone()
    LAYOUT.view(dropped, "root_pos")[0, 2] -= 0.6
    assert detect_fall(dropped, walk, full, torch.zeros_like(contacts)).item()


def test_env_starts_at_the_episode_state_and_ends_a_limp_fall(deepmimic_dataset):
    walk = deepmimic_dataset.get("humanoid3d_walk")
    with HumanoidVecEnv(1, FixedEpisodes(_episodes(walk, length=90))) as env:
        obs = env.reset()
        assert obs.shape == (1, env.observation_size) and torch.isfinite(obs).all()
        back = frames_from_state(env.pool.state)
        assert (back - walk.frames[:1]).abs().max() < 1e-4
        limp = env.actions.from_dof(torch.zeros(1, 28))
        falls = 0
        for _ in range(89):
            _, reward, done, info = env.step(limp)
            falls += int(info["fall"].sum())
            if done.any():
                break
        assert falls == 1 and torch.isfinite(reward).all()


@pytest.mark.parametrize("compiled", [False, True])
def test_a_steps_frames_and_fallen_start_stay_as_handed_out_through_later_resets(deepmimic_dataset, compiled):
    """info["frames"] is the step's own tensor (not a copy) and fallen_start a copy: neither changes when the env
    later starts episodes (an auto-reset, start_episodes) or steps on, which write the env's buffers."""
    walk = deepmimic_dataset.get("humanoid3d_walk")
    with HumanoidVecEnv(1, FixedEpisodes(_episodes(walk, length=90)), EnvConfig(compiled=compiled)) as env:
        env.reset()
        limp = env.actions.from_dof(torch.zeros(1, 28))
        _, _, _, info = env.step(limp)
        frames, fallen_start = info["frames"], info["fallen_start"]
        kept = frames.clone(), fallen_start.clone()
        fallen = _episodes(walk, start=30, length=60)
        fallen.fallen[:] = True
        env.start_episodes(torch.tensor([0]), fallen)
        assert env.fallen_start.all() and not (env.frames - frames).abs().max() < 1e-3  # the buffers changed
        for _ in range(89):  # limp from a walk: it falls, ends and resets
            obs, _, done, last = env.step(limp)
            if done.any():
                break
        assert done.all() and torch.equal(frames, kept[0]) and torch.equal(fallen_start, kept[1])
        # the ending step's frames are those before its auto-reset: its final observation's pose, not the next's
        pose = pose_features(last["frames"])
        assert (pose - last["final_obs"][:, :POSE_SIZE]).abs().max() < 1e-4
        assert (pose - obs[:, :POSE_SIZE]).abs().max() > 0.1


@pytest.mark.parametrize("solver", ["batched", "bullet"])
def test_the_energy_cost_uses_the_applied_torques_where_the_physics_knows_them(deepmimic_dataset, solver):
    """Under the batched stable PD the energy's |tau|_1 is the world's applied torque (mhc.sim.world); under
    PyBullet's own call, which reports none, the PD-law estimate of the state after the step."""
    walk = deepmimic_dataset.get("humanoid3d_walk")
    config = EnvConfig(physics=PhysicsConfig(stable_pd_solver=solver))
    with HumanoidVecEnv(2, FixedEpisodes(_episodes(walk, length=60)), config) as env:
        env.reset()
        action = torch.rand(2, 28, generator=torch.Generator().manual_seed(0)) * 2 - 1
        _, _, _, info = env.step(action)
        state = env.pool.state
        estimate = env.torque(env.actions.to_pd_targets(action)[0], torch.from_numpy(state.joint_quat).float(),
                              torch.from_numpy(state.dof_vel).float())  # fmt: skip
        applied = torch.from_numpy(env.pool.torque_l1).float()
        expected = applied if solver == "batched" else estimate
        assert torch.allclose(info["torque_l1"], expected)
        if solver == "batched":  # the two differ, so the test tells them apart
            assert (applied - estimate).abs().max() > 1.0
        energy = 0.01 * action.abs().sum(-1) + 0.0002 * expected
        assert torch.allclose(info["energy"], energy)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("horizon", 0, "env horizon must be at least 1, got 0"),
    ("episode_length", 0, "env episode_length must be at least 1, got 0"),
    ("episode_block", 0, "env episode_block must be at least 1, got 0"),
    ("no_termination_fraction", 1.5, "env no_termination_fraction must be within [0, 1], got 1.5"),
    ("head_frames", 10, "env head_frames (10) and chunk_frames (64) must be more than the horizon (10)"),
])  # fmt: skip
def test_env_configs_out_of_range_are_refused_with_the_field_named(field, value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        EnvConfig(**{field: value})


def test_an_env_needs_humanoids_and_an_episode_before_it_steps(deepmimic_dataset):
    walk = deepmimic_dataset.get("humanoid3d_walk")
    with pytest.raises(ValueError, match="an env needs at least 1 humanoid, got num_envs 0"):
        HumanoidVecEnv(0, FixedEpisodes(_episodes(walk, length=30)))
    with HumanoidVecEnv(2, FixedEpisodes(_episodes(walk, length=30))) as env:
        with pytest.raises(RuntimeError, match=re.escape("envs 0, 1 have no episode yet: call reset()")):
            env.step(torch.zeros(2, 28))
        env.start_episodes(torch.tensor([1]), _episodes(walk, length=30))
        with pytest.raises(RuntimeError, match=re.escape("env 0 has no episode yet")):
            env.step(torch.zeros(2, 28))
        env.start_episodes(torch.tensor([0]), _episodes(walk, length=30))
        _, reward, _, _ = env.step(torch.zeros(2, 28))
        assert torch.isfinite(reward).all()


def test_step_refuses_actions_of_another_shape_or_not_finite_and_changes_nothing(deepmimic_dataset):
    walk = deepmimic_dataset.get("humanoid3d_walk")
    with HumanoidVecEnv(3, FixedEpisodes(_episodes(walk, length=30))) as env:
        env.reset()
        before = (env.t.clone(), env.frames.clone(), env.prev_action.clone())
        for shape in ((28,), (3, 27), (2, 28), (3, 28, 1)):
            with pytest.raises(ValueError, match=re.escape(f"actions must be (3, 28), a row per env, got {shape}")):
                env.step(torch.zeros(shape))
        for bad in (float("nan"), float("inf")):
            action = torch.zeros(3, 28)
            action[1, 4], action[2, 0] = bad, bad
            with pytest.raises(ValueError, match=r"actions of envs 1, 2 are not finite"):
                env.step(action)
        for name, value in zip(("t", "frames", "prev_action"), before, strict=True):
            assert torch.equal(getattr(env, name), value), name
        _, reward, _, _ = env.step(torch.zeros(3, 28))
        assert torch.isfinite(reward).all() and env.t.tolist() == [1, 1, 1]


def test_a_getup_clip_lying_start_does_not_terminate(deepmimic_dataset):
    getup = deepmimic_dataset.get("humanoid3d_getup_facedown")
    with HumanoidVecEnv(1, FixedEpisodes(_episodes(getup, length=30))) as env:
        env.reset()
        hold = env.actions.from_dof(LAYOUT.view(getup.frames[:1], "dof_pos"))
        for _ in range(5):
            _, _, _, info = env.step(hold)
            assert not info["fall"].any()


def _rollout(deepmimic_dataset, workers: int, steps: int = 20, compiled: bool = False) -> torch.Tensor:
    dataset = deepmimic_dataset
    sampler = EpisodeSampler(MPlus(dataset, build_pairs(dataset, 8, seed=0)), p_fallen=0.0, seed=3)
    generator = torch.Generator().manual_seed(0)
    out = []
    with HumanoidVecEnv(4, sampler, EnvConfig(episode_length=300, compiled=compiled), workers=workers) as env:
        out.append(env.reset())
        for _ in range(steps):
            obs, reward, done, info = env.step(torch.rand(4, 28, generator=generator) * 2 - 1)
            out += [obs, reward[:, None], done[:, None], info["energy"][:, None], info["fall"][:, None]]
    return torch.cat(out, 1)


def test_the_same_seed_gives_the_same_rollout(deepmimic_dataset):
    assert torch.equal(_rollout(deepmimic_dataset, 1), _rollout(deepmimic_dataset, 1))


def test_the_compiled_env_equals_the_eager_one(deepmimic_dataset):
    """The numba kernels compute in another order (the geometry in float64): equal to float32 rounding. The PD
    targets agree to the last float32 bit or one ulp, the physics follows them, and episodes end (and reset) at
    the same steps. The tolerance is relative past 1: DoF velocities reach ~30 rad/s, where float32 rounding
    amplified by 20 steps of physics measured 1.6e-4 (5.6e-6 of the value)."""
    eager, compiled = _rollout(deepmimic_dataset, 1, 30), _rollout(deepmimic_dataset, 1, 30, compiled=True)
    assert eager.shape == compiled.shape
    eager, compiled = eager.numpy(), compiled.numpy()
    assert (np.abs(eager - compiled) <= 1e-4 * np.maximum(1.0, np.abs(eager))).all()


_NO_COMPILER = """
import warnings, torch, torch._inductor.config as inductor
from mhc.augment import MPlus, build_pairs
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler
from mhc.prepare import expand_inputs, prepare, resolve_manifest
inductor.cpp.cxx = ("/nonexistent/g++",)
dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
sampler = EpisodeSampler(MPlus(dataset, build_pairs(dataset, 8)), p_fallen=0.0, seed=0)
with warnings.catch_warnings(record=True) as caught, HumanoidVecEnv(2, sampler, EnvConfig(compiled=True)) as env:
    warnings.simplefilter("always")
    env.reset()
    rewards = [float(env.step(torch.zeros(2, 28))[1].sum()) for _ in range(3)]
print(sum("compile" in str(w.message) for w in caught), len(rewards))
"""


def test_the_compiled_env_needs_no_cpp_compiler(tmp_path):
    """Its kernels are numba's (LLVM inside numba), not torch.compile's: with no C++ compiler for inductor, in a
    subprocess with its own inductor cache (so no cached kernel hides the missing compiler), it steps and warns
    nothing about compiling."""
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-c", _NO_COMPILER], env=env, cwd=REPO, capture_output=True, text=True,
                         timeout=300, check=True)  # fmt: skip
    assert out.stdout.split() == ["0", "3"]


def test_two_worker_processes_match_one_in_process_world(deepmimic_dataset):
    """Split over two clients the solver visits contacts in another order: measured equal to ~1e-6 m, which
    random actions amplify chaotically after ~6 steps (one env then falls a step earlier), so compare 5 steps."""
    a, b = _rollout(deepmimic_dataset, 1, steps=5), _rollout(deepmimic_dataset, 2, steps=5)
    assert np.abs((a - b).numpy()).max() < 1e-4
