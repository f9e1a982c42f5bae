"""The numba post-physics kernel against the torch after_physics it replaces in the compiled env.

The reference runs in float64 on the same inputs: the kernel computes its geometry in float64 too, while torch in
float32 is ~1e-5 m off at the feet (the eager env's; tests/env/test_env.py compares the two envs' rollouts).
"""

import numpy as np
import pytest
import torch

from mhc.augment import MPlus, build_pairs
from mhc.env import step_kernel
from mhc.env.vec_env import EnvConfig, HumanoidVecEnv, after_physics
from mhc.episodes import EpisodeSampler
from mhc.layout import LAYOUT
from mhc.masks import PRESETS, MaskSampler, preset_mask
from mhc.sim.world import state_tensors

TOLERANCE = {"frames": 2e-5, "torque_l1": 1e-3}  # float32 storage: frames up to ~20, |tau|_1 up to ~3,000
N = 8


@pytest.fixture(scope="module")
def recorded(deepmimic_dataset):
    """The post-physics inputs of 40 random-action steps of an env of 8 envs (masks of every preset, half of them
    with hidden joints), taken as the step passes them on, before any reset: an env of separate calls, whose
    post-physics work is a call of its own (the fused step's equals it, tests/env/test_fused_step.py)."""
    mplus = MPlus(deepmimic_dataset, build_pairs(deepmimic_dataset, 8, seed=0))
    sampler = EpisodeSampler(mplus, p_fallen=0.0, masks=MaskSampler(p_joint=0.5), seed=1)
    generator, steps = torch.Generator().manual_seed(0), []
    with HumanoidVecEnv(N, sampler, EnvConfig(episode_length=300, fused_step=False)) as env:
        work = env._after_physics

        def record(action, target_quat):
            steps.append({
                "state": state_tensors(env.pool.state), "contacts": torch.from_numpy(env.pool.contacts.copy()),
                "directive": env.directive.clone(), "mask": env.mask.clone(), "look": env.look.clone(),
                "t": env.t.clone(), "action": action, "prev_action": env.prev_action.clone(),
                "terminate_on_fall": env.terminate_on_fall.clone(),
                "torque": torch.from_numpy(env.pool.torque_l1).float(),
            })  # fmt: skip
            return work(action, target_quat)

        env._after_physics = record
        env.reset()
        for _ in range(40):
            env.step(torch.rand(N, 28, generator=generator) * 2 - 1)
    return steps


def _reference(x: dict) -> dict:
    """torch's after_physics in float64."""
    double = lambda v: v.double() if v.is_floating_point() else v
    return after_physics(tuple(double(v) for v in x["state"]), x["contacts"], double(x["directive"]), x["mask"],
                         double(x["look"]), x["t"], double(x["action"]), double(x["prev_action"]), None,
                         x["terminate_on_fall"], None, 10, double(x["torque"]))  # fmt: skip


def _kernel(x: dict) -> dict:
    return step_kernel.after_physics(x["state"], x["contacts"], x["directive"], x["mask"], x["t"], x["action"],
                                     x["prev_action"], x["terminate_on_fall"], x["torque"])  # fmt: skip


def _assert_close(got: dict, expected: dict) -> None:
    assert set(got) == set(expected) - {"obs"}
    for name, value in got.items():
        if value.dtype == torch.bool:
            assert torch.equal(value, expected[name]), name
        else:
            error = (value.double() - expected[name]).abs().max().item()
            assert error < TOLERANCE.get(name, 1e-5), f"{name}: off by {error}"


def test_the_kernel_equals_after_physics_along_a_rollout(recorded):
    for inputs in recorded:
        _assert_close(_kernel(inputs), _reference(inputs))
    assert any(bool(_kernel(x)["fall"].any()) for x in recorded)  # the falls were exercised


