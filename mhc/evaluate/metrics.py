"""Motion-tracking metrics over recorded rollouts: MPJPE (root-relative and global), failed frames, clip success.

All inputs are frames in the layout: sim (T, F) the simulated humanoid, ref (T, F) the full reference motion
(the directive's values, including those its mask hides), mask (T, F) or (F,). Under a mask, metrics use only
the selected bodies: a body counts when the mask gives its global or local position or its joint rotation. A
mask that gives no body (the joystick's `root`) is scored on the pelvis alone.

Success rules (a clip is a success when...):
  paper   fewer than 10 % of its frames failed (a failed frame: some selected body > 1 m from the reference);
  floor   the official code's variant: fewer than max(10 %, 10 frames) failed;
  phc     PHC / MaskedMimic: the mean selected-body error never exceeds 0.5 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mhc.humanoid import spec
from mhc.layout import LAYOUT

FAILED_FRAME_M = 1.0
PHC_MEAN_M = 0.5
RULES = ("paper", "floor", "phc")


def selected_bodies(mask: torch.Tensor) -> torch.Tensor:
    """(..., J) bool: the bodies a mask (..., F) gives; the pelvis alone when it gives none."""
    given = torch.zeros(*mask.shape[:-1], spec.NUM_BODIES, dtype=torch.bool)
    for name in ("global_pos", "local_pos", "joint_rot6d"):
        given |= LAYOUT.view(mask, name).any(-1)
    none = ~given.any(-1, keepdim=True)
    pelvis = torch.zeros_like(given)
    pelvis[..., 0] = True
    return torch.where(none, pelvis, given)


@dataclass
class ClipMetrics:
    """One clip's numbers (mm for errors)."""

    mpjpe_mm: float
    global_mpjpe_mm: float
    failed_fraction: float
    frames: int
    success: dict

    def as_dict(self) -> dict:
        return {"mpjpe_mm": self.mpjpe_mm, "global_mpjpe_mm": self.global_mpjpe_mm,
                "failed_fraction": self.failed_fraction, "frames": self.frames, "success": self.success}  # fmt: skip


def body_errors(sim: torch.Tensor, ref: torch.Tensor, given: torch.Tensor | None = None):
    """Per-frame, per-body errors (T, J) in metres: root-relative and global.

    `ref` is the full reference (evaluation) unless `given` (its mask) says which values it holds (playback of a
    converted directive): then a body whose global position is not given is scored on its local position, and
    root-relative errors are taken about the pelvis."""
    g_sim, g_ref = LAYOUT.view(sim, "global_pos"), LAYOUT.view(ref, "global_pos")
    if given is None:
        r_sim, r_ref = LAYOUT.view(sim, "root_pos")[..., None, :], LAYOUT.view(ref, "root_pos")[..., None, :]
        return ((g_sim - r_sim) - (g_ref - r_ref)).norm(dim=-1), (g_sim - g_ref).norm(dim=-1)
    world = (g_sim - g_ref).norm(dim=-1)
    relative = ((g_sim - g_sim[..., :1, :]) - (g_ref - g_ref[..., :1, :])).norm(dim=-1)
    local = (LAYOUT.view(sim, "local_pos") - LAYOUT.view(ref, "local_pos")).norm(dim=-1)
    has_global, has_local = LAYOUT.view(given, "global_pos").any(-1), LAYOUT.view(given, "local_pos").any(-1)
    root_relative = torch.where(has_local, local, relative)
    return root_relative, torch.where(has_global, world, root_relative)


def clip_metrics(sim: torch.Tensor, ref: torch.Tensor, mask: torch.Tensor, skip: list[slice] = (),
                 complete_reference: bool = True) -> ClipMetrics:  # fmt: skip
    """Metrics of one clip; `skip` leaves out spans of frames (catch-up's transition windows);
    complete_reference=False when ref holds only what the mask gives (see body_errors)."""
    mask = mask.expand(sim.shape[0], -1) if mask.ndim == 1 else mask
    local, world = body_errors(sim.float(), ref.float(), None if complete_reference else mask)
    bodies = selected_bodies(mask).float()
    keep = torch.ones(sim.shape[0], dtype=torch.bool)
    for span in skip:
        keep[span] = False
    count = bodies.sum(-1)
    mean_local = (local * bodies).sum(-1) / count
    mean_world = (world * bodies).sum(-1) / count
    worst = torch.where(bodies > 0, world, torch.zeros_like(world)).amax(-1)
    failed = (worst > FAILED_FRAME_M)[keep]
    frames = int(keep.sum())
    failed_count = int(failed.sum())
    success = {
        "paper": failed_count < 0.1 * frames,
        "floor": failed_count < max(0.1 * frames, 10),
        "phc": bool((mean_world[keep] <= PHC_MEAN_M).all()),
    }
    return ClipMetrics(float(mean_local[keep].mean()) * 1000, float(mean_world[keep].mean()) * 1000,
                       failed_count / max(frames, 1), frames, success)  # fmt: skip


def summarise(clips: list[ClipMetrics], rule: str = "paper") -> dict:
    """Means over clips and the success rate under each rule (the report's headline uses `rule`)."""
    if not clips:
        return {"clips": 0}
    mean = lambda key: sum(getattr(c, key) for c in clips) / len(clips)
    rates = {r: sum(c.success[r] for c in clips) / len(clips) for r in RULES}
    return {"clips": len(clips), "mpjpe_mm": mean("mpjpe_mm"), "global_mpjpe_mm": mean("global_mpjpe_mm"),
            "success": rates[rule], "success_rule": rule, "success_by_rule": rates}  # fmt: skip
