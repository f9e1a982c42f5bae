"""Playback: a directive file → one episode → the controller's motion, and its video with a ghost of the
directive (only the bodies the directive gives, as spheres over the humanoid) and a time/error overlay.

The initial state is the directive's first frame when it gives the root and joint rotations (full, proprio);
otherwise the upright zero pose on the ground, at the directive's pelvis (or root) position and heading where
it gives them, so sparse directives (keypoints, VR, joystick) start from a plausible standing state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import torch

from mhc.directive import Directive
from mhc.episodes import EpisodeBatch
from mhc.evaluate.metrics import body_errors, selected_bodies
from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.motion import compute_frames, lowest_frame_height
from mhc.render import atomic_video, camera_image, overlay_text, scene
from mhc.rotations import yaw_quat


def initial_state(directive: Directive) -> torch.Tensor:
    """The episode's initial frame (F,) for a directive (see the module docstring)."""
    values, mask = directive.masked_values()[0], directive.mask[0]
    if LAYOUT.view(mask, "root_quat").all() and LAYOUT.view(mask, "joint_rot6d").all():
        return values.clone()
    root = torch.zeros(3)
    if LAYOUT.view(mask, "global_pos")[0].all():
        root[:2] = LAYOUT.view(values, "global_pos")[0, :2]
    elif LAYOUT.view(mask, "root_pos")[:2].all():
        root[:2] = LAYOUT.view(values, "root_pos")[:2]
    yaw = torch.zeros(1)
    if LAYOUT.view(mask, "root_heading").all():
        heading = LAYOUT.view(values, "root_heading")
        yaw = torch.atan2(heading[1], heading[0])[None]
    frames = compute_frames(root[None], yaw_quat(yaw), torch.zeros(1, spec.NUM_DOFS), directive.fps)
    LAYOUT.view(frames, "root_pos")[:, 2] -= lowest_frame_height(frames)
    return frames[0]


def directive_episode(directive: Directive) -> EpisodeBatch:
    """One episode that follows the directive from its first frame."""
    return EpisodeBatch(initial_state(directive)[None], directive.masked_values()[None], directive.mask[None],
                        torch.tensor([-1]), torch.tensor([False]))  # fmt: skip


def render_playback(sim: torch.Tensor, ref: torch.Tensor, mask: torch.Tensor, out: str | Path, fps: float,
                    title: str = "", width: int = 640, height: int = 480, progress=None) -> int:  # fmt: skip
    """MP4 of the simulated humanoid with the directive's selected bodies as green spheres; returns frames."""
    chosen = selected_bodies(mask)
    has_pos = LAYOUT.view(mask, "global_pos").any(-1) | LAYOUT.view(mask, "local_pos").any(-1)
    ghost = ghost_positions(sim, ref, mask)
    _, world = body_errors(sim, ref, mask)  # a directive file holds only what its mask gives
    error_mm = ((world * chosen).sum(-1) / chosen.sum(-1).clamp_min(1)) * 1000
    with scene() as (client, humanoid), atomic_video(out, fps, width, height) as writer:
        spheres = _ghost_spheres(client)
        for t in range(sim.shape[0]):
            _pose(humanoid, sim[t])
            _place_ghost(client, spheres, ghost[t], chosen[t] & has_pos[t])
            image = camera_image(client, LAYOUT.view(sim[t], "root_pos").numpy(), width, height)
            overlay_text(image, f"{title}  {t / fps:5.2f} s  error {error_mm[t]:6.0f} mm")
            writer.write(image)
            if progress is not None:
                progress.update(1)
    return sim.shape[0]


def _pose(humanoid, frame: torch.Tensor) -> None:
    from mhc.kinematics import dof_to_joint_quat

    joint_quat = dof_to_joint_quat(LAYOUT.view(frame, "dof_pos")[None])[0]
    humanoid.set_pose(LAYOUT.view(frame, "root_pos").numpy(), LAYOUT.view(frame, "root_quat").numpy(),
                      joint_quat.numpy())  # fmt: skip


def _ghost_spheres(client: int) -> list[int]:
    shape = p.createVisualShape(p.GEOM_SPHERE, radius=0.05, rgbaColor=[0.1, 0.9, 0.2, 0.8], physicsClientId=client)
    return [p.createMultiBody(0, -1, shape, [0, 0, -10], physicsClientId=client) for _ in range(spec.NUM_BODIES)]


def ghost_positions(sim: torch.Tensor, ref: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(T, J, 3) where to draw the directive's bodies: its global positions where it gives them; else its
    root-relative ones placed on the simulated root (the directive's height and heading where given)."""
    root = LAYOUT.view(sim, "root_pos").clone()
    given_height = LAYOUT.view(mask, "root_pos")[:, 2]
    root[:, 2] = torch.where(given_height, LAYOUT.view(ref, "root_pos")[:, 2], root[:, 2])
    heading = torch.where(LAYOUT.view(mask, "root_heading").all(-1, keepdim=True), LAYOUT.view(ref, "root_heading"),
                          LAYOUT.view(sim, "root_heading"))  # fmt: skip
    c, s = heading[:, None, 0], heading[:, None, 1]
    local = LAYOUT.view(ref, "local_pos")
    placed = torch.stack((c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1], local[..., 2]),
                         -1) + root[:, None]  # fmt: skip
    use_global = LAYOUT.view(mask, "global_pos").any(-1, keepdim=True)
    return torch.where(use_global, LAYOUT.view(ref, "global_pos"), placed)


def _place_ghost(client: int, spheres: list[int], positions: torch.Tensor, show: torch.Tensor) -> None:
    positions = positions.numpy()
    for body, sphere in enumerate(spheres):
        where = positions[body] if bool(show[body]) else np.array([0.0, 0.0, -10.0])  # hidden below the floor
        p.resetBasePositionAndOrientation(sphere, where.tolist(), [0, 0, 0, 1], physicsClientId=client)