def test_the_kernel_on_the_pools_float64_arrays(recorded):
    """The env passes the pool's arrays as they are (float64 state, bool contacts, float64 torques)."""
    for inputs in recorded[::5]:
        arrays = {**inputs, "state": tuple(x.double().numpy() for x in inputs["state"]),
                  "contacts": inputs["contacts"].numpy(), "torque": inputs["torque"].double().numpy()}  # fmt: skip
        _assert_close(_kernel(arrays), _reference(inputs))


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_the_kernel_equals_after_physics_under_each_mask_preset(recorded, preset):
    """Each preset's mask on every frame: the cascade compares what the preset selects (rewards.py)."""
    inputs = {**recorded[5], "mask": preset_mask(preset).expand_as(recorded[5]["mask"]).contiguous()}
    got, expected = _kernel(inputs), _reference(inputs)
    _assert_close(got, expected)
    assert (got["r_height"] < 1.0).any() or preset_mask(preset)[LAYOUT.channel("root_pos").slice][2] == 0


def test_the_unchecked_entry_with_tick_advances_the_clock_then_reads_the_new_frame(recorded):
    """tick (the env's step): every t one on, in place, and the outputs those of the checked entry at t + 1."""
    inputs = recorded[4]
    ahead = {**inputs, "t": inputs["t"] + 1}
    arrays = [x.contiguous().numpy() for x in (*inputs["state"], inputs["contacts"], inputs["directive"],
              inputs["mask"], inputs["t"].clone(), inputs["action"], inputs["prev_action"],
              inputs["terminate_on_fall"], inputs["torque"])]  # fmt: skip
    got = step_kernel.after_physics_of_arrays(arrays, tick=True)
    assert np.array_equal(arrays[9], ahead["t"].numpy())
    expected = _kernel(ahead)
    for name, value in expected.items():
        assert torch.equal(got[name], value), name


def test_a_blown_up_env_takes_the_directive_frame_and_no_torque(recorded):
    inputs = dict(recorded[3])
    state = tuple(v.clone() for v in inputs["state"])
    state[5][2, 4] = float("nan")  # env 2's DoF velocity
    state[2][5, 0] = 25.0  # env 5's root speed, past MAX_ROOT_SPEED
    inputs["state"] = state
    got, expected = _kernel(inputs), _reference(inputs)
    _assert_close(got, expected)
    assert got["invalid"].tolist() == [k in (2, 5) for k in range(N)]
    rows = torch.arange(N)
    assert torch.equal(got["frames"][2], inputs["directive"][rows, inputs["t"]][2])
    assert got["torque_l1"][2] == 0.0 and got["torque_l1"][5] == 0.0
    assert torch.isfinite(got["reward"]).all()


def test_a_time_past_the_directive_is_refused(recorded):
    inputs = {**recorded[0], "t": recorded[0]["t"].clone()}
    length = inputs["directive"].shape[1]
    inputs["t"][3] = length
    with pytest.raises(ValueError, match=f"env 3 at time {length} does not fit its {length} directive frames"):
        _kernel(inputs)
    inputs["t"][3], inputs["t"][1] = 0, -1
    with pytest.raises(ValueError, match="env 1 at time -1 does not fit"):
        _kernel(inputs)


def test_episode_ends_on_hand_made_cases():
    """Rows 2 and 3 (timeout, done) from fall and invalid, and the count of envs whose next lookahead reads
    unwritten frames: env 0 runs on, 1 reaches its last frame, 2 falls on it (a fall, not a timeout), 3 blows up,
    4 reads frame written + 0 next (due), 5 would too but its whole padded directive is written."""
    t = np.array([5, 9, 9, 3, 20, 40])
    last_frame = np.array([9, 9, 9, 9, 60, 45])
    written = np.array([32, 32, 32, 32, 30, 50])
    flags = np.zeros((4, 6), dtype=bool)
    flags[0, 2], flags[1, 3] = True, True
    ended, due = step_kernel.episode_ends(t, last_frame, written, 50, 10, flags)
    assert flags[2].tolist() == [False, True, False, False, False, False]
    assert flags[3].tolist() == [False, True, True, True, False, False]
    assert (ended, due) == (3, 1)
