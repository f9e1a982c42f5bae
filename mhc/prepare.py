"""prepare-data: inputs (files, folders, globs, manifests) → clips → one dataset file.

A manifest (datasets/*.yaml) lists clips with a path, and optionally weight, frames [start, end) at the clip's
30 Hz rate, format and name. `root: pybullet_data` resolves paths inside the installed pybullet_data; otherwise
paths are relative to the manifest.
"""

from __future__ import annotations

import glob
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from mhc.dataset import Dataset
from mhc.formats import MOTION_SUFFIXES, MotionFormatError, read_motion
from mhc.motion import Motion

DATASETS_DIR = Path(__file__).resolve().parent.parent / "datasets"


@dataclass
class ClipSpec:
    """One clip to import."""

    path: Path
    weight: float = 1.0
    frames: tuple[int, int] | None = None
    format: str | None = None
    name: str | None = None


@dataclass
class ClipReport:
    """What happened to one clip: a row of the summary table."""

    name: str
    source: str
    frames: int = 0
    seconds: float = 0.0
    retarget_error_mm: float | None = None
    warnings: list[str] = field(default_factory=list)
    error: str | None = None
    import_seconds: float = 0.0


def _pybullet_data_root() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def resolve_manifest(name_or_path: str | Path) -> Path:
    """A manifest path, or the name of one shipped in datasets/ (e.g. "deepmimic")."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return path
    shipped = DATASETS_DIR / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    known = ", ".join(p.stem for p in sorted(DATASETS_DIR.glob("*.yaml")))
    raise ValueError(f"{name_or_path}: no such manifest (shipped manifests: {known})")


def load_manifest(path: str | Path) -> list[ClipSpec]:
    """Clip specs from a manifest file; errors name the file and the bad entry."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read manifest ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("clips"), list):
        raise ValueError(f"{path}: a manifest needs a 'clips' list")
    root = _pybullet_data_root() if doc.get("root") == "pybullet_data" else path.parent / doc.get("root", ".")
    specs = []
    for i, clip in enumerate(doc["clips"]):
        if not isinstance(clip, dict) or "path" not in clip:
            raise ValueError(f"{path}: clip {i} needs a 'path'")
        frames = tuple(clip["frames"]) if clip.get("frames") is not None else None
        if frames is not None and (
            len(frames) != 2 or frames[0] < 0 or (frames[1] is not None and frames[1] <= frames[0])
        ):
            raise ValueError(
                f"{path}: clip {i} frames must be [start, end) with 0 <= start < end, got {clip['frames']}"
            )
        specs.append(
            ClipSpec(root / clip["path"], float(clip.get("weight", 1.0)), frames, clip.get("format"), clip.get("name"))
        )
    return specs


def _looks_like_motion(path: Path) -> bool:
    """In a folder scan, skip files that only share a motion suffix (e.g. a README.txt)."""
    if path.suffix.lower() != ".txt":
        return path.suffix.lower() in MOTION_SUFFIXES
    with open(path, "rb") as f:
        return f.read(64).lstrip().startswith(b"{")


def expand_inputs(inputs: list[str], format: str | None = None) -> list[ClipSpec]:
    """Clip specs from files, folders (recursive), glob patterns and manifests, in the order given."""
    specs: list[ClipSpec] = []
    for item in inputs:
        path = Path(item)
        if path.suffix in (".yaml", ".yml"):
            specs += load_manifest(resolve_manifest(item))
        elif path.is_dir():
            specs += [
                ClipSpec(p, format=format) for p in sorted(path.rglob("*")) if p.is_file() and _looks_like_motion(p)
            ]
        elif any(ch in item for ch in "*?["):
            matches = sorted(Path(p) for p in glob.glob(item, recursive=True))
            if not matches:
                raise ValueError(f"{item}: the pattern matches no file")
            specs += [ClipSpec(p, format=format) for p in matches if p.is_file()]
        else:
            specs.append(ClipSpec(path, format=format))
    return specs


def import_clip(spec: ClipSpec, ground_align: bool = True, **options) -> Motion:
    """Read, crop and ground-align one clip."""
    motion = read_motion(spec.path, spec.format, **options)
    if spec.frames is not None:
        start, end = spec.frames
        if start >= motion.num_frames:
            raise MotionFormatError(
                spec.path, f"frames [{start}, {end}) start past the clip's {motion.num_frames} frames"
            )
        motion = motion.cropped(start, end)
    if ground_align:
        motion = motion.ground_aligned()
    if spec.name:
        motion.name = spec.name
    return motion


def _unique_names(motions: list[Motion]) -> None:
    seen: dict[str, int] = {}
    for m in motions:
        if m.name in seen:
            seen[m.name] += 1
            m.name = f"{m.name}_{seen[m.name]}"
        else:
            seen[m.name] = 0


def prepare(specs: list[ClipSpec], ground_align: bool = True, skip_bad: bool = False, progress=None, **options):
    """Import every clip; returns (Dataset, reports). A bad clip raises unless skip_bad, which records it."""
    motions, weights, reports = [], [], []
    for spec in specs:
        start = time.perf_counter()
        try:
            motion = import_clip(spec, ground_align, **options)
        except (MotionFormatError, ValueError) as exc:
            if not skip_bad:
                raise
            reports.append(ClipReport(spec.path.stem, str(spec.path), error=str(exc)))
            continue
        finally:
            if progress is not None:
                progress.update(1)
        motions.append(motion)
        weights.append(spec.weight)
        reports.append(_report(motion, time.perf_counter() - start))
    _unique_names(motions)
    for report, motion in zip((r for r in reports if r.error is None), motions):
        report.name = motion.name
    return Dataset(motions, weights), reports


def _report(motion: Motion, elapsed: float) -> ClipReport:
    warnings = []
    error = motion.meta.get("retarget_error_mm")
    if error is not None and error > 50.0:
        warnings.append(f"retarget error {error:.0f} mm")
    if motion.meta.get("dropped_nodes"):
        warnings.append(f"dropped {', '.join(motion.meta['dropped_nodes'])}")
    shift = motion.meta.get("ground_shift_m", 0.0)
    if abs(shift) > 0.05:
        warnings.append(f"moved {shift * 100:+.0f} cm to the ground")
    return ClipReport(
        motion.name, motion.source, motion.num_frames, motion.duration, error, warnings, import_seconds=elapsed
    )
