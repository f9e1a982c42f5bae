"""VR logs (headset and controllers, 6-DoF over time) → directives of the head and hands.

Our own schema (documented in docs/formats.md), OpenXR conventions (right-handed, y up, -z forward, metres,
quaternions xyzw), JSON: {"devices": {"head": [...], "left": [...], "right": [...]}} with samples
{"t": seconds, "position": [x, y, z], "orientation": [x, y, z, w]}; or CSV with columns
device,t,px,py,pz,qx,qy,qz,qw. Readers for two real formats convert into it:
  A-Frame/WebVR recorder JSON (HTC Vive): Euler degrees in three.js order 'YXZ'; left/right come from
    gamepad.hand, never from the key name.
  Unity Quest 2 headset CSV (16 columns, left-handed): pos z and quaternion x, y negated into OpenXR.
Mapping onto our bodies: the headset is 9 cm in front of and 11 cm above our head body (the neck joint), in the
headset's frame; a controller's grip point is 8 cm in front of our hand body (the wrist), along the
controller's -z. The directive gives head and hand positions and orientations (the `vr` mask); a log with no
controllers gives the head alone.
"""

from __future__ import annotations

import csv
import json
import warnings
from pathlib import Path

import numpy as np
import torch

from mhc.convert.common import (
    Y_UP_FACING_NEG_Z,
    directive_from_channels,
    resample_linear,
    resample_quat,
    resample_times,
)
from mhc.directive import Directive
from mhc.humanoid import spec
from mhc.rotations import matrix_to_rot6d, quat_from_axis_angle, quat_mul, quat_to_matrix

HEADSET_FROM_NECK = np.array([0.0, 0.11, -0.09])  # OpenXR headset frame: up 11 cm, forward (-z) 9 cm
GRIP_FROM_WRIST = np.array([0.0, 0.0, -0.08])  # OpenXR controller frame: forward 8 cm
DEVICES = {"head": "head", "left": "left_hand", "right": "right_hand"}


def _euler_yxz_deg_to_quat(degrees: np.ndarray) -> np.ndarray:
    """three.js Euler angles (T, 3) in degrees, order 'YXZ' (R = Ry · Rx · Rz) → xyzw (T, 4)."""
    angles = torch.from_numpy(np.radians(np.asarray(degrees, dtype=np.float64)))
    x, y, z = (quat_from_axis_angle(torch.eye(3, dtype=angles.dtype)[k].expand(len(angles), 3), angles[:, k])
               for k in range(3))  # fmt: skip
    return quat_mul(quat_mul(y, x), z).numpy()


def read_aframe(path: Path) -> dict[str, dict]:
    data = json.loads(path.read_text())
    devices = {}
    if "camera" in data:
        devices["head"] = data["camera"]
    for value in data.values():
        hand = value.get("gamepad", {}).get("hand") if isinstance(value, dict) else None
        if hand in ("left", "right"):
            devices[hand] = value
    out = {}
    for device, value in devices.items():
        poses = value.get("poses", [])
        if len(poses) < 2:
            continue
        t = np.array([p["timestamp"] for p in poses]) / 1000.0
        pos = np.array([[p["position"][k] for k in "xyz"] for p in poses])
        quat = _euler_yxz_deg_to_quat([[p["rotation"][k] for k in "xyz"] for p in poses])
        out[device] = {"t": t, "position": pos, "orientation": quat}
    return out


def read_quest_csv(path: Path) -> dict[str, dict]:
    rows = []
    with path.open(newline="") as f:
        for number, row in enumerate(csv.reader(f), 1):
            if len(row) != 16:
                warnings.warn(f"{path}: skipped line {number} with {len(row)} of 16 fields (truncated?)", stacklevel=2)
                continue
            rows.append([float(v) for v in row])
    if len(rows) < 2:
        raise ValueError(f"{path}: fewer than 2 complete rows")
    a = np.array(rows)
    t = (a[:, 1] - a[0, 1]) * 1e-7  # UTC .NET ticks of 100 ns
    pos = a[:, 9:12] * np.array([1.0, 1.0, -1.0])  # Unity (left-handed) → OpenXR
    quat = a[:, 12:16] * np.array([-1.0, -1.0, 1.0, 1.0])
    return {"head": {"t": t, "position": pos, "orientation": quat}}


