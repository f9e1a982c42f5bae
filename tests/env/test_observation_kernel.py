"""The numba observation kernel against the torch observation it replaces in the compiled env."""

import numpy as np
import pytest
import torch

from mhc.env.observation_kernel import look_blocks, observe, write_look_blocks
from mhc.env.observations import LOOK_GIVEN_X, LOOK_GIVEN_Y, LOOK_WIDTH, POSE_SIZE, look_block, lookahead_size
from mhc.env.vec_env import observation
from mhc.layout import LAYOUT
from mhc.rotations import yaw_quat


def _case(n: int, length: int, horizon: int, seed: int) -> tuple[torch.Tensor, ...]:
    """Random frames with unit root quaternions, random look blocks whose given flags are 0 or 1, random t."""
    generator = torch.Generator().manual_seed(seed)
    frames = torch.randn(n, LAYOUT.size, generator=generator) * 3.0
    quat = torch.randn(n, 4, generator=generator)
    frames[:, LAYOUT.channel("root_quat").slice] = quat / quat.norm(dim=-1, keepdim=True)
    look = torch.randn(n, length, LOOK_WIDTH, generator=generator) * 3.0
    for flags in (LOOK_GIVEN_X, LOOK_GIVEN_Y):
        look[..., flags] = (torch.rand(n, length, flags.stop - flags.start, generator=generator) > 0.3).float()
    t = torch.randint(0, length - horizon, (n,), generator=generator)
    return frames, look, t


@pytest.mark.parametrize(("n", "horizon"), [(1, 1), (7, 10), (64, 10), (5, 3)])
def test_the_kernel_equals_the_torch_observation(n, horizon):
    frames, look, t = _case(n, 40, horizon, seed=n)
    expected = observation(frames, look, torch.arange(n), t, horizon)
    got = observe(frames, look, t, horizon)
    assert got.shape == (n, POSE_SIZE + lookahead_size(horizon))
    assert np.abs((got - expected).numpy()).max() < 2e-5  # float32 rounding of values up to ~15


def test_the_kernel_on_look_blocks_of_real_masked_frames(deepmimic_dataset):
    """Look blocks built from dataset frames under a keypoints-like mask (global positions only): hidden pairs
    stay zero, given ones are turned into the current heading frame."""
    frames = deepmimic_dataset.get("humanoid3d_walk").frames[:40].float()
    mask = torch.zeros(LAYOUT.size, dtype=torch.bool)
    mask[LAYOUT.channel("global_pos").slice] = True
    look = look_block(frames[None], mask[None, None])
    current = frames[5:6].clone()
    current[:, LAYOUT.channel("root_quat").slice] = yaw_quat(torch.tensor([0.7]))  # a turned humanoid
    t = torch.tensor([3])
    expected = observation(current, look, torch.arange(1), t, 10)
    got = observe(current, look, t, 10)
    assert np.abs((got - expected).numpy()).max() < 1e-5
    assert got[:, POSE_SIZE:].abs().sum() > 1.0  # the given positions reach the observation


def test_a_lookahead_past_the_directive_is_refused():
    frames, look, t = _case(3, 20, 10, seed=0)
    t[1] = 10  # frames 11..20 of a 20-frame block
    with pytest.raises(ValueError, match="env 1 at t = 10 looks past its 20 directive frames"):
        observe(frames, look, t, 10)


def test_a_mismatched_batch_is_refused():
    frames, look, t = _case(3, 20, 5, seed=0)
    with pytest.raises(ValueError, match="do not fit 2 envs' look blocks"):
        observe(frames, look[:2], t, 5)
    with pytest.raises(ValueError, match=r"of envs \[0, 3\]"):  # a row outside the 3 envs
        observe(frames[:2], look, t, 5, rows=np.array([0, 3]))


def test_the_kernel_observes_some_envs_as_it_observes_them_all():
    """The observations of envs `rows` (an episode start's) from their own frames and every env's look blocks and
    times: equal to those rows of all envs' observations, in the rows' order."""
    frames, look, t = _case(6, 30, 10, seed=3)
    rows = np.array([4, 1, 5])
    got = observe(frames[rows], look, t, 10, rows=rows)
    assert torch.equal(got, observe(frames, look, t, 10)[rows])
    assert observe(frames[:0], look, t, 10, rows=rows[:0]).shape == (0, POSE_SIZE + lookahead_size(10))


@pytest.mark.parametrize("per_frame", [False, True])
def test_the_compiled_look_blocks_equal_the_torch_ones(deepmimic_dataset, per_frame):
    """look_blocks against observations.look_block, bit for bit (copies and bits, nothing rounded), on dataset
    frames under random masks (one for all of an episode's frames, or one a frame), with NaN in hidden values."""
    generator = torch.Generator().manual_seed(int(per_frame))
    frames = deepmimic_dataset.get("humanoid3d_run").frames[:24].float().expand(5, 24, -1).clone()
    frames[0, 3, LAYOUT.channel("global_pos").slice] = float("nan")
    mask = torch.rand(5, 24 if per_frame else 1, LAYOUT.size, generator=generator) < torch.tensor(
        [1.0, 0.2, 0.5, 0.9, 0.0])[:, None, None]  # fmt: skip
    mask[0] = True
    mask[0, :, LAYOUT.channel("global_pos").slice] = False  # the NaN hidden
    expected, got = look_block(frames, mask), look_blocks(frames, mask)
    assert torch.isfinite(expected).all() and torch.equal(got, expected)
    assert (got[2] != 0).any() and (got[4] == 0).all()  # given values pass, none of a mask hiding all


def test_look_blocks_written_in_place_equal_those_made_apart(deepmimic_dataset):
    """write_look_blocks into an env's look buffer: frames lo..hi-1 of the given rows equal look_blocks of those
    frames, under one mask an episode; every other row and frame keeps what it held."""
    frames = deepmimic_dataset.get("humanoid3d_walk").frames[:30].float()
    directive = frames.expand(4, 30, -1).clone().numpy()
    directive[2] *= 0.5  # rows that differ
    look = np.full((4, 30, LOOK_WIDTH), 7.0, dtype=np.float32)
    rows, mask = np.array([2, 0]), np.ones((2, 1, LAYOUT.size), dtype=bool)
    mask[1, 0, LAYOUT.channel("global_pos").slice] = False
    write_look_blocks(directive, mask, rows, 5, 17, look)
    expected = look_blocks(torch.from_numpy(directive[rows, 5:17]), torch.from_numpy(mask))
    assert torch.equal(torch.from_numpy(look[rows, 5:17]), expected)
    untouched = np.ones((4, 30), dtype=bool)
    untouched[np.ix_(rows, range(5, 17))] = False
    assert (look[untouched] == 7.0).all()
    with pytest.raises(ValueError, match=r"write_look_blocks: .* do not fit frames 5..30 of envs \[2, 0\]"):
        write_look_blocks(directive, mask, rows, 5, 31, look)


def test_look_blocks_refuse_a_mask_that_does_not_fit():
    frames = torch.zeros(2, 6, LAYOUT.size)
    with pytest.raises(ValueError, match=r"look_blocks: frames \(2, 6, \d+\) and mask \(2, 3, \d+\)"):
        look_blocks(frames, torch.ones(2, 3, LAYOUT.size, dtype=torch.bool))
