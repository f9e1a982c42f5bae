"""One PyBullet client holding a ground plane and N humanoids that do not collide with each other.

Control: stable PD toward per-joint targets (quaternions for spherical joints, angles for hinges), re-sent before
every physics step (sent once, PyBullet drops it after the step and the humanoid goes limp): by default computed
for all humanoids at once from their state and sent as torques (mhc.sim.stable_pd), else PyBullet's
STABLE_PD_CONTROL call per humanoid. The batched way keeps the world's last state read: whoever changes PyBullet's
state past the world's own methods (p.restoreState, say) calls state_changed().
All state goes in and out as numpy arrays (N, ...) so the env can batch the rest in torch. Reads, torque sends and
steps go through PyBullet's C API in one compiled call for all humanoids where it is reachable (mhc.sim.bullet_api:
the same numbers, ~1.1-1.3x the env's steps/s), else through PyBullet's Python calls, one per humanoid.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cache
from itertools import chain
from operator import itemgetter

import numpy as np
import pybullet as p
import pybullet_data
import torch

from mhc.humanoid import spec
from mhc.jit import BALL, HINGE, compiled, compiled_after, compiled_inline
from mhc.kinematics import dof_slots, dof_to_joint_quat, joint_quat_to_dof
from mhc.layout import LAYOUT
from mhc.motion import compute_frames
from mhc.sim import bullet_api, dynamics, stable_pd
from mhc.sim.humanoid import BulletHumanoid, hinge_angle
from mhc.sim.stable_pd import BatchedStablePD

# stable_pd: PyBullet's stable PD (explicit torques from the PD law, predicted one step ahead without contacts),
# re-sent every substep. servo: PyBullet's position motors, velocity constraints solved together with the contacts
# and force-limited at each joint's effort; sent once per control step (they persist). The servo's velocity target
# is the implicit PD law's, kp e / (kp dt + kd), so its position gain is kp dt / (kp dt + kd). Measured trade-offs
# in docs/architecture.md (Physics).
ACTUATORS = ("stable_pd", "servo")
# Who computes stable PD: "batched", all humanoids of a world in one compiled call sent as torques
# (mhc.sim.stable_pd: PyBullet's law and dynamics reproduced, the same torques within 1e-9), or "bullet",
# PyBullet's STABLE_PD_CONTROL call per humanoid (~40-48 us each, about half the physics).
STABLE_PD_SOLVERS = ("batched", "bullet")


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics settings: physics_hz steps per second, control_hz actions per second (physics_hz / control_hz
    substeps each), the solver's iterations, a scale on the spec's PD gains, a scale on the link inertias, the
    actuator (one of ACTUATORS) and, for stable PD, who computes it (one of STABLE_PD_SOLVERS).

    inertia_scale stands in for rotor inertia (armature), which PyBullet lacks: at 1, stable PD with ground
    contact diverged in 8 of 8 falls at 60, 120 and 240 Hz alike (and PyBullet's own DeepMimic humanoid in 3-4
    of 8); at 5 in none (benchmarks/bench_replay.py, docs/architecture.md)."""

    physics_hz: float = 60.0
    control_hz: float = 30.0
    solver_iterations: int = 10
    gain_scale: float = 1.0
    inertia_scale: float = 5.0
    actuator: str = "stable_pd"
    stable_pd_solver: str = "batched"

    @property
    def batched_stable_pd(self) -> bool:
        """Whether stable PD is computed batched (mhc.sim.stable_pd), so the applied torques are known."""
        return self.actuator == "stable_pd" and self.stable_pd_solver == "batched"

    def __post_init__(self):
        if self.actuator not in ACTUATORS:
            raise ValueError(f"actuator must be one of {', '.join(ACTUATORS)}, got {self.actuator!r}")
        if self.stable_pd_solver not in STABLE_PD_SOLVERS:
            raise ValueError(f"stable_pd_solver must be one of {', '.join(STABLE_PD_SOLVERS)}, got "
                             f"{self.stable_pd_solver!r}")  # fmt: skip

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ValueError(f"physics_hz {self.physics_hz} must be a whole multiple of control_hz {self.control_hz}")
        return int(round(ratio))


