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

Then the same M and C for many humanoids at once (BatchedDynamics, torch), checked against PyBullet's for eight
humanoids in eight walk states and timed at N = 64 beside PyBullet's own stable PD calls: what a batched stable PD
would cost in this first formulation (a sum over bodies of J^T I J, float64, eager).
usage: python benchmarks/bench_stable_pd.py   (~5 s)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p
import torch

from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.rotations import quat_conjugate, quat_from_axis_angle, quat_mul, quat_to_exp_map, quat_to_matrix
from mhc.sim.world import BulletWorld, state_from_frames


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
        """Position errors at the predicted pose, kp, kd and effort per generalised velocity (root: zeros); the
        ball joints' errors in one batched pass."""
        world, ball = self.world, [len(position) == 4 for position, *_ in joints]
        as_tensor = lambda rows: torch.tensor(rows, dtype=torch.float64)
        quat = as_tensor([j[0] for j, is_ball in zip(joints, ball, strict=True) if is_ball])
        omega = as_tensor([[*j[1], 0.0] for j, is_ball in zip(joints, ball, strict=True) if is_ball])
        quat = quat + 0.5 * self.dt * quat_mul(quat, omega)
        quat = quat / quat.norm(dim=-1, keepdim=True)
        target = as_tensor([t for t, is_ball in zip(targets, ball, strict=True) if is_ball])
        ball_errors = iter(quat_to_exp_map(quat_mul(quat_conjugate(quat), target)).tolist())
        error, kp, kd, effort = [0.0] * 7, [0.0] * 7, [0.0] * 7, [0.0] * 7
        for (joint_position, joint_velocity, *_), is_ball, target, gain_p, gain_d, force in zip(
            joints, ball, targets, world.kp, world.kd, world.max_force, strict=True
        ):
            if is_ball:
                error += [*next(ball_errors), 0.0]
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


def _skew(v: torch.Tensor) -> torch.Tensor:
    """[v]x (..., 3, 3) of vectors (..., 3)."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack((zero, -z, y, z, zero, -x, -y, x, zero), -1).unflatten(-1, (3, 3))


def _cross_motion(n: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Spatial motion cross product n x s, (angular; linear) about the world origin."""
    return torch.cat((torch.linalg.cross(n[..., :3], s[..., :3]),
                      torch.linalg.cross(n[..., :3], s[..., 3:]) + torch.linalg.cross(n[..., 3:], s[..., :3])), -1)  # fmt: skip


