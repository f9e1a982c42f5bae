"""Headless video of a motion: PyBullet's TinyRenderer draws the humanoid, OpenCV writes the MP4."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pybullet as p
import pybullet_data

from mhc.motion import Motion
from mhc.sim.humanoid import BulletHumanoid


class VideoError(RuntimeError):
    """The video could not be written."""


@contextmanager
def scene():
    """A DIRECT client with the ground plane and a fixed-base humanoid; disconnected on exit."""
    client = p.connect(p.DIRECT)
    try:
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        p.loadURDF("plane.urdf", physicsClientId=client)
        yield client, BulletHumanoid(client, fixed_base=True)
    finally:
        p.disconnect(client)


@contextmanager
def atomic_video(out: str | Path, fps: float, width: int, height: int):
    """An OpenCV MP4 writer on a temporary file beside `out`, renamed to `out` only when the block succeeds."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix or ".mp4", dir=out.parent)
    os.close(fd)
    writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    try:
        if not writer.isOpened():
            raise VideoError(f"{out}: OpenCV cannot open an MP4 writer")
        yield writer
        writer.release()
        os.replace(tmp, out)
    finally:
        writer.release()
        Path(tmp).unlink(missing_ok=True)


def render_motion(motion: Motion, out: str | Path, width: int = 480, height: int = 360, progress=None) -> int:
    """Render every frame of `motion` to an MP4 at its fps, camera following the root. Returns frames written."""
    root_pos, root_quat = motion.channel("root_pos").numpy(), motion.channel("root_quat").numpy()
    joint_quat = motion.joint_quat().numpy()
    with scene() as (client, humanoid), atomic_video(out, motion.fps, width, height) as writer:
        for t in range(motion.num_frames):
            humanoid.set_pose(root_pos[t], root_quat[t], joint_quat[t])
            image = camera_image(client, root_pos[t], width, height)
            overlay_text(image, f"{motion.name}  frame {t}  {t / motion.fps:5.2f} s")
            writer.write(image)
            if progress is not None:
                progress.update(1)
    return motion.num_frames


def camera_image(client: int, target: np.ndarray, width: int, height: int) -> np.ndarray:
    look_at = [float(target[0]), float(target[1]), 0.9]
    view = p.computeViewMatrixFromYawPitchRoll(look_at, 3.2, 40.0, -15.0, 0.0, 2, physicsClientId=client)
    proj = p.computeProjectionMatrixFOV(60.0, width / height, 0.05, 50.0, physicsClientId=client)
    _, _, rgba, _, _ = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=client)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
    return np.ascontiguousarray(rgb[:, :, ::-1])


def overlay_text(image: np.ndarray, text: str) -> None:
    cv2.putText(image, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(image, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)


def save_frame_png(motion: Motion, frame: int, out: str | Path, width: int = 480, height: int = 360) -> None:
    """One frame as a PNG (for a quick look without a video player)."""
    with scene() as (client, humanoid):
        root_pos = motion.channel("root_pos")[frame].numpy()
        humanoid.set_pose(root_pos, motion.channel("root_quat")[frame].numpy(), motion.joint_quat()[frame].numpy())
        image = camera_image(client, root_pos, width, height)
    overlay_text(image, f"{motion.name}  frame {frame}")
    if not cv2.imwrite(str(out), image):
        raise VideoError(f"{out}: cannot write PNG")
