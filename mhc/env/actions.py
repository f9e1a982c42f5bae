"""Actions → PD set points: a (N, 28) in [-1, 1] scaled to each DoF's range.

Two centrings: "mid" is AMP's (mid + a · half-range: a = 0 is the middle of every range, a crouch with the
knees bent 1.4 rad); "zero" (the default) puts a = 0 at the zero pose, upright with the arms down, and scales
by the larger side of the range, clipped to the range (every DoF still reaches its whole range). Measured on
the walk clip (16 envs, 300 steps, zero actions): episodes last 10.9 control steps on average under "mid"
and 24.7 under "zero", so the learner starts from a humanoid that stays up more than twice as long.

A ball joint's three values are a rotation vector (the layout's dof_pos convention), so its set point is the
quaternion exp(v); a hinge's value is its angle.
"""

from __future__ import annotations

import numpy as np
import torch

from mhc.humanoid import spec
from mhc.jit import BALL, HINGE, compiled
from mhc.kinematics import dof_slots, dof_to_joint_quat, joint_quat_to_dof
from mhc.rotations import quat_conjugate, quat_mul
from mhc.sim.world import pd_target_sources


def checked_actions(action, num_envs: int) -> torch.Tensor:
    """Actions (num_envs, 28) as a detached float32 tensor. Any other shape is a ValueError (a single (28,) row
    would broadcast to every env), and so are non-finite values, naming the envs: a NaN action reaches PyBullet's
    targets and, through the energy cost, the rewards of that step and the next."""
    action = _action_tensor(action, num_envs)
    if not np.isfinite(action.numpy()).all():  # numpy's check: ~2 us against torch's ~8
        raise non_finite_error(action.numpy())
    return action


def action_array(action, num_envs: int) -> np.ndarray:
    """checked_actions for the compiled env, as a C-contiguous float32 array, with the finiteness left to its
    action loop (ActionMap.to_pd_targets_compiled checks it, with the same error). A contiguous float32 CPU tensor
    (a policy's output) is viewed, not converted: after the physics has evicted torch's code from the caches each
    torch call of the conversion cost ~5 us at N = 1."""
    if isinstance(action, np.ndarray):  # a sharded env's shard: its rows of the shared actions, used as they are
        if action.dtype == np.float32 and action.flags.c_contiguous and action.shape == (num_envs, spec.NUM_DOFS):
            return action
    else:
        usable = (isinstance(action, torch.Tensor) and action.dtype == torch.float32 and action.device.type == "cpu"
                  and not action.requires_grad and action.is_contiguous())  # fmt: skip
        if usable and action.shape == (num_envs, spec.NUM_DOFS):
            return action.numpy()
    return _action_tensor(action, num_envs).contiguous().numpy()


def checked_action_array(action, num_envs: int) -> np.ndarray:
    """action_array with the finiteness checked too (numpy's check, as checked_actions' is), for a caller that hands
    the actions on: the sharded env, whose workers' errors would name only their own rows."""
    array = action_array(action, num_envs)
    if not np.isfinite(array).all():
        raise non_finite_error(array)
    return array


def _action_tensor(action, num_envs: int) -> torch.Tensor:
    action = torch.as_tensor(action).detach().float().cpu()  # the env and its kernels run on the CPU
    if action.shape != (num_envs, spec.NUM_DOFS):
        raise ValueError(f"actions must be ({num_envs}, {spec.NUM_DOFS}), a row per env, got {tuple(action.shape)}")
    return action


def non_finite_error(action: np.ndarray) -> ValueError:
    bad = np.flatnonzero(~np.isfinite(action).all(1)).tolist()
    return ValueError(f"actions of {env_list(bad)} are not finite (NaN or inf)")


def env_list(ids: list[int], shown: int = 8) -> str:
    """'env 3', or 'envs 0, 1, 2 and 5 more': env indices for an error message."""
    more = f" and {len(ids) - shown} more" if len(ids) > shown else ""
    return f"env{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids[:shown]))}{more}"


def dof_ranges() -> tuple[torch.Tensor, torch.Tensor]:
    """(lower, upper) (28,) of every DoF in DoF order, radians."""
    lower = [v for j in spec.actuated_joints() for v in j.lower]
    upper = [v for j in spec.actuated_joints() for v in j.upper]
    return torch.tensor(lower), torch.tensor(upper)


