"""M+: combination, yaw rotation (FK and the fast channel transform), looping and the pair index."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mhc.augment import (
    LOWER_DOFS,
    MPlus,
    build_pairs,
    combine,
    copy_yawed,
    load_mplus,
    loop_to_length,
    rotate_yaw,
    save_mplus,  # fmt: skip
    yaw_frames,
)
from mhc.dataset import save_dataset
from mhc.humanoid import spec
from mhc.rotations import quat_rotate, yaw_quat

LOWER_BODIES = [
    spec.body_index(b)
    for b in ("pelvis", "right_thigh", "right_shin", "right_foot", "left_thigh", "left_shin", "left_foot")
]
UPPER_BODIES = [
    spec.body_index(b)
    for b in ("torso", "head", "right_upper_arm", "right_lower_arm", "left_upper_arm", "left_lower_arm")
]


def test_combining_a_clip_with_itself_gives_it_back(deepmimic_dataset):
    walk = deepmimic_dataset.get("humanoid3d_walk")
    assert torch.allclose(combine(walk, walk).frames, walk.frames, atol=1e-6)


def test_combined_clip_takes_legs_from_a_and_arms_from_b(deepmimic_dataset):
    walk, punch = deepmimic_dataset.get("humanoid3d_walk"), deepmimic_dataset.get("humanoid3d_punch")
    both = combine(walk, punch)
    assert both.num_frames == punch.num_frames  # the walk loops, so it is extended to the punch's length
    walk_long = loop_to_length(walk, both.num_frames)
    rel = lambda m: m.channel("global_pos") - m.channel("root_pos")[:, None]
    assert torch.allclose(rel(both)[:, LOWER_BODIES], rel(walk_long)[:, LOWER_BODIES], atol=1e-5)
    assert torch.allclose(
        both.channel("joint_rot6d")[:, UPPER_BODIES], punch.channel("joint_rot6d")[:, UPPER_BODIES], atol=1e-6
    )
    assert len(LOWER_DOFS) == 2 * (3 + 1 + 3)  # hip, knee, ankle per leg


def test_non_looping_pair_is_cropped(deepmimic_dataset):
    kick, punch = deepmimic_dataset.get("humanoid3d_kick"), deepmimic_dataset.get("humanoid3d_punch")
    assert not kick.loop and not punch.loop
    assert combine(punch, kick).num_frames == min(kick.num_frames, punch.num_frames)


def test_rotated_clip_is_the_rotation_of_the_original(deepmimic_dataset):
    run = deepmimic_dataset.get("humanoid3d_run")
    angle = 1.1
    turned = rotate_yaw(run, angle)
    pivot = run.channel("root_pos")[0] * torch.tensor([1.0, 1.0, 0.0])
    yaw = yaw_quat(torch.tensor(angle)).expand(run.num_frames, 15, 4)
    expected = quat_rotate(yaw, run.channel("global_pos") - pivot) + pivot
    assert torch.allclose(turned.channel("global_pos"), expected, atol=1e-5)
    assert torch.allclose(turned.channel("local_pos"), run.channel("local_pos"), atol=1e-5)
    speed = lambda m: m.channel("root_lin_vel")[:, :2].norm(dim=-1)
    assert torch.allclose(speed(turned), speed(run), atol=1e-4)


def test_fast_yaw_equals_the_fk_rotation_on_every_channel(deepmimic_dataset):
    cartwheel = deepmimic_dataset.get("humanoid3d_cartwheel")
    n = cartwheel.num_frames
    pivot = cartwheel.channel("root_pos")[0, :2].expand(n, 2)
    target = pivot + torch.tensor([3.0, -2.0])
    fast = yaw_frames(cartwheel.frames, torch.full((n,), -2.0), pivot, target)
    slow = rotate_yaw(cartwheel, -2.0).frames.clone()
    slow[:, :2] += torch.tensor([3.0, -2.0])  # root_pos x, y come first in the layout
    from mhc.layout import LAYOUT

    LAYOUT.view(slow, "global_pos")[..., :2] += torch.tensor([3.0, -2.0])
    assert torch.allclose(fast, slow, atol=1e-4)


def test_the_compiled_copy_turns_frames_as_the_fast_yaw_does(deepmimic_dataset):
    """copy_yawed (the sampler's) against yaw_frames on a clip's frames: to float32 rounding (its cos and sin
    are libm's, torch's are its own), and only the asked-for rows are written."""
    cartwheel = deepmimic_dataset.get("humanoid3d_cartwheel").frames
    out = np.full((40, cartwheel.shape[1]), 7.0, dtype=np.float32)
    for angle, first in ((-2.0, 0), (0.3, 17), (3.0, cartwheel.shape[0] - 30)):
        pivot, target = cartwheel[first, :2].tolist(), (4.0, -1.5)
        copy_yawed(cartwheel.numpy(), first, out[5:35], angle, pivot, target)
        expected = yaw_frames(cartwheel[first : first + 30], torch.full((30,), angle),
                              torch.tensor([pivot]).expand(30, 2), torch.tensor([target]).expand(30, 2))  # fmt: skip
        assert np.abs(out[5:35] - expected.numpy()).max() < 2e-6  # positions up to ~5 m
        assert (out[:5] == 7.0).all() and (out[35:] == 7.0).all()
    assert np.allclose(out[5:35, :2], np.array(target) + (cartwheel[cartwheel.shape[0] - 30 :, :2]
                       - cartwheel[cartwheel.shape[0] - 30, :2]).numpy() @ _turn(3.0).T, atol=1e-5)  # fmt: skip


def _turn(angle: float) -> np.ndarray:
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


def test_the_compiled_copy_refuses_rows_outside_the_frames(deepmimic_dataset):
    walk = deepmimic_dataset.get("humanoid3d_walk").frames.numpy()
    out = np.empty((10, walk.shape[1]), dtype=np.float32)
    with pytest.raises(ValueError, match=f"frames {walk.shape[0] - 5}..{walk.shape[0] + 4} outside the"):
        copy_yawed(walk, walk.shape[0] - 5, out, 0.0, (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(ValueError, match="must be"):
        copy_yawed(walk[:, :-1], 0, out, 0.0, (0.0, 0.0), (0.0, 0.0))


def test_looping_continues_the_trajectory(deepmimic_dataset):
    walk = deepmimic_dataset.get("humanoid3d_walk")
    long = loop_to_length(walk, 3 * walk.num_frames)
    step = (long.channel("root_pos")[1:, :2] - long.channel("root_pos")[:-1, :2]).norm(dim=-1)
    assert step.max() < 3 * step.median()  # no jump back to the start at the seams
    travel = (long.channel("root_pos")[-1, :2] - long.channel("root_pos")[0, :2]).norm()
    assert travel > 2.5 * (walk.channel("root_pos")[-1, :2] - walk.channel("root_pos")[0, :2]).norm()


def test_pair_index_counts_exclusions_and_file(tmp_path, deepmimic_dataset):
    n = len(deepmimic_dataset.motions)
    assert len(build_pairs(deepmimic_dataset).lower) == n * n
    lying = ("*getup*", "*crawl*", "*roll*")
    index = build_pairs(deepmimic_dataset, exclude_lower=lying)
    names = deepmimic_dataset.names()
    combos = [(names[a], names[b]) for a, b in zip(index.lower, index.upper) if a != b]
    assert not any("getup" in a or "crawl" in a or "roll" in a for a, _ in combos)
    sampled = build_pairs(deepmimic_dataset, pairs=20, seed=3)
    assert (
        len(sampled.lower) == n + 20 and (sampled.lower == build_pairs(deepmimic_dataset, pairs=20, seed=3).lower).all()
    )
    save_dataset(tmp_path / "d.npz", deepmimic_dataset)
    save_mplus(tmp_path / "m.npz", tmp_path / "d.npz", sampled)
    mplus = load_mplus(tmp_path / "m.npz", cache_size=4)
    assert len(mplus) == n + 20 and mplus.get(n).num_frames == mplus.entry_length(n)
    (tmp_path / "d.npz").write_bytes(b"changed")
    with pytest.raises(ValueError, match="changed since"):
        load_mplus(tmp_path / "m.npz")


def test_cache_is_bounded(deepmimic_dataset):
    mplus = MPlus(deepmimic_dataset, build_pairs(deepmimic_dataset, pairs=10, seed=0), cache_size=3)
    for k in range(len(mplus)):
        mplus.get(k)
    assert len(mplus._cache) == 3
    assert math.isclose(mplus.sizes()["materialised_bytes"], mplus.sizes()["frames"] * 347 * 4)
