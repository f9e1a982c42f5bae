"""Reward kernels against hand-computed values on constructed frames."""

from __future__ import annotations

import math

import torch

from mhc.layout import LAYOUT
from mhc.masks import preset_mask
from mhc.rewards import compute_energy_cost, compute_reward, compute_tracking_reward
from mhc.rotations import matrix_to_rot6d, quat_from_axis_angle, quat_to_matrix, rot6d_to_matrix


def _pair(deepmimic_dataset):
    frame = deepmimic_dataset.get("humanoid3d_walk").frames[10:11]
    return frame.clone(), frame.clone()


def test_perfect_tracking_scores_one_under_every_preset(deepmimic_dataset):
    sim, target = _pair(deepmimic_dataset)
    for preset in ("full", "proprio", "proprio_fk", "keypoints", "root", "vr", "keybodies", "upper_body+root"):
        terms = compute_tracking_reward(sim, target, preset_mask(preset)[None])
        assert torch.allclose(terms.total, torch.ones(1), atol=1e-5), preset


def test_height_term_by_hand_and_its_gate(deepmimic_dataset):
    sim, target = _pair(deepmimic_dataset)
    LAYOUT.view(target, "root_pos")[:, 2] += 0.02
    terms = compute_tracking_reward(sim, target, preset_mask("full")[None])
    assert math.isclose(terms.height.item(), math.exp(-8 * 0.02), rel_tol=1e-4)  # 0.852 < 0.9
    assert terms.orientation.item() == 0.0 and terms.velocity.item() == 0.0 and terms.joints.item() == 0.0


def test_velocity_term_by_hand(deepmimic_dataset):
    sim, target = _pair(deepmimic_dataset)
    LAYOUT.view(target, "root_lin_vel")[:, :2] += torch.tensor([0.03, 0.04])  # |Δv| = 0.05
    terms = compute_tracking_reward(sim, target, preset_mask("root")[None])
    assert math.isclose(terms.velocity.item(), math.exp(-0.05), rel_tol=1e-4)
    assert terms.joints.item() == 1.0  # the joystick selects no joint: the term is 1 and does not gate


def test_joint_term_uses_only_selected_bodies(deepmimic_dataset):
    sim, target = _pair(deepmimic_dataset)
    LAYOUT.view(target, "global_pos")[:, 0] += torch.tensor([0.01, 0.0, 0.0])  # pelvis off by 1 cm
    LAYOUT.view(target, "global_pos")[:, 5] = float("nan")  # right hand: masked below, never read
    mask = preset_mask("keypoints").clone()
    mask[LAYOUT.indices("global_pos", ["right_hand"])] = False
    terms = compute_tracking_reward(sim, target, mask[None])
    expected = (math.exp(-40 * 0.01) + 13) / 14  # 14 selected bodies, one 1 cm off
    assert math.isclose(terms.joints.item(), expected, rel_tol=1e-4)


def test_joint_term_compares_joint_rotation_angles_under_proprio(deepmimic_dataset):
    sim, target = _pair(deepmimic_dataset)
    rot6d = LAYOUT.view(target, "joint_rot6d")  # (1, 15, 6)
    turn = quat_to_matrix(quat_from_axis_angle(torch.tensor([0.6, 0.0, 0.8]), torch.tensor(0.1)))
    rot6d[:, 9] = matrix_to_rot6d(rot6d_to_matrix(rot6d[:, 9]) @ turn)  # one body's rotation 0.1 rad off
    terms = compute_tracking_reward(sim, target, preset_mask("proprio")[None])
    assert math.isclose(terms.joints.item(), (math.exp(-40 * 0.1) + 14) / 15, rel_tol=1e-4)  # 15 bodies selected


def test_orientation_term_from_heading_alone(deepmimic_dataset):
    sim, target = _pair(deepmimic_dataset)
    heading = LAYOUT.view(target, "root_heading")
    angle = torch.atan2(heading[:, 1], heading[:, 0]) + 0.05
    heading[:] = torch.stack((angle.cos(), angle.sin()), -1)
    terms = compute_tracking_reward(sim, target, preset_mask("root")[None])
    assert math.isclose(terms.orientation.item(), math.exp(-0.05), rel_tol=1e-3)


def test_energy_and_total_by_hand():
    action, previous = torch.tensor([[0.5, -0.5]]), torch.tensor([[0.0, 0.0]])
    energy = compute_energy_cost(action, previous, torch.tensor([100.0]))
    assert math.isclose(energy.item(), 0.01 * 1.0 + 0.0002 * 100.0, rel_tol=1e-6)
    from mhc.rewards import TrackingTerms

    terms = TrackingTerms(*(torch.tensor([v]) for v in (1.0, 0.95, 0.5, 0.25)))
    total = compute_reward(terms.total, style=torch.tensor([0.4]), energy=energy)
    assert math.isclose(total.item(), 0.5 * (2.7 / 4) + 0.5 * 0.4 - 0.03, rel_tol=1e-6)
