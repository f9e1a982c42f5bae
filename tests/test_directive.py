"""Directives and their file: masked values are never read, and bad files get clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mhc.directive import Directive, load_directive, save_directive
from mhc.layout import LAYOUT


@pytest.fixture()
def walk(deepmimic_dataset):
    return deepmimic_dataset.get("humanoid3d_walk")


def test_round_trip_with_time_varying_mask(tmp_path, walk):
    d = Directive.from_motion(walk, "keypoints", modality="video")
    d.mask[5:9, LAYOUT.indices("global_pos", ["left_hand"])] = False  # an occlusion
    save_directive(tmp_path / "d.npz", d)
    back = load_directive(tmp_path / "d.npz")
    assert torch.equal(back.mask, d.mask) and back.modality == "video" and back.provenance["mask"] == "keypoints"
    assert torch.allclose(back.masked_values(), d.masked_values())


def test_masked_entries_are_never_read(tmp_path, walk):
    """NaN under the mask changes nothing: not the saved file, not the values a consumer sees."""
    clean = Directive.from_motion(walk, "vr", modality="vr")
    dirty = Directive.from_motion(walk, "vr", modality="vr")
    dirty.values[~dirty.mask] = float("nan")
    assert torch.equal(dirty.masked_values(), clean.masked_values())
    save_directive(tmp_path / "dirty.npz", dirty)
    assert torch.equal(load_directive(tmp_path / "dirty.npz").masked_values(), clean.masked_values())
    values, mask = dirty.channel("global_pos")
    assert torch.isfinite(values).all() and mask.shape == (walk.num_frames, 15, 3)


def _arrays(tmp_path, walk) -> dict:
    save_directive(tmp_path / "ok.npz", Directive.from_motion(walk, "full"))
    return dict(np.load(tmp_path / "ok.npz"))


@pytest.mark.parametrize(
    "edit, problem",
    [
        (lambda a: a.update(format_version=np.array("mhc-directive-0")), "version mhc-directive-0"),
        (lambda a: a.pop("mask"), "missing keys"),
        (lambda a: a.update(mask=a["mask"][:, :10]), "must both be"),
        (
            lambda a: a["values"].__setitem__((3, LAYOUT.indices("root_pos")[0]), np.nan),
            "non-finite selected value in channel root_pos at frame 3",
        ),
    ],
)
def test_bad_directive_files(tmp_path, walk, edit, problem):
    arrays = _arrays(tmp_path, walk)
    edit(arrays)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=problem) as info:
        load_directive(tmp_path / "bad.npz")
    assert "bad.npz" in str(info.value)


def test_nan_under_the_mask_is_accepted_on_load(tmp_path, walk):
    arrays = _arrays(tmp_path, walk)
    arrays["mask"][:, LAYOUT.indices("global_pos")] = False
    arrays["values"][:, LAYOUT.indices("global_pos")] = np.nan
    np.savez(tmp_path / "occluded.npz", **arrays)
    assert load_directive(tmp_path / "occluded.npz").num_frames == walk.num_frames
