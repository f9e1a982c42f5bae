"""Joint maps (retarget/maps/*.yaml): which source joint drives which body of the mhc humanoid.

Schema: name; detect (joint names whose presence identifies the skeleton); units_to_m; joints (our body → source
joint, every one of our 15 bodies); points (optional extra targets: a point `offset` in one of our bodies' frames
← a source joint, with a weight); skeleton (optional rest skeleton, for parameter formats such as SMPL).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import yaml

from mhc.humanoid import spec

MAPS_DIR = Path(__file__).parent / "maps"


@dataclass(frozen=True)
class PointTarget:
    """A point at `offset` (m) in our body's frame that follows source joint `source`."""

    body: str
    offset: tuple[float, float, float]
    source: str
    weight: float = 1.0


@dataclass(frozen=True)
class JointMap:
    """A parsed joint map (see the module docstring)."""

    name: str
    detect: tuple[str, ...]
    units_to_m: float
    joints: dict[str, str]
    points: tuple[PointTarget, ...] = ()
    skeleton: dict = field(default_factory=dict)

    def source_names(self) -> set[str]:
        """Every source joint the map reads."""
        return set(self.joints.values()) | {p.source for p in self.points}

    def fits(self, names: list[str] | set[str]) -> bool:
        """Whether a skeleton with these joint names has everything this map needs."""
        names = set(names)
        return set(self.detect) <= names and self.source_names() <= names


def parse_map(path: Path) -> JointMap:
    """Load and validate one map file."""
    doc = yaml.safe_load(path.read_text())
    missing = [b for b in spec.BODY_NAMES if b not in doc.get("joints", {})]
    unknown = [b for b in doc.get("joints", {}) if b not in spec.BODY_NAMES]
    if missing or unknown:
        raise ValueError(f"{path}: joint map must name all 15 bodies (missing {missing}, unknown {unknown})")
    points = tuple(
        PointTarget(p["body"], tuple(p["offset"]), p["source"], float(p.get("weight", 1.0)))
        for p in doc.get("points", [])
    )
    for p in points:
        spec.body_index(p.body)
    return JointMap(
        doc["name"], tuple(doc.get("detect", [])), float(doc["units_to_m"]), dict(doc["joints"]), points,
        doc.get("skeleton", {}),
    )  # fmt: skip


@lru_cache(maxsize=None)
def available_maps() -> dict[str, JointMap]:
    """Every map shipped in retarget/maps, by name."""
    maps = {}
    for path in sorted(MAPS_DIR.glob("*.yaml")):
        m = parse_map(path)
        maps[m.name] = m
    return maps


def get_map(name: str) -> JointMap:
    """A shipped map by name, or a map file by path; the error lists the shipped names."""
    if name.endswith((".yaml", ".yml")):
        return parse_map(Path(name))
    maps = available_maps()
    if name not in maps:
        raise ValueError(f"unknown joint map {name!r}; available: {', '.join(maps)}")
    return maps[name]


def detect_map(names: list[str]) -> JointMap | None:
    """The first shipped map that fits a skeleton's joint names, or None."""
    return next((m for m in available_maps().values() if m.fits(names)), None)