def _cross_force(n: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """Spatial force cross product n x* f."""
    return torch.cat((torch.linalg.cross(n[..., :3], f[..., :3]) + torch.linalg.cross(n[..., 3:], f[..., 3:]),
                      torch.linalg.cross(n[..., :3], f[..., 3:])), -1)  # fmt: skip


class BatchedDynamics:
    """The mass matrices M (N, D, D) and bias forces C (N, D) that PyBullet's stable PD uses, for N humanoids at
    once, in world-frame spatial algebra (D = 6 + 28 generalised velocities: base COM linear and angular
    velocity in the world, then each joint's, a ball joint's in its child frame). Two ways PyBullet's (flags=1)
    differ from rigid-body dynamics, both reproduced: the rotational inertias are not the URDF's (fitted here
    from PyBullet's own M at a few poses), and the base's velocity-product term is v x (R omega), R the base
    orientation, where rigid-body dynamics has v x omega."""

    def __init__(self, world: BulletWorld, poses: list):
        c, body = world.client, world.humanoids[0].id
        count = p.getNumJoints(body, physicsClientId=c)
        info = [p.getJointInfo(body, j, physicsClientId=c) for j in range(count)]
        dynamics = [p.getDynamicsInfo(body, j, physicsClientId=c) for j in range(-1, count)]
        self.kinds = [i[2] for i in info]
        self.parent = [i[16] + 1 for i in info]  # body index of each link's parent (0 = base)
        self.joint_pos = torch.tensor([i[14] for i in info], dtype=torch.float64)
        self.joint_rot = quat_to_matrix(torch.tensor([i[15] for i in info], dtype=torch.float64))
        self.axis = torch.tensor([i[13] for i in info], dtype=torch.float64)
        self.com_pos = torch.tensor([d[3] for d in dynamics], dtype=torch.float64)
        self.com_rot = quat_to_matrix(torch.tensor([d[4] for d in dynamics], dtype=torch.float64))
        self.mass = torch.tensor([d[0] for d in dynamics], dtype=torch.float64)
        self.owner = [0] * 6  # the body each generalised velocity moves
        for link, kind in enumerate(self.kinds):
            self.owner += [link + 1] * {p.JOINT_SPHERICAL: 3, p.JOINT_REVOLUTE: 1}.get(kind, 0)
        bodies = count + 1
        ancestor = torch.zeros(bodies, bodies, dtype=torch.float64)
        for b in range(bodies):
            a = b
            while True:
                ancestor[b, a] = 1.0
                if a == 0:
                    break
                a = self.parent[a - 1]
        self.moves = ancestor[:, self.owner]  # (bodies, D): whether velocity k moves body b
        self.inertia = self._fit_inertia(world, poses)

    def frames(self, base_pos, base_quat, joint_rot):
        """World COM frames (N, B, 3), (N, B, 3, 3) and joint frames of the links (N, L, 3), (N, L, 3, 3) from the
        base COM pose and each link's joint rotation (N, L, 3, 3)."""
        com_pos, com_rot, joint_pos, link_rot = [base_pos], [quat_to_matrix(base_quat)], [], []
        for link, parent in enumerate(self.parent):
            frame = com_rot[parent] @ self.joint_rot[link]
            joint_pos.append(com_pos[parent] + com_rot[parent] @ self.joint_pos[link])
            link_rot.append(frame @ joint_rot[:, link])
            com_rot.append(link_rot[-1] @ self.com_rot[link + 1])
            com_pos.append(joint_pos[-1] + link_rot[-1] @ self.com_pos[link + 1])
        return torch.stack(com_pos, 1), torch.stack(com_rot, 1), torch.stack(joint_pos, 1), torch.stack(link_rot, 1)

    def columns(self, com_pos, joint_pos, link_rot) -> torch.Tensor:
        """Each generalised velocity's spatial motion vector (N, D, 6), (angular; linear) about the world origin."""
        n, eye = com_pos.shape[0], torch.eye(3, dtype=torch.float64)
        linear = torch.cat((torch.zeros(n, 3, 3, dtype=torch.float64), eye.expand(n, 3, 3)), -1)
        angular = torch.cat((eye.expand(n, 3, 3), torch.linalg.cross(com_pos[:, None, 0], eye.expand(n, 3, 3))), -1)
        out = [linear, angular]
        for link, kind in enumerate(self.kinds):
            if kind == p.JOINT_SPHERICAL:
                axes = link_rot[:, link].transpose(-1, -2)  # the child frame's axes, as rows
            elif kind == p.JOINT_REVOLUTE:
                axes = (link_rot[:, link] @ self.axis[link])[:, None]
            else:
                continue
            out.append(torch.cat((axes, torch.linalg.cross(joint_pos[:, link, None].expand_as(axes), axes)), -1))
        return torch.cat(out, 1)

    def spatial_inertia(self, com_pos, com_rot, inertia) -> torch.Tensor:
        """Each body's spatial inertia (N, B, 6, 6) about the world origin."""
        rotational = com_rot @ inertia @ com_rot.transpose(-1, -2)
        c, m = _skew(com_pos), self.mass[None, :, None, None]
        eye = torch.eye(3, dtype=torch.float64).expand_as(c)
        top = torch.cat((rotational + m * c @ c.transpose(-1, -2), m * c), -1)
        return torch.cat((top, torch.cat((m * c.transpose(-1, -2), m * eye), -1)), -2)

    def _fit_inertia(self, world: BulletWorld, poses: list) -> torch.Tensor:
        """Body rotational inertias (B, 3, 3), local, fitted (least squares) to PyBullet's mass matrices."""
        pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
        rows, rhs = [], []
        for state in poses:
            world.reset(0, state)
            q, _ = read_generalised(world, self)
            q = tuple(x[:1] for x in q)
            com_pos, com_rot, joint_pos, link_rot = self.frames(*q)
            jacobian = self.jacobian(self.columns(com_pos, joint_pos, link_rot))
            zero = torch.zeros(1, len(self.mass), 3, 3, dtype=torch.float64)
            plain = self.mass_matrix(jacobian, self.spatial_inertia(com_pos, com_rot, zero))[0]
            basis = []
            for b in range(len(self.mass)):
                for i, j in pairs:
                    unit = torch.zeros(1, len(self.mass), 3, 3, dtype=torch.float64)
                    unit[0, b, i, j] = unit[0, b, j, i] = 1.0
                    only = self.spatial_inertia(com_pos, com_rot, unit) - self.spatial_inertia(com_pos, com_rot, zero)
                    basis.append((self.mass_matrix(jacobian, only)[0]).reshape(-1))
            rows.append(torch.stack(basis, 1))
            rhs.append((pybullet_mass_matrix(world, self) - plain).reshape(-1))
        values = torch.linalg.lstsq(torch.cat(rows), torch.cat(rhs)[:, None], driver="gelsd").solution[:, 0]
        inertia = torch.zeros(len(self.mass), 3, 3, dtype=torch.float64)
        for k, (b, (i, j)) in enumerate((b, pair) for b in range(len(self.mass)) for pair in pairs):
            inertia[b, i, j] = inertia[b, j, i] = values[k]
        return inertia

    def jacobian(self, s: torch.Tensor) -> torch.Tensor:
        """Each body's spatial Jacobian (N, B, D, 6) from the motion vectors (N, D, 6): those that move it."""
        return s[:, None] * self.moves[None, :, :, None]

    @staticmethod
    def mass_matrix(jacobian: torch.Tensor, spatial: torch.Tensor) -> torch.Tensor:
        """M (N, D, D) = sum over bodies of J_b^T I_b J_b."""
        return torch.einsum("nbkx,nbxy,nbly->nkl", jacobian, spatial, jacobian)

    def __call__(self, q: tuple, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """M (N, D, D) and C (N, D) at generalised positions q (base COM position, quaternion, joint rotations)
        and velocities v (N, D)."""
        com_pos, com_rot, joint_pos, link_rot = self.frames(*q)
        s = self.columns(com_pos, joint_pos, link_rot)
        spatial = self.spatial_inertia(com_pos, com_rot, self.inertia.expand(len(v), -1, -1, -1))
        jacobian = self.jacobian(s)
        mass = self.mass_matrix(jacobian, spatial)
        velocity = torch.einsum("nbkx,nk->nbx", jacobian, v)  # each body's spatial velocity
        owner = torch.tensor(self.owner)
        s_dot = _cross_motion(velocity[:, owner], s)  # joint axes move with their child body
        base_rot = com_rot[:, 0]
        s_dot[:, :3] = 0.0  # the base's linear columns are fixed in the world; its angular ones, PyBullet's way:
        s_dot[:, 3:6] = torch.cat((torch.zeros_like(base_rot), torch.linalg.cross(
            v[:, None, :3].expand(-1, 3, -1), base_rot.transpose(-1, -2))), -1)  # fmt: skip
        gravity = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 9.81], dtype=torch.float64)
        acceleration = torch.einsum("nbkx,nk->nbx", self.jacobian(s_dot), v) + gravity
        force = torch.einsum("nbxy,nby->nbx", spatial, acceleration)
        force = force + _cross_force(velocity, torch.einsum("nbxy,nby->nbx", spatial, velocity))
        return mass, torch.einsum("nbkx,nbx->nk", jacobian, force)