@dataclass
class SimState:
    """Humanoid states (N, ...): root_pos (3), root_quat (4) xyzw, root_lin_vel (3), root_ang_vel (3) world;
    joint_quat (J, 4) local rotations; dof_vel (D) in the layout's convention."""

    root_pos: np.ndarray
    root_quat: np.ndarray
    root_lin_vel: np.ndarray
    root_ang_vel: np.ndarray
    joint_quat: np.ndarray
    dof_vel: np.ndarray

    def select(self, rows) -> SimState:
        """The states at rows (an index or a slice)."""
        return SimState(*(getattr(self, f.name)[rows] for f in fields(SimState)))

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays themselves, in field order (dataclasses.astuple would copy them)."""
        return self.root_pos, self.root_quat, self.root_lin_vel, self.root_ang_vel, self.joint_quat, self.dof_vel


_first, _second = itemgetter(0), itemgetter(1)


@cache
def pd_target_sources() -> tuple[int, ...]:
    """The layout of flat PD targets (W = 36 values a humanoid): the actuated joints in DoF order (PyBullet's
    joint order), a ball joint's quaternion xyzw, a hinge's angle. Each value's source in
    cat(joint_quat (J, 4) flattened, dof_pos (D,)): the env gathers all humanoids' targets from its action map's
    outputs in one compiled kernel (a hinge's target is its DoF value, not the twist of its quaternion), instead of
    converting quaternions in numpy (~0.15-0.35 ms a step at N = 64)."""
    sources, body_values = [], spec.NUM_BODIES * 4
    for body, kind, start in dof_slots():
        sources += [body * 4 + k for k in range(4)] if kind == "ball" else [body_values + start]
    return tuple(sources)


HUMANOID_SPACING = 20.0  # m between humanoids in one world


def grid_offsets(n: int) -> np.ndarray:
    """(n, 3) xy offsets on a square grid, HUMANOID_SPACING apart. Each humanoid lives at its state's position
    plus its offset, so their bounding boxes rarely overlap: with all of them at one spot the broadphase pairs
    grow as N² even though the pairs never collide (measured: the bare loop at N = 64 ran at 2,023 control
    steps/s against 3,652 at N = 4). States read and written through the world never show the offset."""
    side = int(np.ceil(np.sqrt(max(n, 1))))
    k = np.arange(n)
    return np.stack((k % side, k // side, np.zeros(n)), axis=1) * HUMANOID_SPACING


def empty_state(n: int) -> SimState:
    """A zeroed state of n humanoids (identity rotations)."""
    return SimState(np.zeros((n, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)),
                    np.tile([0.0, 0.0, 0.0, 1.0], (n, spec.NUM_BODIES, 1)), np.zeros((n, spec.NUM_DOFS)))  # fmt: skip


class BulletWorld:
    """N humanoids in one PyBullet DIRECT client."""

    def __init__(self, num_humanoids: int, config: PhysicsConfig = PhysicsConfig(), c_api: bool = True):
        """c_api: read, send torques and step through PyBullet's C API where it is reachable (mhc.sim.bullet_api;
        the same numbers as its Python calls, faster), else through its Python calls."""
        self.config = config
        self.client = p.connect(p.DIRECT)
        c = self.client
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(1.0 / config.physics_hz, physicsClientId=c)
        # deterministic pair order: a world restored from a snapshot then steps like the one that saved it
        p.setPhysicsEngineParameter(numSolverIterations=config.solver_iterations, deterministicOverlappingPairs=1,
                                    physicsClientId=c)  # fmt: skip
        self.plane = p.loadURDF("plane.urdf", physicsClientId=c)
        self.humanoids = [BulletHumanoid(c, inertia_scale=config.inertia_scale) for _ in range(num_humanoids)]
        self.offsets = grid_offsets(num_humanoids)
        self._disable_cross_collisions()
        first = self.humanoids[0]
        order = sorted(first.joint_of_body.items(), key=lambda item: item[1])
        self.bodies = [b for b, _ in order if first.kind_of_body[b] != p.JOINT_FIXED]  # actuated, in joint order
        self.joints = [first.joint_of_body[b] for b in self.bodies]
        self._gains()
        self._state_columns()
        self._base_com = np.asarray(self.humanoids[0].base_com, dtype=np.float64)
        self._row_of_body = {h.id: i for i, h in enumerate(self.humanoids)}  # the Python contacts' table (a dict
        # lookup a contact); the compiled ones read the array _row_of_id
        # Stable PD reads targetVelocities; left out, PyBullet does not treat them as zero (measured: the
        # hanging humanoid swings ~0.9 rad off its targets even at 240 Hz).
        self.zero_velocity = [[0.0] * len(f) for f in self.max_force]
        for h in self.humanoids:
            self._release_default_motors(h)
        self._batched_pd = None
        if config.batched_stable_pd:
            self._batched_pd = BatchedStablePD(
                c, first.id, *(np.repeat(g, [len(f) for f in self.max_force]) for g in (self.kp, self.kd)),
                np.concatenate(self.max_force), 1.0 / config.physics_hz,
            )  # fmt: skip
        # the last raw state read of each humanoid (what the batched stable PD needs before a substep), and whether
        # PyBullet's state still matches it (a step or a reset since makes it stale)
        n = num_humanoids
        self._raw = (np.zeros((n, 13)), np.zeros((n, self._position_width)), np.zeros((n, spec.NUM_DOFS)))
        self._raw_fresh = np.zeros(n, dtype=bool)
        self._torques = np.zeros((n, spec.NUM_DOFS))
        self._calls = bullet_api.client_calls(c) if c_api else None
        self._api_columns()
        if self._calls is not None and not self._c_api_agrees():
            self._calls = None
        # |tau|_1 of each humanoid over the last control step (the mean over its substeps), for the energy cost:
        # known under the batched stable PD (the torques it sends); NaN under PyBullet's own stable PD and the servo,
        # which report zero applied torque
        self.torque_l1 = np.full(n, np.nan)
        self._step_read = self._step_read_arguments()

    def _disable_cross_collisions(self) -> None:
        """Humanoids collide with the plane only: group 2 / mask 1 against the plane's group 1 / mask 2 (Bullet
        pairs collide when each one's group meets the other's mask). Per-pair filters cost ~240 µs a call here,
        O(N² · links²) of them: minutes at N = 64."""
        c = self.client
        p.setCollisionFilterGroupMask(self.plane, -1, 1, 2, physicsClientId=c)
        for h in self.humanoids:
            for link in [-1, *h.joint_of_body.values()]:
                p.setCollisionFilterGroupMask(h.id, link, 2, 1, physicsClientId=c)

    def _gains(self) -> None:
        self.kp, self.kd, self.max_force = [], [], []
        for b in self.bodies:
            joint = spec.joint_of_body(spec.BODY_NAMES[b])
            self.kp.append(joint.kp * self.config.gain_scale)
            self.kd.append(joint.kd * self.config.gain_scale)
            self.max_force.append([joint.effort] * joint.num_dofs)
        dt = 1.0 / self.config.physics_hz
        self.servo_gain = [kp * dt / (kp * dt + kd) for kp, kd in zip(self.kp, self.kd, strict=True)]
        self.servo_damping = [1.0] * len(self.kp)

    def _release_default_motors(self, h: BulletHumanoid) -> None:
        """PyBullet starts every joint with a velocity motor; zero them so only stable PD acts."""
        for b, j in zip(self.bodies, self.joints, strict=True):
            if h.kind_of_body[b] == p.JOINT_SPHERICAL:
                p.setJointMotorControlMultiDof(h.id, j, p.POSITION_CONTROL, [0, 0, 0, 1], targetVelocity=[0, 0, 0],
                                               force=[0, 0, 0], physicsClientId=self.client)  # fmt: skip
            else:
                p.setJointMotorControl2(h.id, j, p.VELOCITY_CONTROL, force=0, physicsClientId=self.client)

    def reset(self, index: int, state: SimState, row: int = 0) -> None:
        """Put humanoid `index` in row `row` of `state` (pose and velocities)."""
        self.reset_many([index], state, [row])

    def reset_many(self, indices, state: SimState, rows) -> None:
        """Put humanoids `indices` in rows `rows` of `state` (pose and velocities): the base frames and joint
        targets converted for all of them at once, then per humanoid every joint's position and velocity in one
        batched PyBullet reset (through the C API where it is reached: PyBullet's three calls a humanoid, and the
        lists they take, cost ~65 us of a ~355 us episode start at N = 1, the C API's one command ~27)."""
        if self._calls is None:
            self.apply_resets(self.reset_commands(indices, state, rows))
            return
        rows, indices = np.asarray(rows, dtype=np.int64), np.asarray(indices, dtype=np.int64)
        failed = _reset_through_api(self._calls.functions, self._calls.handle, self._body_ids, rows, indices,
                                    *state.arrays(), self._base_com, self.offsets, self._joint_kinds,
                                    self._joint_columns, self._joint_ids, *self._reset_slices,
                                    np.empty((len(rows), 13 + self._position_width)), self._raw_fresh)  # fmt: skip
        if failed:
            raise RuntimeError(f"PyBullet did not take the reset of humanoid {indices[failed - 1]} "
                               f"(body {self._body_ids[indices[failed - 1]]})")  # fmt: skip

    def reset_commands(self, indices, state: SimState, rows) -> list[tuple]:
        """What reset_many sends PyBullet for each humanoid (its index, base position, orientation, linear and
        angular velocity, joint positions and velocities), converted for all of them in one compiled loop (as
        numpy operations, ~0.1-0.18 ms a call of 1-4 humanoids inside a step)."""
        rows, indices = np.asarray(rows, dtype=np.int64), np.asarray(indices, dtype=np.int64)
        table = np.empty((len(rows), 13 + self._position_width))
        _reset_rows(rows, indices, *state.arrays()[:5], self._base_com, self.offsets, self._joint_kinds,
                    self._joint_columns, table)  # fmt: skip
        velocities = state.dof_vel[rows].tolist()
        return [(i, r[0:3], r[3:7], r[7:10], r[10:13], list(self._cut_targets(r[13:])), self._cut_dofs(v))
                for i, r, v in zip(indices.tolist(), table.tolist(), velocities, strict=True)]  # fmt: skip

    def apply_resets(self, commands: list[tuple]) -> None:
        """Send reset_commands' resets to PyBullet."""
        c = self.client
        for index, base_pos, quat, base_vel, omega, targets, velocities in commands:
            self._raw_fresh[index] = False
            h = self.humanoids[index]
            p.resetBasePositionAndOrientation(h.id, base_pos, quat, physicsClientId=c)
            p.resetBaseVelocity(h.id, base_vel, omega, physicsClientId=c)
            p.resetJointStatesMultiDof(h.id, self.joints, targets, targetVelocities=velocities, physicsClientId=c)

    def step(self, joint_targets: np.ndarray | None) -> None:
        """Advance one control step toward targets (N, J, 4) local quaternions; None = no torques (limp).

        PyBullet reports zero applied torque under stable PD, so the env estimates torques from the PD law."""
        self.step_flat(None if joint_targets is None else self.flat_targets(joint_targets))

    def step_flat(self, targets: np.ndarray | None) -> None:
        """Advance one control step toward flat targets (N, W) (see pd_target_sources); None = no torques."""
        if targets is not None and self._batched_pd is not None:
            self._step_batched_pd(targets)
            return
        self.step_pd_targets(None if targets is None else self.cut_targets(targets))

    def step_pd_targets(self, targets: list | None) -> None:
        """One control step toward per-humanoid PyBullet targets from `pd_targets`; None = no torques."""
        if targets is not None and self._batched_pd is not None:
            self._step_batched_pd(np.array([list(chain.from_iterable(t)) for t in targets]))
            return
        self.torque_l1[:] = 0.0 if targets is None else np.nan
        if self.config.actuator == "servo":
            self._send_servo_targets(targets)
        for _ in range(self.config.substeps):
            if targets is not None and self.config.actuator == "stable_pd":
                self._send_stable_pd(targets)
            self._step_simulation()

    def _step_simulation(self) -> None:
        if self._calls is not None:
            bullet_api.step(self._calls.functions, self._calls.handle)
        else:
            p.stepSimulation(physicsClientId=self.client)
        self.state_changed()

    def state_changed(self) -> None:
        """PyBullet's state may differ from the last read: the batched stable PD reads it again before using it."""
        self._raw_fresh[:] = False

    def _step_batched_pd(self, flat: np.ndarray) -> None:
        """The substeps with stable PD computed for all humanoids at once (mhc.sim.stable_pd) from their state
        before each substep: the last read where it is still fresh (after a control step, the caller's read),
        read again where not (after the first substep, all of them). Through the C API, all of it is one compiled
        call."""
        if self._calls is not None:
            failed = self._batched_pd.substeps(self._calls, self._body_ids, self._q_cols, self._u_cols,
                                               (self._outs, self._stale_rows), self._raw, self._raw_fresh, flat,
                                               self._torques, self.torque_l1, self.config.substeps)  # fmt: skip
            if failed:
                raise self._no_state(failed - 1)
            return
        total = np.zeros(len(self.humanoids))
        for _ in range(self.config.substeps):
            self._refresh_raw()
            torques = self._batched_pd.torques(*self._raw, flat, self._torques)
            self._send_torques(torques)
            total += np.abs(torques).sum(1)
            self._step_simulation()
        self.torque_l1[:] = total / self.config.substeps

    def _refresh_raw(self) -> None:
        """Read again the humanoids whose last raw read is stale."""
        stale = np.flatnonzero(~self._raw_fresh)
        if len(stale):
            self._read_raw(stale)

    def _send_torques(self, torques: np.ndarray) -> None:
        """Torques (N, 28) for the next substep, one TORQUE_CONTROL command a humanoid (a Python call: ~2.5 us)."""
        if self._calls is not None:
            bullet_api.send_torques(self._calls.functions, self._calls.handle, self._body_ids, self._u_cols,
                                    p.TORQUE_CONTROL, torques)  # fmt: skip
            return
        c = self.client
        for h, row in zip(self.humanoids, torques.tolist(), strict=True):
            p.setJointMotorControlMultiDofArray(h.id, self.joints, p.TORQUE_CONTROL, forces=self._cut_dofs(row),
                                                physicsClientId=c)  # fmt: skip

    def _send_stable_pd(self, targets: list) -> None:
        """Stable PD toward per-humanoid targets for the next substep. Measured here, a call costs ~40-48 us a
        humanoid, ~10x a position-motor call with the same arguments: about half the physics time
        (benchmarks/bench_env_parts.py; benchmarks/bench_stable_pd.py reproduces what the call computes)."""
        for h, tgt in zip(self.humanoids, targets, strict=True):
            p.setJointMotorControlMultiDofArray(
                h.id, self.joints, p.STABLE_PD_CONTROL, targetPositions=tgt, targetVelocities=self.zero_velocity,
                positionGains=self.kp, velocityGains=self.kd, forces=self.max_force, physicsClientId=self.client,
            )  # fmt: skip

    def _send_servo_targets(self, targets: list | None) -> None:
        """Position motors toward the targets for the whole control step; None: zero-force motors (limp)."""
        if targets is None:
            for h in self.humanoids:
                self._release_default_motors(h)
            return
        for h, tgt in zip(self.humanoids, targets, strict=True):
            p.setJointMotorControlMultiDofArray(
                h.id, self.joints, p.POSITION_CONTROL, targetPositions=tgt, targetVelocities=self.zero_velocity,
                positionGains=self.servo_gain, velocityGains=self.servo_damping, forces=self.max_force,
                physicsClientId=self.client,
            )  # fmt: skip

    def pd_targets(self, joint_quat: np.ndarray) -> list[list[float]]:
        """One humanoid's PyBullet targets from local rotations (J, 4): quaternions, and angles for hinges."""
        return self.pd_targets_batch(joint_quat[None])[0]

    def pd_targets_batch(self, joint_quat: np.ndarray) -> list[list[list[float]]]:
        """Every humanoid's PyBullet targets from local rotations (N, J, 4), converted in one vectorised pass
        (per-joint Python was ~1.3 ms a step at N = 64) and then cut into PyBullet's per-joint lists."""
        return self.cut_targets(self.flat_targets(joint_quat))

    def flat_targets(self, joint_quat: np.ndarray) -> np.ndarray:
        """Flat targets (N, W) (see pd_target_sources) from local rotations (N, J, 4): hinges by their twist."""
        flat = np.empty((joint_quat.shape[0], self._position_width))
        flat[:, self._ball_cols] = joint_quat[:, self._ball_bodies]
        flat[:, self._hinge_cols] = hinge_angle(joint_quat[:, self._hinge_bodies])
        return flat

    def cut_targets(self, flat: np.ndarray) -> list[list[list[float]]]:
        """Flat targets (N, W) cut into PyBullet's per-joint lists, per humanoid."""
        return [list(self._cut_targets(row)) for row in flat.tolist()]  # lists: resetJointStatesMultiDof segfaults
        # on a tuple of joints

    def _state_columns(self) -> None:
        """Where each body's joint state sits in the flattened getJointStatesMultiDof positions."""
        kinds = self.humanoids[0].kind_of_body
        self._ball_bodies, self._ball_cols, self._hinge_bodies, self._hinge_cols, col = [], [], [], [], 0
        for b in self.bodies:
            if kinds[b] == p.JOINT_SPHERICAL:
                self._ball_bodies.append(b)
                self._ball_cols.append(list(range(col, col + 4)))
                col += 4
            else:
                self._hinge_bodies.append(b)
                self._hinge_cols.append(col)
                col += 1
        self._position_width = col
        # per body: the first position column of its joint (4 for a ball joint, 1 for a hinge), -1 for none
        self._joint_columns = np.full(spec.NUM_BODIES, -1, dtype=np.int64)
        self._joint_columns[self._ball_bodies] = [c[0] for c in self._ball_cols]
        self._joint_columns[self._hinge_bodies] = self._hinge_cols
        self._joint_kinds = np.zeros(spec.NUM_BODIES, dtype=np.int64)
        self._joint_kinds[self._ball_bodies], self._joint_kinds[self._hinge_bodies] = BALL, HINGE
        widths = [4 if kinds[b] == p.JOINT_SPHERICAL else 1 for b in self.bodies]
        ends = np.cumsum(widths).tolist()
        self._target_slices = list(zip([0, *ends[:-1]], ends, strict=True))
        # one row of targets -> its per-joint lists, sliced in C (a comprehension of slices: ~0.1 ms more a step)
        self._cut_targets = itemgetter(*(slice(a, b) for a, b in self._target_slices))
        dof_ends = np.cumsum([3 if kinds[b] == p.JOINT_SPHERICAL else 1 for b in self.bodies]).tolist()
        self._velocity_slices = list(zip([0, *dof_ends[:-1]], dof_ends, strict=True))
        cut_dofs = itemgetter(*(slice(a, b) for a, b in self._velocity_slices))
        self._cut_dofs = lambda row: list(cut_dofs(row))
        # the C API resets' tables: each joint's PyBullet index, its (start, end) in a flat target row and in the DoFs
        self._joint_ids = np.array(self.joints, dtype=np.int64)
        self._reset_slices = (np.array(self._target_slices, dtype=np.int64).reshape(-1, 2),
                              np.array(self._velocity_slices, dtype=np.int64).reshape(-1, 2))  # fmt: skip

    def read_state(self, out: SimState | None = None, indices: np.ndarray | None = None) -> SimState:
        """Every humanoid's state (or only those in `indices`) as numpy arrays (N, ...), written into `out` when
        given (other rows untouched).

        The PyBullet calls fill flat lists; the conversions run once over the humanoids, in one compiled loop
        (as numpy operations they were ~0.08 ms a read at N = 16, ~0.12 at N = 64)."""
        rows = self._all_rows if indices is None else np.asarray(indices, dtype=np.int64)
        out = out or empty_state(len(self.humanoids))
        self._read_raw(rows, copies=False)
        _state_from_raw(rows, *self._raw, self._base_com, self.offsets, self._joint_kinds, self._joint_columns,
                        *out.arrays())  # fmt: skip
        return out

    def _read_raw(self, rows: np.ndarray, copies: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """PyBullet's state of humanoids `rows`: base (K, 13) (COM position, quaternion, COM linear and angular
        velocity), joint positions (K, W) and DoF velocities (K, 28); kept as the last read of those rows (in
        self._raw, N rows: what is returned through the C API with copies=False)."""
        if self._calls is not None:
            return self._read_raw_c(rows, copies)
        c, humanoids, joint_ids = self.client, self.humanoids, self.joints
        base, joints = [], []  # flat Python lists, made arrays once: per-row array writes cost ~0.1 ms more a step
        for i in rows.tolist():
            body = humanoids[i].id
            position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=c)
            velocity, angular = p.getBaseVelocity(body, physicsClientId=c)
            base += position  # extending by each tuple: ~30 us less a read of 16 than sum(pair, ()) here
            base += orientation
            base += velocity
            base += angular
            joints += p.getJointStatesMultiDof(body, joint_ids, physicsClientId=c)  # a joint: position, velocity, ...
        base = np.array(base).reshape(len(rows), 13)
        positions = np.fromiter(chain.from_iterable(map(_first, joints)), float, len(rows) * self._position_width)
        positions = positions.reshape(len(rows), self._position_width)
        velocities = np.fromiter(chain.from_iterable(map(_second, joints)), float, len(rows) * spec.NUM_DOFS)
        velocities = velocities.reshape(len(rows), spec.NUM_DOFS)
        for kept, read in zip(self._raw, (base, positions, velocities), strict=True):
            kept[rows] = read
        self._raw_fresh[rows] = True
        return base, positions, velocities

    def _read_raw_c(self, rows: np.ndarray, copies: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """_read_raw through the C API: one actual-state request a humanoid, in one compiled loop."""
        failed = bullet_api.read_states(self._calls.functions, self._calls.handle, self._body_ids, rows,
                                        self._q_cols, self._u_cols, *self._raw, self._outs)  # fmt: skip
        if failed:
            raise self._no_state(rows[failed - 1])
        self._raw_fresh[rows] = True
        return tuple(kept[rows] for kept in self._raw) if copies else self._raw

    def _c_api_agrees(self) -> bool:
        """Whether the C API reads humanoid 0 as PyBullet's Python calls do: a check of the handle and of the state
        layout the loops assume (q: the base's 7, then each joint's; u: the base's 6, then each joint's)."""
        rows = np.zeros(1, dtype=np.int64)
        try:
            ours = self._read_raw_c(rows)
        except RuntimeError:
            return False
        calls, self._calls = self._calls, None
        theirs = self._read_raw(rows)
        self._calls = calls
        return all(np.array_equal(a, b) for a, b in zip(ours, theirs, strict=True))

    def _no_state(self, row: int) -> RuntimeError:
        return RuntimeError(f"PyBullet gave no state of humanoid {row} (body {self._body_ids[row]})")

    @staticmethod
    def _no_contacts() -> RuntimeError:
        return RuntimeError("PyBullet did not answer the request for the ground's contacts")

    def _api_columns(self) -> None:
        """Where each joint's positions and velocities sit in PyBullet's generalised q and u (the base first:
        7 and 6), for the C API's reads and sends."""
        first, c = self.humanoids[0], self.client
        q_cols, u_cols = [], []
        for joint, (a, b), (d, e) in zip(self.joints, self._target_slices, self._velocity_slices, strict=True):
            info = p.getJointInfo(first.id, joint, physicsClientId=c)
            q_cols += range(info[3], info[3] + b - a)
            u_cols += range(info[4], info[4] + e - d)
        self._q_cols, self._u_cols = np.array(q_cols, dtype=np.int64), np.array(u_cols, dtype=np.int64)
        self._body_ids = np.array([h.id for h in self.humanoids], dtype=np.int64)
        self._all_rows = np.arange(len(self.humanoids))  # read_state's rows by default (the kernels only read them)
        # the C calls' scratch: out-parameters, the stale rows of a substep, a contact request's answer
        self._outs, self._stale_rows = np.zeros(8, dtype=np.int64), np.zeros(len(self.humanoids), dtype=np.int64)
        self._contact_info = np.zeros(2, dtype=np.int64)
        # ground_contacts' tables: a body id's row (-1: the plane's, none), a link's body (at link + 1)
        self._row_of_id = np.full(int(self._body_ids.max()) + 1, -1, dtype=np.int64)
        self._row_of_id[self._body_ids] = np.arange(len(self._body_ids))
        links = first.body_of_link
        self._body_of_link = np.array([0] + [links.get(j, 0) for j in range(max(links) + 1)], dtype=np.int64)

    def ground_contacts(self, out: np.ndarray | None = None) -> np.ndarray:
        """(N, J) bool: which bodies touch the ground plane, written into `out` when given."""
        out = np.zeros((len(self.humanoids), spec.NUM_BODIES), dtype=bool) if out is None else out
        out[:] = False
        if self._calls is not None and self._calls.contacts is not None:
            size, done = self._calls.contacts
            count = bullet_api.ground_contacts(self._calls.functions, self._calls.handle, self.plane, done, size,
                                               self._row_of_id, self._body_of_link, self._contact_info, out)  # fmt: skip
            if count < 0:
                raise self._no_contacts()
            return out
        row_of, body_of_link = self._row_of_body, self.humanoids[0].body_of_link  # one model for all humanoids
        # one call for every contact of the plane (PyBullet reports the asked-for body as A): ~40 us at N = 16
        # against ~60 for a call per humanoid
        for contact in p.getContactPoints(bodyA=self.plane, physicsClientId=self.client):
            row = row_of.get(contact[2])
            if row is not None:
                out[row, body_of_link.get(contact[4], 0)] = True
        return out

    def step_and_read(self, targets: np.ndarray, out: SimState, contacts: np.ndarray) -> bool:
        """step_flat(targets), then read_state(out) and ground_contacts(contacts), in one compiled call
        (`step_and_read_loop`) where the step is one already (batched stable PD through the C API, contacts read
        through it); False, with nothing done, where not. As separate calls after the physics, whose work has evicted
        the callers' code from the caches, the read and the contacts cost ~12 and ~7 us at N = 1, most of it the
        calls'."""
        arguments = self.step_and_read_arguments(out, contacts)
        if arguments is None:
            return False
        before, after = arguments
        failed = step_and_read_loop(*before, np.ascontiguousarray(targets, dtype=np.float64), *after)
        if failed:
            raise self.step_error(failed)
        return True

    def step_and_read_arguments(self, out: SimState, contacts: np.ndarray) -> tuple[tuple, tuple] | None:
        """`step_and_read_loop`'s arguments before the flat targets (N, W) float64 and after them, with out and
        contacts as its outputs, for a compiled caller that runs it with more around it (mhc.env.fused_step); None
        where the step is not one compiled call."""
        if self._step_read is None:
            return None
        before, reads, contact_reads = self._step_read
        return before, (*reads, *out.arrays(), *contact_reads, contacts)

    def step_error(self, code: int) -> RuntimeError:
        """The error of a failed `step_and_read_loop` (its non-zero code)."""
        return self._no_state(code - 1) if code > 0 else self._no_contacts()

    def _step_read_arguments(self) -> tuple | None:
        """`step_and_read_loop`'s arguments around the targets and the caller's outputs, the world's own arrays (made
        once); None where the step is not one compiled call (no batched stable PD, no C API, or no contact records)."""
        if self._batched_pd is None or self._calls is None or self._calls.contacts is None:
            return None
        before, after = self._batched_pd.substep_arguments(
            self._calls, self._body_ids, self._q_cols, self._u_cols, (self._outs, self._stale_rows), self._raw,
            self._raw_fresh, self._torques, self.torque_l1, self.config.substeps)  # fmt: skip
        size, done = self._calls.contacts
        reads = (*after, self._all_rows, self._base_com, self.offsets, self._joint_kinds, self._joint_columns)
        return before, reads, (self.plane, done, size, self._row_of_id, self._body_of_link, self._contact_info)

    def save_snapshot(self, path: str) -> None:
        """Write the whole physics state, contact caches included, to a .bullet file (for exact resume)."""
        p.saveBullet(str(path), physicsClientId=self.client)

    def restore_snapshot(self, path: str) -> None:
        """Restore a save_snapshot file into this world (same humanoid count). Measured: a fresh world restored
        this way follows the saving world within 1e-9 m after 30 random-action steps; a reset from the read-back
        state alone drifts by 0.1 m, as the solver's warm-start caches differ."""
        p.restoreState(fileName=str(path), physicsClientId=self.client)
        self.state_changed()

    def close(self) -> None:
        """Disconnect the client."""
        self._calls = None  # its handle dies with the client
        p.disconnect(self.client)


@compiled_inline
def _com_offset(x, y, z, w, com):
    """The pelvis COM's offset from the pelvis frame in the world, R(q) com: com + 2w (u x com) + 2 u x (u x com),
    u = (x, y, z); PyBullet places the base, and gives its velocity, at the COM."""
    tx, ty, tz = 2.0 * (y * com[2] - z * com[1]), 2.0 * (z * com[0] - x * com[2]), 2.0 * (x * com[1] - y * com[0])
    return com[0] + w * tx + (y * tz - z * ty), com[1] + w * ty + (z * tx - x * tz), com[2] + w * tz + (x * ty - y * tx)


@compiled
def _state_from_raw(rows, base, positions, velocities, com, offsets, kinds, columns, root_pos, root_quat, lin_vel,
                    ang_vel, joint_quat, dof_vel):  # fmt: skip
    """BulletWorld.read_state's conversions of the kept raw reads (N rows) at rows into the state arrays at rows:
    the base is at the pelvis COM (com, in the pelvis frame), the state's root at the pelvis frame; a ball joint's
    quaternion as it is (kinds BALL), a hinge's angle about +y as a quaternion (kinds HINGE); other bodies'
    rotations untouched."""
    for k in range(rows.shape[0]):
        i = rows[k]
        x, y, z, w = base[i, 3], base[i, 4], base[i, 5], base[i, 6]
        cx, cy, cz = _com_offset(x, y, z, w, com)
        ox, oy, oz = base[i, 10], base[i, 11], base[i, 12]
        root_pos[i, 0] = base[i, 0] - cx - offsets[i, 0]
        root_pos[i, 1] = base[i, 1] - cy - offsets[i, 1]
        root_pos[i, 2] = base[i, 2] - cz - offsets[i, 2]
        root_quat[i, 0], root_quat[i, 1], root_quat[i, 2], root_quat[i, 3] = x, y, z, w
        ang_vel[i, 0], ang_vel[i, 1], ang_vel[i, 2] = ox, oy, oz
        # the pelvis frame's velocity: the COM's minus omega x c
        lin_vel[i, 0] = base[i, 7] - (oy * cz - oz * cy)
        lin_vel[i, 1] = base[i, 8] - (oz * cx - ox * cz)
        lin_vel[i, 2] = base[i, 9] - (ox * cy - oy * cx)
        for d in range(velocities.shape[1]):
            dof_vel[i, d] = velocities[i, d]
        for b in range(kinds.shape[0]):
            c = columns[b]
            if kinds[b] == BALL:
                for m in range(4):
                    joint_quat[i, b, m] = positions[i, c + m]
            elif kinds[b] == HINGE:
                half = positions[i, c] / 2.0
                joint_quat[i, b, 0], joint_quat[i, b, 1], joint_quat[i, b, 2], joint_quat[i, b, 3] = (
                    0.0, np.sin(half), 0.0, np.cos(half))  # fmt: skip


@compiled_after(dynamics, stable_pd, bullet_api)
def step_and_read_loop(fns, handle, bodies, q_cols, u_cols, outs, torque_mode, substeps, fresh, stale, tree, inertia,
                       kp, kd, effort, dt, base, positions, velocities, targets, torques, torque_l1, workspace, rows,
                       com, offsets, kinds, columns, root_pos, root_quat, lin_vel, ang_vel, joint_quat, dof_vel, plane,
                       done, record_size, row_of_id, body_of_link, info, contacts):  # fmt: skip
    """BulletWorld.step_and_read: stable_pd.substeps_of_arrays, then the raw state of every humanoid (rows: all of
    them) read and converted as read_state does, then ground_contacts. Returns 0; 1 + the row of a humanoid
    PyBullet gave no state of; -1 where the contact request was not answered."""
    failed = stable_pd.substeps_of_arrays(fns, handle, bodies, q_cols, u_cols, outs, torque_mode, substeps, fresh,
                                          stale, tree, inertia, kp, kd, effort, dt, base, positions, velocities,
                                          targets, torques, torque_l1, workspace)  # fmt: skip
    if failed:
        return failed
    failed = bullet_api.read_states(fns, handle, bodies, rows, q_cols, u_cols, base, positions, velocities, outs)
    if failed:
        return 1 + rows[failed - 1]
    fresh[:] = True
    _state_from_raw(rows, base, positions, velocities, com, offsets, kinds, columns, root_pos, root_quat, lin_vel,
                    ang_vel, joint_quat, dof_vel)  # fmt: skip
    contacts[:, :] = False
    if bullet_api.ground_contacts(fns, handle, plane, done, record_size, row_of_id, body_of_link, info, contacts) < 0:
        return -1
    return 0


@compiled_after(bullet_api)
def _reset_through_api(fns, handle, bodies, rows, indices, root_pos, root_quat, lin_vel, ang_vel, joint_quat,
                       dof_vel, com, offsets, kinds, columns, joints, position_slices, velocity_slices, table,
                       fresh):  # fmt: skip
    """BulletWorld.reset_many through the C API: _reset_rows into table (K, 13 + W), then bullet_api.reset_bodies of
    humanoids indices with the DoF velocities at rows; their kept raw reads marked stale. Returns reset_bodies'."""
    _reset_rows(rows, indices, root_pos, root_quat, lin_vel, ang_vel, joint_quat, com, offsets, kinds, columns, table)
    velocities = np.empty((rows.shape[0], dof_vel.shape[1]))
    bodies_of = np.empty(rows.shape[0], dtype=np.int64)
    for k in range(rows.shape[0]):
        velocities[k] = dof_vel[rows[k]]
        bodies_of[k] = bodies[indices[k]]
        fresh[indices[k]] = False
    return bullet_api.reset_bodies(fns, handle, bodies_of, table, velocities, joints, position_slices, velocity_slices)


@compiled
def _reset_rows(rows, indices, root_pos, root_quat, lin_vel, ang_vel, joint_quat, com, offsets, kinds, columns, out):
    """reset_commands' values of states at rows for humanoids at indices into out (K, 13 + W): the base (at the
    pelvis COM, com in the pelvis frame) position, orientation, velocity and angular velocity, then the flat joint
    positions (a ball joint's quaternion, kinds BALL; a hinge's twist angle about +y, kinds HINGE)."""
    for k in range(rows.shape[0]):
        r, i = rows[k], indices[k]
        x, y, z, w = root_quat[r, 0], root_quat[r, 1], root_quat[r, 2], root_quat[r, 3]
        cx, cy, cz = _com_offset(x, y, z, w, com)
        ox, oy, oz = ang_vel[r, 0], ang_vel[r, 1], ang_vel[r, 2]
        out[k, 0], out[k, 1], out[k, 2] = (root_pos[r, 0] + offsets[i, 0] + cx, root_pos[r, 1] + offsets[i, 1] + cy,
                                           root_pos[r, 2] + offsets[i, 2] + cz)  # fmt: skip
        out[k, 3], out[k, 4], out[k, 5], out[k, 6] = x, y, z, w
        out[k, 7] = lin_vel[r, 0] + (oy * cz - oz * cy)
        out[k, 8] = lin_vel[r, 1] + (oz * cx - ox * cz)
        out[k, 9] = lin_vel[r, 2] + (ox * cy - oy * cx)
        out[k, 10], out[k, 11], out[k, 12] = ox, oy, oz
        for b in range(kinds.shape[0]):
            c = 13 + columns[b]
            if kinds[b] == BALL:
                for m in range(4):
                    out[k, c + m] = joint_quat[r, b, m]
            elif kinds[b] == HINGE:
                out[k, c] = 2.0 * np.arctan2(joint_quat[r, b, 1], joint_quat[r, b, 3])


def state_from_frames(frames) -> SimState:
    """The simulator state (N, ...) held by frames (N, F) in the layout (root, DoF and their velocities), in one
    compiled pass (torch's ~20 operations took ~0.7 ms for the 32 initial states of an env's episode block); equal
    to state_from_frames_torch's to float64 rounding."""
    frames = np.ascontiguousarray(torch.as_tensor(frames).detach().cpu().numpy())
    if frames.ndim != 2 or frames.shape[1] != LAYOUT.size:
        raise ValueError(f"state_from_frames: frames {frames.shape} must be (N, {LAYOUT.size})")
    state = empty_state(frames.shape[0])
    _state_from_frames(frames, *_frame_columns(), *state.arrays())
    return state


def state_from_frames_torch(frames) -> SimState:
    """state_from_frames in torch (the reference of the compiled one)."""
    view = lambda name: LAYOUT.view(frames, name).double().numpy()
    joint_quat = dof_to_joint_quat(LAYOUT.view(frames, "dof_pos").double()).numpy()
    return SimState(
        view("root_pos"), view("root_quat"), view("root_lin_vel"), view("root_ang_vel"), joint_quat, view("dof_vel")
    )


@cache
def _frame_columns() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The layout's first column of root_pos, root_quat, root_lin_vel, root_ang_vel, dof_pos and dof_vel; each
    body's joint kind (BALL, HINGE or FIXED) and the DoF column where its angles start."""
    channels = ("root_pos", "root_quat", "root_lin_vel", "root_ang_vel", "dof_pos", "dof_vel")
    starts = np.array([LAYOUT.channel(name).start for name in channels], dtype=np.int64)
    kinds, first = np.zeros(spec.NUM_BODIES, dtype=np.int64), np.zeros(spec.NUM_BODIES, dtype=np.int64)
    for body, kind, start in dof_slots():
        kinds[body], first[body] = BALL if kind == "ball" else HINGE, start
    return starts, kinds, first


@compiled
def _state_from_frames(frames, starts, kinds, first, root_pos, root_quat, lin_vel, ang_vel, joint_quat, dof_vel):
    """state_from_frames' values of frames (N, F) into the state's arrays: a ball joint's rotation vector and a
    hinge's angle about +y as quaternions (exp_map_to_quat, quat_from_axis_angle), the other bodies the identity."""
    for i in range(frames.shape[0]):
        f = frames[i]
        for k in range(3):
            root_pos[i, k], lin_vel[i, k], ang_vel[i, k] = f[starts[0] + k], f[starts[2] + k], f[starts[3] + k]
        for k in range(4):
            root_quat[i, k] = f[starts[1] + k]
        for d in range(dof_vel.shape[1]):
            dof_vel[i, d] = f[starts[5] + d]
        for b in range(kinds.shape[0]):
            c = starts[4] + first[b]
            q = joint_quat[i, b]
            q[0], q[1], q[2], q[3] = 0.0, 0.0, 0.0, 1.0
            if kinds[b] == BALL:
                x, y, z = np.float64(f[c]), np.float64(f[c + 1]), np.float64(f[c + 2])
                angle = np.sqrt(x * x + y * y + z * z)
                scale = 0.5 - angle * angle / 48.0 if angle < 1e-4 else np.sin(angle / 2.0) / angle
                q[0], q[1], q[2], q[3] = x * scale, y * scale, z * scale, np.cos(angle / 2.0)
            elif kinds[b] == HINGE:
                half = np.float64(f[c]) / 2.0
                q[1], q[3] = np.sin(half), np.cos(half)


def state_tensors(state: SimState) -> tuple[torch.Tensor, ...]:
    """The arrays of a SimState as float32 tensors, in SimState's field order."""
    return tuple(torch.from_numpy(np.ascontiguousarray(getattr(state, f.name))).float() for f in fields(SimState))


def frames_from_tensors(root_pos, root_quat, root_lin_vel, root_ang_vel, joint_quat, dof_vel) -> torch.Tensor:
    """Frames (N, F) in the layout from a simulator state's tensors, every derived channel by batched FK."""
    velocities = {"root_lin_vel": root_lin_vel, "root_ang_vel": root_ang_vel, "dof_vel": dof_vel}
    return compute_frames(root_pos, root_quat, joint_quat_to_dof(joint_quat), 30.0, velocities)


def frames_from_state(state: SimState) -> torch.Tensor:
    """Frames (N, F) in the layout from a simulator state, every derived channel by batched FK in torch."""
    return frames_from_tensors(*state_tensors(state))
