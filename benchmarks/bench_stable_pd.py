"""PyBullet's stable PD, reproduced from its parts: the formula a batched replacement has to compute, and what each
part costs here.

Stable PD is half the env's physics time (benchmarks/bench_env_parts.py): PyBullet solves each humanoid's dynamics
inside every setJointMotorControlMultiDofArray(STABLE_PD_CONTROL) call. This script computes the same torques
from PyBullet's own mass matrix and bias forces (calculateMassMatrix and calculateInverseDynamics with flags=1,
the layout with a 4-value block per ball joint), sends them as TORQUE_CONTROL for one substep, and compares the
resulting joint state with PyBullet's stable PD from the same saved state, along the walk clip. The formula, per
humanoid, with q the generalised positions and v the velocities:

    q_pred = q advanced by dt v (a ball joint's quaternion by its child-frame angular velocity, first order, then
             normalised)
    e      = target - q_pred (a ball joint's: the rotation vector of q_pred^-1 q_target)
    a      = (M + dt diag(kd))^-1 (kp e - kd v - C)
    tau    = clip(kp e - kd (v + dt a), -effort, effort)     (the root's kp = kd = 0)

The position error is taken at the predicted pose: at the current one (as pybullet_utils' Python stable PD does)
joint velocities came out up to 0.76 rad/s off PyBullet's after one substep; with the ball joints advanced by a
parent-frame angular velocity, up to 0.17.
usage: python benchmarks/bench_stable_pd.py   (~10 s)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p

from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.sim.world import BulletWorld, state_from_frames


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a b for xyzw quaternions."""
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by + ay * bw + az * bx - ax * bz,
                     aw * bz + az * bw + ax * by - ay * bx, aw * bw - ax * bx - ay * by - az * bz])  # fmt: skip


