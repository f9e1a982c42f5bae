"""Mask presets, joint-level masking and the training mask sampler."""

from __future__ import annotations

import pytest
import torch

from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.masks import PRESETS, MaskSampler, hide_named_bodies, preset_mask


def _selected_channels(mask: torch.Tensor) -> set[str]:
    return {n for n, c in LAYOUT.channels.items() if mask[c.slice].any()}


def test_presets_select_what_each_modality_gives():
    assert _selected_channels(preset_mask("keypoints")) == {"global_pos"}
    assert _selected_channels(preset_mask("proprio")) == {
        "root_pos",
        "root_quat",
        "root_rot6d",
        "root_lin_vel",
        "root_ang_vel",
        "root_heading",
        "joint_rot6d",
    }
    assert _selected_channels(preset_mask("full")) == _selected_channels(preset_mask("proprio")) | {"local_pos"}
    joystick = preset_mask("root")
    assert joystick.sum() == 5  # vx, vy, heading (cos, sin), height
    assert (
        joystick[LAYOUT.indices("root_pos", components=[2])].all()
        and not joystick[LAYOUT.indices("root_pos", components=[0])].any()
    )
    vr = LAYOUT.view(preset_mask("vr"), "global_pos").any(-1)
    assert [spec.BODY_NAMES[i] for i in vr.nonzero().flatten()] == ["head", "right_hand", "left_hand"]
    assert LAYOUT.view(preset_mask("vr"), "global_rot6d").any(-1).sum() == 3
    keybodies = LAYOUT.view(preset_mask("keybodies"), "global_pos").any(-1)
    assert keybodies.sum() == 5


def test_combined_presets_and_unknown_names():
    both = preset_mask("upper_body+root")
    assert torch.equal(both, preset_mask("upper_body") | preset_mask("root"))
    assert not LAYOUT.view(both, "local_pos")[spec.body_index("left_shin")].any()
    with pytest.raises(ValueError, match="presets: full"):
        preset_mask("everything")


def test_joint_masking_touches_only_position_channels():
    mask = hide_named_bodies(preset_mask("full") | preset_mask("keypoints"), ["head", "left_foot"])
    for channel in ("local_pos", "global_pos"):
        hidden = ~LAYOUT.view(mask, channel).any(-1)
        assert [spec.BODY_NAMES[i] for i in hidden.nonzero().flatten()] == ["head", "left_foot"]
    assert LAYOUT.view(mask, "joint_rot6d").all() and LAYOUT.view(mask, "root_pos").all()


def test_sampler_follows_the_paper_recipe():
    sampler = MaskSampler({"full": 1.0, "keypoints": 3.0}, p_joint=0.5)
    masks, preset = sampler.sample(20000, torch.Generator().manual_seed(0))
    assert abs((preset == 1).float().mean().item() - 0.75) < 0.02
    visible = LAYOUT.view(masks, "global_pos").any(-1).sum(-1)[preset == 1].float()
    joint_masked = visible < spec.NUM_BODIES
    # half the episodes get a joint mask; of those, round(U[0,100] % · 15) bodies are hidden (0 hides none)
    expected_masked = 0.5 * (1 - 1 / 30)
    assert abs(joint_masked.float().mean().item() - expected_masked) < 0.02
    assert abs((spec.NUM_BODIES - visible[joint_masked]).mean().item() - 7.75) < 0.3  # E[count | count > 0]
    assert torch.equal(
        LAYOUT.view(masks, "root_heading")[preset == 0].all(-1), torch.ones(int((preset == 0).sum()), dtype=torch.bool)
    )


def test_sampler_validates_its_pool():
    with pytest.raises(ValueError):
        MaskSampler({"full": -1.0})
    with pytest.raises(ValueError, match="unknown mask preset"):
        MaskSampler({"bogus": 1.0})
    assert set(MaskSampler().names) == set(PRESETS)
