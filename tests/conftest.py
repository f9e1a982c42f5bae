"""Shared fixtures: paths to the real recordings in ../shared/data and a per-session cache folder."""

from __future__ import annotations

import os
from pathlib import Path

import pybullet_data
import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "data"
MOCAP = SHARED / "mocap"
DEEPMIMIC_DIR = Path(pybullet_data.getDataPath()) / "data" / "motions"


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Generated models go to a temporary cache, never into the repo or the user's cache."""
    os.environ["MHC_CACHE"] = str(tmp_path_factory.mktemp("mhc_cache"))


def shared_file(*parts: str) -> Path:
    """A file under ../shared/data, skipping the test when the checkout has no shared/ beside it."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared test data not found: {path}")
    return path


@pytest.fixture(scope="session")
def deepmimic_dataset():
    """The embedded DeepMimic clips, prepared as prepare-data does (ground-aligned), once per session."""
    from mhc.prepare import expand_inputs, prepare, resolve_manifest

    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    return dataset