def _rotation_vector(q: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle, the shorter way round) of a unit xyzw quaternion."""
    q = q if q[3] >= 0 else -q
    s = np.linalg.norm(q[:3])
    return q[:3] / s * 2.0 * np.arctan2(s, q[3]) if s > 1e-12 else 2.0 * q[:3]


class StablePDParts:
    """Stable PD torques for one humanoid of a BulletWorld, from PyBullet's mass matrix and bias forces."""

    def __init__(self, world: BulletWorld, index: int = 0):
        self.world, self.body, self.client = world, world.humanoids[index].id, world.client
        self.dt = 1.0 / world.config.physics_hz

    def generalised_state(self) -> tuple[list, list, list]:
        """q and v in the flags=1 layout (base position, quaternion; a ball joint's quaternion, its angular velocity
        and a 0), and the joint states."""
        c, body = self.client, self.body
        position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=c)
        linear, angular = p.getBaseVelocity(body, physicsClientId=c)
        joints = p.getJointStatesMultiDof(body, self.world.joints, physicsClientId=c)
        q, v = [*position, *orientation], [*linear, *angular, 0.0]
        for joint_position, joint_velocity, *_ in joints:
            q += joint_position
            v += [*joint_velocity, 0.0] if len(joint_position) == 4 else joint_velocity
        return q, v, joints

    def errors(self, joints, targets: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position errors at the predicted pose, kp, kd and effort per generalised velocity (root: zeros)."""
        error, kp, kd, effort = [0.0] * 7, [0.0] * 7, [0.0] * 7, [0.0] * 7
        world = self.world
        for (joint_position, joint_velocity, *_), target, gain_p, gain_d, force in zip(
            joints, targets, world.kp, world.kd, world.max_force, strict=True
        ):
            if len(joint_position) == 4:
                quat = np.asarray(joint_position)
                quat = quat + 0.5 * self.dt * _quat_mul(quat, np.array([*joint_velocity, 0.0]))
                quat /= np.linalg.norm(quat)
                error += [*_rotation_vector(_quat_mul(quat * [-1, -1, -1, 1], np.asarray(target))), 0.0]
                kp, kd, effort = kp + [gain_p] * 3 + [0.0], kd + [gain_d] * 3 + [0.0], effort + [force[0]] * 3 + [0.0]
            else:
                error.append(target[0] - (joint_position[0] + self.dt * joint_velocity[0]))
                kp, kd, effort = kp + [gain_p], kd + [gain_d], effort + [force[0]]
        return np.array(error), np.array(kp), np.array(kd), np.array(effort)

    def torques(self, targets: list, timings: dict | None = None) -> list[list[float]]:
        """Per-joint torques (PyBullet's TORQUE_CONTROL lists) toward per-joint targets (as world.cut_targets)."""
        timings = {} if timings is None else timings
        start = time.perf_counter()
        q, v, joints = self.generalised_state()
        error, kp, kd, effort = self.errors(joints, targets)
        lap = time.perf_counter()
        mass = np.array(p.calculateMassMatrix(self.body, q, flags=1, physicsClientId=self.client))
        timings["mass matrix"] = timings.get("mass matrix", 0.0) + time.perf_counter() - lap
        lap = time.perf_counter()
        bias = np.array(p.calculateInverseDynamics(self.body, q, v, [0.0] * len(v), flags=1,
                                                   physicsClientId=self.client))  # fmt: skip
        timings["bias forces"] = timings.get("bias forces", 0.0) + time.perf_counter() - lap
        velocity = np.array(v)
        lap = time.perf_counter()
        # the padding rows of ball joints are zero with kd 0 there: least squares leaves their accelerations at 0
        acceleration = np.linalg.lstsq(mass + np.diag(kd * self.dt), kp * error - kd * velocity - bias, rcond=None)[0]
        timings["solve"] = timings.get("solve", 0.0) + time.perf_counter() - lap
        tau = np.clip(kp * error - kd * (velocity + self.dt * acceleration), -effort, effort)
        out, column = [], 7
        for target in targets:
            width = 4 if len(target) == 4 else 1
            out.append(tau[column : column + 3].tolist() if width == 4 else [float(tau[column])])
            column += width
        timings["all"] = timings.get("all", 0.0) + time.perf_counter() - start
        return out


def joint_state(world: BulletWorld) -> np.ndarray:
    """The humanoid's joint rotations and DoF velocities, flat."""
    state = world.read_state()
    return np.concatenate([state.joint_quat[0].ravel(), state.dof_vel[0]])


def main() -> None:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    walk = dataset.get("humanoid3d_walk").frames
    world = BulletWorld(1)
    c, body = world.client, world.humanoids[0].id
    world.reset(0, state_from_frames(walk[10:11]))
    parts, timings, worst, steps = StablePDParts(world), {}, 0.0, 0
    for k in range(11, walk.shape[0]):
        targets = world.cut_targets(world.flat_targets(state_from_frames(walk[k : k + 1]).joint_quat))[0]
        for _ in range(world.config.substeps):
            saved = p.saveState(physicsClientId=c)  # each substep compared from the same state
            world._send_stable_pd([targets])
            p.stepSimulation(physicsClientId=c)
            expected = joint_state(world)
            p.restoreState(saved, physicsClientId=c)
            torques = parts.torques(targets, timings)
            p.setJointMotorControlMultiDofArray(body, world.joints, p.TORQUE_CONTROL, forces=torques,
                                                physicsClientId=c)  # fmt: skip
            p.stepSimulation(physicsClientId=c)
            worst = max(worst, float(np.abs(joint_state(world) - expected).max()))
            p.restoreState(saved, physicsClientId=c)  # go on along PyBullet's own stable PD
            world._send_stable_pd([targets])
            p.stepSimulation(physicsClientId=c)
            p.removeState(saved, physicsClientId=c)
            steps += 1
    sends = time.perf_counter()
    for _ in range(200):
        world._send_stable_pd([targets])
    sends = (time.perf_counter() - sends) / 200
    world.close()
    print(f"{steps} substeps along the walk: largest difference from PyBullet's stable PD, joint rotations and DoF "
          f"velocities: {worst:.2g}")  # fmt: skip
    print(f"us a humanoid: PyBullet's stable PD call {1e6 * sends:.0f}; reproduced from its parts "
          f"{1e6 * timings['all'] / steps:.0f}, of which mass matrix {1e6 * timings['mass matrix'] / steps:.0f}, "
          f"bias forces {1e6 * timings['bias forces'] / steps:.0f}, solve {1e6 * timings['solve'] / steps:.0f}")  # fmt: skip


if __name__ == "__main__":
    main()