class ActionMap:
    """Scales normalised actions to DoF set points and quaternion targets."""

    def __init__(self, centre: str = "zero"):
        if centre not in ("zero", "mid"):
            raise ValueError(f"action centre must be 'zero' or 'mid', got {centre!r}")
        self.lower, self.upper = dof_ranges()
        self.sources = torch.tensor(pd_target_sources())
        if centre == "mid":
            self.mid, self.half = (self.upper + self.lower) / 2.0, (self.upper - self.lower) / 2.0
        else:
            self.mid, self.half = torch.zeros_like(self.lower), torch.maximum(self.upper, -self.lower)
        kind, first, column = (np.zeros(spec.NUM_BODIES, np.int64) for _ in range(3))
        width = 0
        for body, joint_kind, start in dof_slots():  # pd_target_sources' order
            kind[body], first[body], column[body] = (BALL if joint_kind == "ball" else HINGE), start, width
            width += 4 if joint_kind == "ball" else 1
        self.loop_tables = (*(x.numpy() for x in (self.mid, self.half, self.lower, self.upper)), kind, first, column)
        self._width = width

    def to_dof(self, action: torch.Tensor) -> torch.Tensor:
        """DoF set points (N, 28) from actions (N, 28); actions outside [-1, 1] are clipped, and so are set points
        outside the DoF's range."""
        dof = self.mid + action.clamp(-1.0, 1.0) * self.half
        return torch.maximum(torch.minimum(dof, self.upper), self.lower)

    def from_dof(self, dof_pos: torch.Tensor) -> torch.Tensor:
        """An action (N, 28) whose set points are dof_pos (clipped to the ranges)."""
        return ((dof_pos - self.mid) / self.half).clamp(-1.0, 1.0)

    def to_pd_targets(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Local joint rotation targets (N, J, 4) xyzw (fixed joints: identity), and the same set points as flat
        PD targets (N, W) in mhc.sim.world.pd_target_sources's layout (ball joints' quaternions, hinges' DoF
        values)."""
        dof = self.to_dof(action)
        joint_quat = dof_to_joint_quat(dof)
        return joint_quat, torch.cat((joint_quat.flatten(-2), dof), dim=-1).index_select(-1, self.sources)

    def to_pd_targets_compiled(self, action: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
        """The actions (N, 28) float32 (action_array's) clipped to [-1, 1], and to_pd_targets of them, in one numba
        loop (the compiled env's: ~10 us at N = 64 against ~0.1 ms compiled by torch and ~0.3 inside a step), the
        flat targets as float64 numpy for the physics pool; the same float32 values. A non-finite action is
        checked_actions' ValueError, before anything is computed."""
        n = action.shape[0]
        clipped, joint_quat = np.empty((n, spec.NUM_DOFS), np.float32), np.empty((n, spec.NUM_BODIES, 4), np.float32)
        flat = np.empty((n, self._width))
        if pd_targets_loop(action, *self.loop_tables, clipped, joint_quat, flat) >= 0:
            raise non_finite_error(action)
        return torch.from_numpy(clipped), torch.from_numpy(joint_quat), flat


@compiled
def pd_targets_loop(action, mid, half, lower, upper, kind, first, column, clipped, joint_quat, flat):
    """ActionMap.to_pd_targets of actions (N, D) into joint_quat (N, J, 4) and flat (N, W), in float32 as torch,
    the actions clipped to [-1, 1] into clipped (N, D): kind BALL a ball joint (its quaternion exp(v) at
    flat[column:column + 4]), HINGE a hinge (its angle at flat[column]), FIXED no joint (the identity). Returns
    the first env with a non-finite action (nothing written), or -1."""
    f32 = np.float32
    for i in range(action.shape[0]):
        for d in range(action.shape[1]):
            if not np.isfinite(action[i, d]):
                return i
    dof = np.empty(action.shape[1], dtype=np.float32)
    for i in range(action.shape[0]):
        for d in range(action.shape[1]):
            a = min(max(action[i, d], f32(-1.0)), f32(1.0))
            clipped[i, d] = a
            dof[d] = min(max(mid[d] + a * half[d], lower[d]), upper[d])
        for j in range(kind.shape[0]):
            x, y, z, w = f32(0.0), f32(0.0), f32(0.0), f32(1.0)
            if kind[j] == BALL:
                v0, v1, v2 = dof[first[j]], dof[first[j] + 1], dof[first[j] + 2]
                angle = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                scale = f32(0.5) - angle * angle / f32(48.0) if angle < 1e-4 else np.sin(angle / f32(2.0)) / angle
                x, y, z, w = v0 * scale, v1 * scale, v2 * scale, np.cos(angle / f32(2.0))
            elif kind[j] == HINGE:
                half_angle = dof[first[j]] / f32(2.0)
                y, w = np.sin(half_angle), np.cos(half_angle)
                flat[i, column[j]] = dof[first[j]]
            joint_quat[i, j, 0], joint_quat[i, j, 1], joint_quat[i, j, 2], joint_quat[i, j, 3] = x, y, z, w
            if kind[j] == BALL:
                for k in range(4):
                    flat[i, column[j] + k] = joint_quat[i, j, k]
    return -1


def _per_dof(attribute: str) -> torch.Tensor:
    return torch.tensor([getattr(j, attribute) for j in spec.actuated_joints() for _ in range(j.num_dofs)])


class TorqueEstimate:
    """|τ|_1 (N,) of the PD law τ = clip(kp e - kd q̇, ±effort) (ball joints: e = log(q⁻¹ q_target), child frame).

    PyBullet reports zero applied torque under its own stable PD and under the servo, so there the energy cost
    uses this explicit-PD estimate of the state after the step; under the batched stable PD (the default) it uses
    the torques applied (mhc.sim.world.BulletWorld.torque_l1)."""

    def __init__(self, gain_scale: float = 1.0):
        self.kp, self.kd = _per_dof("kp") * gain_scale, _per_dof("kd") * gain_scale
        self.effort = _per_dof("effort")

    def __call__(self, target_quat: torch.Tensor, joint_quat: torch.Tensor, dof_vel: torch.Tensor) -> torch.Tensor:
        error = joint_quat_to_dof(quat_mul(quat_conjugate(joint_quat), target_quat))
        torque = (self.kp * error - self.kd * dof_vel).clamp(-self.effort, self.effort)
        return torque.abs().sum(-1)
