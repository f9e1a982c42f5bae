"""The dataset file: round trip, numpy-only reading, validation and atomic writes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mhc.dataset import Dataset, load_dataset, save_dataset
from mhc.formats import read_motion
from tests.conftest import DEEPMIMIC_DIR


@pytest.fixture(scope="module")
def two_clips():
    return Dataset([read_motion(DEEPMIMIC_DIR / f"humanoid3d_{n}.txt") for n in ("walk", "kick")], [1.0, 2.5])


def test_round_trip(tmp_path, two_clips):
    path = tmp_path / "d.npz"
    save_dataset(path, two_clips)
    back = load_dataset(path)
    assert back.names() == ["humanoid3d_walk", "humanoid3d_kick"] and back.weights == [1.0, 2.5]
    for a, b in zip(two_clips.motions, back.motions):
        assert torch.allclose(a.frames, b.frames) and a.loop == b.loop


def test_readable_with_numpy_alone(tmp_path, two_clips):
    path = tmp_path / "d.npz"
    save_dataset(path, two_clips)
    with np.load(path, allow_pickle=False) as data:
        start, length = data["clip_start"][1], data["clip_length"][1]
        kick = data["global_pos"][start : start + length]
        assert kick.shape == (47, 15, 3) and list(data["body_names"])[:2] == ["pelvis", "torso"]
        layout = {c["name"]: c for c in json.loads(str(data["layout"]))}
        g = layout["global_pos"]
        assert np.array_equal(
            data["frames"][start : start + length, g["start"] : g["start"] + 45].reshape(-1, 15, 3), kick
        )


def test_bad_dataset_files(tmp_path, two_clips):
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 broken zip")
    with pytest.raises(ValueError, match="junk.npz: not a readable dataset file"):
        load_dataset(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(2))
    with pytest.raises(ValueError, match="other.npz: not an mhc dataset"):
        load_dataset(tmp_path / "other.npz")
    path = tmp_path / "d.npz"
    save_dataset(path, two_clips)
    arrays = dict(np.load(path))
    arrays["format_version"] = np.array("mhc-dataset-0")
    np.savez(tmp_path / "old.npz", **arrays)
    with pytest.raises(ValueError, match="version mhc-dataset-0"):
        load_dataset(tmp_path / "old.npz")


def test_failed_write_leaves_nothing(tmp_path, two_clips, monkeypatch):
    """If writing dies half-way, neither the target nor a temporary file is left behind."""

    def explode(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", explode)
    with pytest.raises(OSError):
        save_dataset(tmp_path / "d.npz", two_clips)
    assert list(tmp_path.iterdir()) == []
