"""PyBullet's stable PD for all humanoids of a world in one compiled call, sent as TORQUE_CONTROL.

The law (PyBullet's STABLE_PD_CONTROL; a substep within 1.2e-12 of PyBullet's from the same state, checked by
tests/sim/test_stable_pd.py and benchmarks/bench_stable_pd.py), per humanoid,
with q the generalised positions, v the velocities, M and C from mhc.sim.dynamics:

    q_pred = q advanced by dt v (a ball joint's quaternion by its child-frame angular velocity, first order, then
             normalised)
    e      = target - q_pred (a ball joint's: the rotation vector of d = q_pred^-1 q_target, taken as PyBullet
             takes it, with d not normalised: angle 2 acos(d_w), axis d_xyz / sqrt(1 - d_w^2), d negated when
             d_w < 0; float32 targets are ~1e-7 off unit length, and the atan2 form was then up to 6e-8 rad/s off)
    a      = (M + dt diag(kd))^-1 (kp e - kd v - C)
    tau    = clip(kp e - kd (v + dt a), -effort, effort)     (the base's kp = kd = 0)

PyBullet solves this inside each humanoid's setJointMotorControlMultiDofArray call, ~40-48 us a humanoid; here the
whole batch is one numba loop (the solve included), and the torques go out as one TORQUE_CONTROL command a humanoid.
It needs the state before every substep: BulletWorld keeps the last read and re-reads what changed. Through
PyBullet's C API (mhc.sim.bullet_api) a control step's substeps, reads, torques, sends and steps, are one compiled
call (`substeps_of_arrays`; mhc.sim.world fuses the state read after it into the same call); else the world
makes PyBullet's Python calls around `BatchedStablePD.torques`.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from mhc.jit import compiled_after, compiled_inline
from mhc.sim import bullet_api, dynamics
from mhc.sim.bullet_api import read_states, send_torques, step
from mhc.sim.dynamics import BALL, HINGE, BodyTree, Workspace, dynamics_into, fitted_inertia


@compiled_inline
def _ball_error(positions, c, velocity, k, targets, dt, out):
    """The rotation vector from the ball joint's predicted rotation to its target, into out[k:k+3] (PyBullet's
    form: see the module docstring)."""
    x, y, z, w = positions[c], positions[c + 1], positions[c + 2], positions[c + 3]
    ox, oy, oz = velocity[k], velocity[k + 1], velocity[k + 2]
    h = 0.5 * dt
    px, py = x + h * (w * ox + y * oz - z * oy), y + h * (w * oy - x * oz + z * ox)
    pz, pw = z + h * (w * oz + x * oy - y * ox), w - h * (x * ox + y * oy + z * oz)
    norm = np.sqrt(px * px + py * py + pz * pz + pw * pw)
    px, py, pz, pw = -px / norm, -py / norm, -pz / norm, pw / norm  # the predicted rotation's inverse
    tx, ty, tz, tw = targets[c], targets[c + 1], targets[c + 2], targets[c + 3]
    dx = pw * tx + px * tw + py * tz - pz * ty
    dy = pw * ty - px * tz + py * tw + pz * tx
    dz = pw * tz + px * ty - py * tx + pz * tw
    dw = pw * tw - px * tx - py * ty - pz * tz
    if dw < 0.0:  # the shorter way round
        dx, dy, dz, dw = -dx, -dy, -dz, -dw
    dw = min(dw, 1.0)
    sin_squared = 1.0 - dw * dw
    scale = 2.0 if sin_squared < 1e-20 else 2.0 * np.arccos(dw) / np.sqrt(sin_squared)
    out[k], out[k + 1], out[k + 2] = dx * scale, dy * scale, dz * scale


@compiled_inline
def _tree_solve(a, before, b):
    """Solve a x = b in place for a symmetric positive definite a whose nonzeros lie between each row and its
    predecessors `before` (the tree's branches): a = L^T L factored without fill-in, leaves first (Featherstone's
    LTL), a overwritten by L, b by x. ~2.5x fewer operations than a dense Cholesky of the 34 x 34 system."""
    n = a.shape[0]
    for k in range(n - 1, -1, -1):
        a[k, k] = np.sqrt(a[k, k])
        i = before[k]
        while i >= 0:
            a[k, i] /= a[k, k]
            i = before[i]
        i = before[k]
        while i >= 0:
            j = i
            while j >= 0:
                a[i, j] -= a[k, i] * a[k, j]
                j = before[j]
            i = before[i]
    for i in range(n - 1, -1, -1):  # L^T y = b
        b[i] /= a[i, i]
        j = before[i]
        while j >= 0:
            b[j] -= a[i, j] * b[i]
            j = before[j]
    for i in range(n):  # L x = y
        j = before[i]
        while j >= 0:
            b[i] -= a[i, j] * b[j]
            j = before[j]
        b[i] /= a[i, i]


@compiled_after(dynamics)
def _stable_pd_many(parent, kind, pos_col, vel_col, joint_pos, joint_rot, axis, com_pos, com_rot, mass, owner, before,
                    inertia, kp, kd, effort, dt, base, positions, dof_vel, targets, torques,
                    com_r, com_p, jpos, link_r, s, h, rot, mass_c, vel, acc, force, tmp, f6):  # fmt: skip
    """Stable PD torques (N, 28) of N humanoids toward flat targets (N, W) (the raw positions' layout)."""
    d = owner.shape[0]
    velocity, error, rhs = np.empty(d), np.zeros(d), np.empty(d)
    system, bias = np.zeros((d, d)), np.empty(d)  # M and its factor touch only the nonzeros: the rest stays 0
    for n in range(base.shape[0]):
        velocity[:6] = base[n, 7:13]
        velocity[6:] = dof_vel[n]
        dynamics_into(parent, kind, pos_col, vel_col, joint_pos, joint_rot, axis, com_pos, com_rot, mass, owner,
                      before, inertia[0], base[n], positions[n], velocity, system, bias,
                      com_r, com_p, jpos, link_r, s, h, rot, mass_c, vel, acc, force, tmp, f6)  # fmt: skip
        for link in range(parent.shape[0]):
            c, k = pos_col[link], vel_col[link]
            if kind[link] == BALL:
                _ball_error(positions[n], c, velocity, k, targets[n], dt, error)
            elif kind[link] == HINGE:
                error[k] = targets[n, c] - (positions[n, c] + dt * velocity[k])
        for k in range(d):
            system[k, k] += dt * kd[k]
            rhs[k] = kp[k] * error[k] - kd[k] * velocity[k] - bias[k]
        _tree_solve(system, before, rhs)  # rhs: the accelerations
        finite = True
        for k in range(6, d):
            tau = kp[k] * error[k] - kd[k] * (velocity[k] + dt * rhs[k])
            torques[n, k - 6] = min(max(tau, -effort[k]), effort[k])
            finite = finite and np.isfinite(tau)
        if not finite:  # a blown-up humanoid (the env resets it after the step) gets no torque, not NaN
            torques[n, :] = 0.0


@compiled_after(dynamics, bullet_api)
def substeps_of_arrays(fns, handle, bodies, q_cols, u_cols, outs, torque_mode, substeps, fresh, rows, tree, inertia,
                       kp, kd, effort, dt, base, positions, dof_vel, targets, torques, torque_l1, workspace):  # fmt: skip
    """`substeps` physics steps of every humanoid through PyBullet's C API (mhc.sim.bullet_api), each after stable
    PD toward targets (N, W) computed and sent: the state read before it where it is stale (fresh (N,): which rows
    of the raw state base, positions, dof_vel still hold PyBullet's; all are stale after a step). torque_l1 (N,):
    each humanoid's |tau|_1, the mean over the substeps. rows: int64 scratch (N,). Returns 0, or 1 + the row of
    a humanoid PyBullet gave no state of."""
    n = bodies.shape[0]
    torque_l1[:] = 0.0
    for _ in range(substeps):
        count = 0
        for i in range(n):
            if not fresh[i]:
                rows[count] = i
                count += 1
        if count:
            failed = read_states(fns, handle, bodies, rows[:count], q_cols, u_cols, base, positions, dof_vel, outs)
            if failed:
                return 1 + rows[failed - 1]
        _stable_pd_many(*tree, inertia, kp, kd, effort, dt, base, positions, dof_vel, targets, torques, *workspace)
        send_torques(fns, handle, bodies, u_cols, torque_mode, torques)
        for i in range(n):
            for k in range(torques.shape[1]):
                torque_l1[i] += abs(torques[i, k])
        step(fns, handle)
        fresh[:] = False
    torque_l1 /= substeps
    return 0


class BatchedStablePD:
    """Stable PD torques for every humanoid of a world from its raw state, as PyBullet's STABLE_PD_CONTROL would
    apply them. kp, kd, effort: per actuated DoF (28,)."""

    def __init__(self, client: int, body: int, kp: np.ndarray, kd: np.ndarray, effort: np.ndarray, dt: float):
        self.tree = BodyTree.of(client, body)
        self.inertia = fitted_inertia(client, body, self.tree)
        pad = lambda x: np.concatenate([np.zeros(6), np.asarray(x, dtype=np.float64)])
        self.kp, self.kd, self.effort, self.dt = pad(kp), pad(kd), pad(effort), float(dt)
        self.workspace = Workspace(self.tree)

    def torques(self, base: np.ndarray, positions: np.ndarray, dof_vel: np.ndarray, targets: np.ndarray,
                out: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """Torques (N, 28) at raw states (N, 13), (N, W), (N, 28) toward flat targets (N, W)."""
        out = np.empty((base.shape[0], self.tree.num_velocities - 6)) if out is None else out
        _stable_pd_many(*self.tree.arrays(), self.inertia, self.kp, self.kd, self.effort,
                        self.dt, base, positions, dof_vel, np.ascontiguousarray(targets, dtype=np.float64), out,
                        *self.workspace.arrays)  # fmt: skip
        return out

    def substep_arguments(self, calls, bodies: np.ndarray, q_cols: np.ndarray, u_cols: np.ndarray, scratch: tuple,
                          raw: tuple, fresh: np.ndarray, torques: np.ndarray, torque_l1: np.ndarray,
                          substeps: int) -> tuple[tuple, tuple]:  # fmt: skip
        """substeps_of_arrays' arguments before the targets and after them, for `substeps` below (see there) and for
        a compiled caller that runs it with more around it (BulletWorld.step_and_read): a world's arrays, so made
        once."""
        outs, rows = scratch
        before = (calls.functions, calls.handle, bodies, q_cols, u_cols, outs, p.TORQUE_CONTROL, substeps, fresh, rows,
                  self.tree.arrays(), self.inertia, self.kp, self.kd, self.effort, self.dt, *raw)  # fmt: skip
        return before, (torques, torque_l1, self.workspace.arrays)

    def substeps(self, calls, bodies: np.ndarray, q_cols: np.ndarray, u_cols: np.ndarray, scratch: tuple, raw: tuple,
                 fresh: np.ndarray, targets: np.ndarray, torques: np.ndarray, torque_l1: np.ndarray,
                 substeps: int) -> int:  # fmt: skip
        """`substeps` physics steps through the C API `calls` (mhc.sim.bullet_api.BulletCalls) of a world's humanoids
        (bodies; q_cols and u_cols: their joints' places in PyBullet's q and u; scratch: the world's int64 arrays for
        the C calls' out-parameters (8,) and the stale rows (N,)), each after the torques toward flat targets (N, W)
        sent, in one compiled call (`substeps_of_arrays`): raw (base, positions, dof_vel) read again where not
        fresh, torques (N, 28) and torque_l1 (N,) written. Returns `substeps_of_arrays`' code."""
        before, after = self.substep_arguments(calls, bodies, q_cols, u_cols, scratch, raw, fresh, torques, torque_l1,
                                               substeps)  # fmt: skip
        return substeps_of_arrays(*before, np.ascontiguousarray(targets, dtype=np.float64), *after)