def read_schema(path: Path) -> dict[str, dict]:
    """Our own JSON or CSV schema (see the module docstring)."""
    if path.suffix.lower() == ".csv":
        samples: dict[str, list] = {}
        with path.open(newline="") as f:
            for row in csv.DictReader(f):
                samples.setdefault(row["device"], []).append(row)
        devices = {k: [{"t": float(r["t"]), "position": [float(r[c]) for c in ("px", "py", "pz")],
                        "orientation": [float(r[c]) for c in ("qx", "qy", "qz", "qw")]} for r in v]
                   for k, v in samples.items()}  # fmt: skip
    else:
        devices = json.loads(path.read_text())["devices"]
    return {k: {"t": np.array([s["t"] for s in v], dtype=np.float64),
                "position": np.array([s["position"] for s in v], dtype=np.float64),
                "orientation": np.array([s["orientation"] for s in v], dtype=np.float64)}
            for k, v in devices.items() if k in DEVICES}  # fmt: skip


def read_vr_log(path: str | Path) -> tuple[dict[str, dict], str]:
    """Device tracks in OpenXR conventions, and the format name."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such VR log")
    try:
        if path.suffix.lower() == ".json":
            head = json.loads(path.read_text())
            tracks, kind = (read_schema(path), "mhc-vr") if "devices" in head else (read_aframe(path), "aframe")
        elif path.suffix.lower() == ".csv":
            tracks, kind = read_schema(path), "mhc-vr"
        else:
            tracks, kind = read_quest_csv(path), "unity-quest"
    except (KeyError, TypeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a VR log this reader knows ({type(exc).__name__}: {exc})") from None
    if "head" not in tracks:
        raise ValueError(f"{path}: no headset track")
    for device, track in tracks.items():
        if not (np.isfinite(track["position"]).all() and np.isfinite(track["orientation"]).all()):
            raise ValueError(f"{path}: non-finite {device} poses")
    return tracks, kind


def vr_directive(path: str | Path) -> Directive:
    """The head-and-hands directive of a VR log, at 30 Hz on the headset's clock."""
    tracks, kind = read_vr_log(path)
    head_t = tracks["head"]["t"]
    keep = np.concatenate(([True], np.diff(head_t) > 0))
    times = resample_times(head_t[keep])
    n = len(times)
    pos, rot = np.zeros((n, spec.NUM_BODIES, 3)), np.zeros((n, spec.NUM_BODIES, 6))
    given = np.zeros((n, spec.NUM_BODIES), dtype=bool)
    axes = Y_UP_FACING_NEG_Z
    for device, track in tracks.items():
        t = track["t"]
        ok = np.concatenate(([True], np.diff(t) > 0))
        t, p, q = t[ok], track["position"][ok], track["orientation"][ok]
        p30, _ = resample_linear(t, p, times)
        q30 = resample_quat(t, q[:, None], times)[:, 0]
        rot_xr = quat_to_matrix(torch.from_numpy(q30)).numpy()
        offset = HEADSET_FROM_NECK if device == "head" else GRIP_FROM_WRIST
        body_xr = p30 - np.einsum("tij,j->ti", rot_xr, offset)
        b = spec.body_index(DEVICES[device])
        pos[:, b] = body_xr @ axes.T
        rot[:, b] = matrix_to_rot6d(torch.from_numpy(axes @ rot_xr @ axes.T)).numpy()
        given[:, b] = (times >= t[0]) & (times <= t[-1])
    devices = sorted(tracks)
    provenance = {"source": str(path), "format": kind, "devices": devices,
                  "headset_from_neck_m": HEADSET_FROM_NECK.tolist(), "grip_from_wrist_m": GRIP_FROM_WRIST.tolist()}  # fmt: skip
    channels = {"global_pos": (pos, given[..., None]), "global_rot6d": (rot, given[..., None])}
    return directive_from_channels(channels, 30.0, "vr", Path(path).stem, provenance)
