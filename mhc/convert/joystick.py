"""Joystick commands → root directives (planar velocity, heading, pelvis height: the `root` mask).

Command log (CSV, header required): t (s), forward, lateral (m/s, in the heading frame), then either turn_rate
(rad/s) or heading (rad), optional height (m, the pelvis; default standing 0.88) and buttons (free text, kept in
the provenance). Commands hold until the next row. A script is the same, written as steps:
  "walk 2s; turn left 90; run 3s; crouch 2s; strafe right 1.5s; stop 1s"
walk 1.2 m/s, run 3.0 m/s, strafe 0.8 m/s sideways, crouch holds the pelvis at 0.55 m, turn rotates in place at
90 °/s, stop stands still. Both are integrated at 30 Hz from the origin, facing +x.
An upper-body clip can be layered on (e.g. waving while walking): its joint rotations of the torso, head and
arms are added under the `upper_body` joint-rotation mask.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from mhc.convert.common import directive_from_channels
from mhc.directive import Directive
from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.masks import UPPER_BODIES

STAND_HEIGHT, CROUCH_HEIGHT = 0.88, 0.55
SPEEDS = {"walk": 1.2, "run": 3.0, "strafe": 0.8}
TURN_RATE = math.radians(90.0)
FPS = 30.0
_STEP = re.compile(r"^(walk|run|crouch|stop|strafe\s+(?:left|right)|turn\s+(?:left|right))\s*([-+0-9.]+)\s*(s|deg)?$")


def parse_script(script: str) -> list[dict]:
    """Steps → command segments [{duration, forward, lateral, turn_rate, height}]."""
    segments = []
    for raw in script.split(";"):
        step = " ".join(raw.strip().lower().split())
        if not step:
            continue
        m = _STEP.match(step)
        if not m:
            raise ValueError(f"script step {raw.strip()!r}: expected e.g. 'walk 2s', 'turn left 90', 'crouch 1.5s'")
        verb, amount = m.group(1), float(m.group(2))
        if amount <= 0:
            raise ValueError(f"script step {raw.strip()!r}: the amount must be positive")
        seg = {"forward": 0.0, "lateral": 0.0, "turn_rate": 0.0, "height": STAND_HEIGHT, "duration": amount}
        if verb in ("walk", "run"):
            seg["forward"] = SPEEDS[verb]
        elif verb.startswith("strafe"):
            seg["lateral"] = SPEEDS["strafe"] * (1 if verb.endswith("left") else -1)
        elif verb == "crouch":
            seg["height"] = CROUCH_HEIGHT
        elif verb.startswith("turn"):
            seg["turn_rate"] = TURN_RATE * (1 if verb.endswith("left") else -1)
            seg["duration"] = math.radians(amount) / TURN_RATE
        segments.append(seg)
    if not segments:
        raise ValueError("empty joystick script")
    return segments


def read_command_log(path: str | Path) -> tuple[list[dict], list[str]]:
    """A command log CSV → segments (each row holds until the next; the last for 1/30 s) and button events."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the command log ({exc})") from None
    if not rows:
        raise ValueError(f"{path}: no commands")
    need = {"t", "forward", "lateral"}
    if not need <= set(rows[0]) or not ({"turn_rate", "heading"} & set(rows[0])):
        raise ValueError(f"{path}: needs columns t, forward, lateral and turn_rate or heading; has {list(rows[0])}")
    try:
        t = np.array([float(r["t"]) for r in rows])
        values = [{k: float(r[k]) for k in ("forward", "lateral", "turn_rate", "heading", "height") if r.get(k)}
                  for r in rows]  # fmt: skip
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{path}: times must increase")
    segments, buttons = [], []
    for i, v in enumerate(values):
        duration = (t[i + 1] - t[i]) if i + 1 < len(t) else 1.0 / FPS
        seg = {"forward": v["forward"], "lateral": v["lateral"], "turn_rate": v.get("turn_rate", 0.0),
               "height": v.get("height", STAND_HEIGHT), "duration": duration}  # fmt: skip
        if "heading" in v:
            seg["heading"] = v["heading"]
        segments.append(seg)
        if rows[i].get("buttons"):
            buttons.append(f"{t[i]:.3f}:{rows[i]['buttons']}")
    return segments, buttons


def integrate(segments: list[dict]) -> dict[str, np.ndarray]:
    """Root position, heading and world velocity at 30 Hz from command segments."""
    per_frame = []
    for seg in segments:
        per_frame += [seg] * max(1, round(seg["duration"] * FPS))
    n = len(per_frame) + 1
    pos, yaw, vel, height = np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2)), np.zeros(n)
    height[0] = per_frame[0]["height"]
    for k, seg in enumerate(per_frame):
        heading = seg.get("heading")
        yaw[k + 1] = heading if heading is not None else yaw[k] + seg["turn_rate"] / FPS
        c, s = math.cos(yaw[k]), math.sin(yaw[k])
        vel[k] = (c * seg["forward"] - s * seg["lateral"], s * seg["forward"] + c * seg["lateral"])
        pos[k + 1] = pos[k] + vel[k] / FPS
        height[k + 1] = seg["height"]
    vel[-1] = vel[-2] if n > 1 else 0.0
    return {"xy": pos, "yaw": yaw, "velocity": vel, "height": height}


def joystick_directive(segments: list[dict], name: str, provenance: dict, upper=None) -> Directive:
    """The root directive of command segments; `upper` (a Motion) adds its upper-body joint rotations."""
    path = integrate(segments)
    n = len(path["yaw"])
    root_pos = np.zeros((n, 3))
    root_pos[:, :2], root_pos[:, 2] = path["xy"], path["height"]
    vel = np.zeros((n, 3))
    vel[:, :2] = path["velocity"]
    channels = {
        "root_pos": (root_pos, np.array([False, False, True])),
        "root_lin_vel": (vel, np.array([True, True, False])),
        "root_heading": (np.stack((np.cos(path["yaw"]), np.sin(path["yaw"])), -1), True),
    }
    if upper is not None:
        from mhc.augment import loop_to_length

        frames = loop_to_length(upper, n).frames if upper.num_frames < n else upper.frames[:n]
        if frames.shape[0] < n:
            raise ValueError(f"upper-body clip {upper.name} has {frames.shape[0]} frames, the directive {n}")
        rot = LAYOUT.view(frames, "joint_rot6d").numpy()
        given = np.zeros((spec.NUM_BODIES, 1), dtype=bool)
        given[[spec.body_index(b) for b in UPPER_BODIES]] = True
        channels["joint_rot6d"] = (rot, given)
        provenance = {**provenance, "upper_body_clip": upper.name}
    return directive_from_channels(channels, FPS, "joystick", name, provenance)
