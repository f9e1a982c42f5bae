"""The paper's rewards as pure batched kernels over frames in the layout (N envs, F values).

Tracking is a priority cascade, each term gated on the one before being above 0.9:
  r_h = exp(-8 m_h |Δ root height|)
  r_o = [r_h > 0.9] exp(-m_o |Δ orientation|)
  r_v = [r_o > 0.9] exp(-m_v |Δ root velocity|)
  r_l = [r_v > 0.9] Σ_j exp(-40 m_j |Δ_j|) / Σ_j m_j
and r_tr is their mean. An m is 0 when the mask selects nothing the term compares (the term is then 1 and does not
gate). What each term compares, from the directive's selected values:
  height       root_pos z.
  orientation  the angle between root rotations when root_quat is selected; else the heading angle difference
               when root_heading is selected (the joystick).
  velocity     the norm of the selected components of root_lin_vel (all three, or x, y for the joystick).
  joints       per body, the first selected of: global_pos (distance, m), local_pos (distance, m), joint_rot6d
               (rotation angle, rad). So `keypoints` compares world positions, `full` and `proprio_fk` local
               positions, `proprio` joint rotations.
Energy: c = 0.01 |a_t - a_{t-1}|_1 + 0.0002 |τ|_1.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mhc.humanoid import spec
from mhc.layout import LAYOUT
from mhc.rotations import quat_conjugate, quat_mul, rot6d_to_matrix

GATE = 0.9


@dataclass
class TrackingTerms:
    """Per-env reward terms (N,) and their mean, r_tr."""

    height: torch.Tensor
    orientation: torch.Tensor
    velocity: torch.Tensor
    joints: torch.Tensor

    @property
    def total(self) -> torch.Tensor:
        """r_tr: the mean of the four gated terms."""
        return (self.height + self.orientation + self.velocity + self.joints) / 4.0


def _angle_between_quats(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    w = quat_mul(a, quat_conjugate(b))[..., 3].abs().clamp(max=1.0)
    return 2.0 * torch.acos(w)


def _angle_between_rot6d(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    # trace(Ra^T Rb) is the elementwise sum of Ra * Rb: no batched 3x3 matmul, which the compiled kernel ran as a
    # library call (per body at N = 64: 0.15 ms against 0.20 compiled, 0.23 against 0.28 eager)
    cos = (((rot6d_to_matrix(a) * rot6d_to_matrix(b)).sum((-2, -1)) - 1.0) / 2.0).clamp(-1.0, 1.0)
    return torch.acos(cos)


def compute_tracking_reward(sim: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> TrackingTerms:
    """Tracking terms of simulated frames (N, F) against directive frames (N, F) under masks (N, F) bool.

    Masked directive values are never read (they are replaced by the simulated values first).
    """
    target = torch.where(mask, target, sim)  # a masked entry contributes zero error and cannot be NaN
    view = lambda x, name: LAYOUT.view(x, name)
    m_h = view(mask, "root_pos")[:, 2].float()
    r_h = torch.exp(-8.0 * m_h * (view(sim, "root_pos")[:, 2] - view(target, "root_pos")[:, 2]).abs())

    quat_sel, head_sel = view(mask, "root_quat").any(-1), view(mask, "root_heading").any(-1)
    quat_err = _angle_between_quats(view(sim, "root_quat"), view(target, "root_quat"))
    h_sim, h_tgt = view(sim, "root_heading"), view(target, "root_heading")
    head_err = torch.atan2(h_sim[:, 0] * h_tgt[:, 1] - h_sim[:, 1] * h_tgt[:, 0], (h_sim * h_tgt).sum(-1)).abs()
    d_o = torch.where(quat_sel, quat_err, torch.where(head_sel, head_err, torch.zeros_like(quat_err)))
    r_o = (r_h > GATE).float() * torch.exp(-(quat_sel | head_sel).float() * d_o)

    vel_mask = view(mask, "root_lin_vel")
    d_v = ((view(sim, "root_lin_vel") - view(target, "root_lin_vel")) * vel_mask).norm(dim=-1)
    r_v = (r_o > GATE).float() * torch.exp(-vel_mask.any(-1).float() * d_v)

    r_l = (r_v > GATE).float() * _joint_term(sim, target, mask)
    return TrackingTerms(r_h, r_o, r_v, r_l)


def _joint_term(sim: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Σ_j exp(-40 m_j Δ_j) / Σ_j m_j, Δ_j from the first selected of global_pos, local_pos, joint_rot6d."""
    view = lambda x, name: LAYOUT.view(x, name)
    chosen = torch.zeros(sim.shape[0], spec.NUM_BODIES, dtype=torch.bool)
    delta = torch.zeros(sim.shape[0], spec.NUM_BODIES)
    for name in ("global_pos", "local_pos", "joint_rot6d"):
        selected = view(mask, name).any(-1) & ~chosen
        if name == "joint_rot6d":
            err = _angle_between_rot6d(view(sim, name), view(target, name))
        else:
            err = (view(sim, name) - view(target, name)).norm(dim=-1)
        delta = torch.where(selected, err, delta)
        chosen |= selected
    weight = chosen.float()
    count = weight.sum(-1)
    summed = (torch.exp(-40.0 * weight * delta) * weight).sum(-1)
    return torch.where(count > 0, summed / count.clamp_min(1.0), torch.ones_like(count))


def compute_energy_cost(action: torch.Tensor, previous_action: torch.Tensor, torque_l1: torch.Tensor) -> torch.Tensor:
    """c (N,) = 0.01 |a_t - a_{t-1}|_1 + 0.0002 |τ|_1, from actions (N, D) and |τ|_1 (N,)."""
    return 0.01 * (action - previous_action).abs().sum(-1) + 0.0002 * torque_l1


def compute_reward(tracking: torch.Tensor, style: torch.Tensor, energy: torch.Tensor,
                   tracking_weight: float = 0.5, style_weight: float = 0.5) -> torch.Tensor:  # fmt: skip
    """r = 0.5 r_tr + 0.5 r_st - c from r_tr, r_st and c (N,) (the style term comes from the discriminators of
    the training stage)."""
    return tracking_weight * tracking + style_weight * style - energy