def read_generalised(world: BulletWorld, model: BatchedDynamics) -> tuple[tuple, torch.Tensor]:
    """Every humanoid's (base COM position (N, 3), quaternion (N, 4), joint rotations (N, L, 3, 3)) and velocities
    (N, D), read from PyBullet."""
    c, links = world.client, list(range(len(model.kinds)))
    positions, quats, rotations, velocities = [], [], [], []
    for h in world.humanoids:
        position, orientation = p.getBasePositionAndOrientation(h.id, physicsClientId=c)
        linear, angular = p.getBaseVelocity(h.id, physicsClientId=c)
        joints = p.getJointStatesMultiDof(h.id, links, physicsClientId=c)
        quat, vel = [], [*linear, *angular]
        for link, (joint_position, joint_velocity, *_) in enumerate(joints):
            kind = model.kinds[link]
            if kind == p.JOINT_SPHERICAL:
                quat.append(torch.tensor(joint_position, dtype=torch.float64))
            elif kind == p.JOINT_REVOLUTE:
                angle = torch.tensor(joint_position[0], dtype=torch.float64)
                quat.append(quat_from_axis_angle(model.axis[link], angle))
            else:
                quat.append(torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64))
            vel += joint_velocity
        positions.append(position)
        quats.append(orientation)
        rotations.append(quat_to_matrix(torch.stack(quat)))
        velocities.append(vel)
    as_tensor = lambda x: torch.tensor(x, dtype=torch.float64)
    return (as_tensor(positions), as_tensor(quats), torch.stack(rotations)), as_tensor(velocities)


def pybullet_mass_matrix(world: BulletWorld, model: BatchedDynamics, index: int = 0) -> torch.Tensor:
    """PyBullet's flags=1 mass matrix of one humanoid, its ball joints' padding rows and columns dropped."""
    return _pybullet_reduced(world, model, index, mass=True)


def pybullet_bias(world: BulletWorld, model: BatchedDynamics, index: int = 0) -> torch.Tensor:
    """PyBullet's flags=1 bias forces (gravity and velocity products) of one humanoid, padding dropped."""
    return _pybullet_reduced(world, model, index, mass=False)


def _pybullet_reduced(world: BulletWorld, model: BatchedDynamics, index: int, mass: bool) -> torch.Tensor:
    parts = StablePDParts(world, index)
    q, v, _ = parts.generalised_state()
    keep, column = list(range(6)), 7
    for kind in model.kinds:
        width = {p.JOINT_SPHERICAL: 4, p.JOINT_REVOLUTE: 1}.get(kind, 0)
        keep += list(range(column, column + min(width, 3)))
        column += width
    c = world.client
    if mass:
        full = torch.tensor(p.calculateMassMatrix(parts.body, q, flags=1, physicsClientId=c), dtype=torch.float64)
        return full[keep][:, keep]
    full = torch.tensor(p.calculateInverseDynamics(parts.body, q, v, [0.0] * len(v), flags=1, physicsClientId=c),
                        dtype=torch.float64)  # fmt: skip
    return full[keep]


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
    batched = batched_check(walk)
    print(f"{steps} substeps along the walk: largest difference from PyBullet's stable PD, joint rotations and DoF "
          f"velocities: {worst:.2g}")  # fmt: skip
    print(f"us a humanoid: PyBullet's stable PD call {1e6 * sends:.0f}; reproduced from its parts "
          f"{1e6 * timings['all'] / steps:.0f}, of which mass matrix {1e6 * timings['mass matrix'] / steps:.0f}, "
          f"bias forces {1e6 * timings['bias forces'] / steps:.0f}, solve {1e6 * timings['solve'] / steps:.0f}")  # fmt: skip
    print(f"batched M and C ({batched['n']} humanoids in {batched['states']} walk states), against PyBullet's: M within "
          f"{batched['mass']:.2g} (largest entry {batched['mass_scale']:.3g}), C within {batched['bias']:.2g} (largest "
          f"{batched['bias_scale']:.3g})")  # fmt: skip
    print(f"batched at N = 64, eager torch, 1 thread, ms a substep: M and C {batched['ms']:.2f}, the (64, 34, 34) "
          f"Cholesky solve {batched['solve_ms']:.2f}; 64 x PyBullet's stable PD call {64e3 * sends:.2f}")  # fmt: skip


def batched_check(walk) -> dict:
    """BatchedDynamics fitted on three walk frames, checked against PyBullet on eight others (with the
    velocities of a few stable PD steps), and timed at N = 64."""
    torch.set_num_threads(1)
    fit_world = BulletWorld(1)
    model = BatchedDynamics(fit_world, [state_from_frames(walk[k : k + 1]) for k in (2, 12, 22)])
    fit_world.close()
    frames = [5, 9, 16, 19, 26, 29, 31, 34]
    world = BulletWorld(len(frames))
    for i, k in enumerate(frames):
        world.reset(i, state_from_frames(walk[k : k + 1]))
    targets = world.cut_targets(world.flat_targets(state_from_frames(walk[frames]).joint_quat))
    for _ in range(3):
        world.step_pd_targets(targets)
    q, v = read_generalised(world, model)
    mass, bias = model(q, v)
    expected = [(pybullet_mass_matrix(world, model, i), pybullet_bias(world, model, i)) for i in range(len(frames))]
    world.close()
    out = {"n": len(frames), "states": len(frames),
           "mass": max(float((mass[i] - m).abs().max()) for i, (m, _) in enumerate(expected)),
           "bias": max(float((bias[i] - c).abs().max()) for i, (_, c) in enumerate(expected)),
           "mass_scale": max(float(m.abs().max()) for m, _ in expected),
           "bias_scale": max(float(c.abs().max()) for _, c in expected)}  # fmt: skip
    big = tuple(x[:1].expand(64, *x.shape[1:]).clone() for x in q), v[:1].expand(64, -1).clone()
    for _ in range(3):
        mass64, _ = model(*big)
    start = time.perf_counter()
    for _ in range(20):
        mass64, _ = model(*big)
    out["ms"] = 1e3 * (time.perf_counter() - start) / 20
    system = mass64 + torch.diag_embed(torch.full((64, mass64.shape[1]), 10.0, dtype=torch.float64))
    rhs = torch.ones(64, mass64.shape[1], 1, dtype=torch.float64)
    start = time.perf_counter()
    for _ in range(20):
        torch.cholesky_solve(rhs, torch.linalg.cholesky(system))
    out["solve_ms"] = 1e3 * (time.perf_counter() - start) / 20
    return out


if __name__ == "__main__":
    main()
