"""Mass matrices and bias forces of many humanoids, as PyBullet's stable PD computes them, in one compiled call.

PyBullet's STABLE_PD_CONTROL solves each humanoid's dynamics inside every call: ~40-48 us a humanoid, about half
the env's physics (benchmarks/bench_env_parts.py). This module computes the same M and C for all humanoids of a
world in one numba-compiled loop, so that mhc.sim.stable_pd can send its torques as TORQUE_CONTROL.

Coordinates (PyBullet's flags=1 layout without the ball joints' padding): D = 6 + 28 generalised velocities, the
base COM's linear then angular velocity (world frame), then each actuated joint in link order, a ball joint's
angular velocity in its child frame. Spatial vectors are (angular; linear) in world axes about the base COM's
current position. Raw state as BulletWorld reads it: base (13,) = COM position, quaternion xyzw, COM linear and
angular velocity; joint positions (W,) = the actuated joints in order, a ball joint's quaternion, a hinge's angle;
DoF velocities (28,).

The algorithm: composite rigid bodies for M (each velocity's column pushes on the composite inertia of the body it
moves and everything below) and recursive Newton-Euler with zero joint accelerations for C.

Two ways PyBullet's M and C depart from rigid-body dynamics, both reproduced (found in stop 20, docs/architecture.md;
tests/sim/test_stable_pd.py checks M and C against PyBullet's calculateMassMatrix and calculateInverseDynamics):
- its rotational inertias are not the link inertias the simulation uses: they are fitted here, once per model,
  from PyBullet's own mass matrices at a few poses (for bodies welded to their parent the fit is not unique, M is);
- its bias forces take the base's velocity-product term as v x (R omega), R the base orientation, where rigid-body
  dynamics has v x omega.

Why numba: the same algorithm as torch ops (batched over humanoids, torch.compile'd) ran 0.66-1.3 ms a substep at
N = 64, a quarter of it in the kernels and most of the rest allocating and freeing its ~1,000 intermediate
buffers, and took 35-116 s to compile; as plain loops it allocates nothing per humanoid (0.37 ms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from mhc.jit import BALL, FIXED, HINGE, compiled, compiled_inline

_KIND = {p.JOINT_SPHERICAL: BALL, p.JOINT_REVOLUTE: HINGE}
GRAVITY = 9.81
_INERTIA_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


@dataclass(frozen=True)
class BodyTree:
    """One humanoid's body tree as PyBullet holds it (the same for every humanoid of a world), as arrays for the
    compiled kernels. Body b is link b - 1; body 0 is the base. Velocity columns: 6 for the base, then 3 per ball
    joint, 1 per hinge, in link order."""

    parent: np.ndarray  # (L,) int: each link's parent body
    kind: np.ndarray  # (L,) int: FIXED, BALL or HINGE
    pos_col: np.ndarray  # (L,) int: where the link's joint position starts in the raw positions
    vel_col: np.ndarray  # (L,) int: where its velocities start among the D generalised velocities
    joint_pos: np.ndarray  # (L, 3): joint frame in the parent's COM frame
    joint_rot: np.ndarray  # (L, 3, 3)
    axis: np.ndarray  # (L, 3): a hinge's axis in the link frame
    com_pos: np.ndarray  # (B, 3): COM frame in the link frame
    com_rot: np.ndarray  # (B, 3, 3)
    mass: np.ndarray  # (B,)
    owner: np.ndarray  # (D,) int: the body each generalised velocity moves
    inertia_diagonal: np.ndarray  # (B, 3): the simulation's inertias (not the stable PD's: see fitted_inertia)
    velocity_parent: np.ndarray  # (D,) int: the velocity before each one on its branch of the tree (-1: none)

    @property
    def num_velocities(self) -> int:
        return len(self.owner)

    @property
    def position_width(self) -> int:
        return int(sum(4 if k == BALL else 1 if k == HINGE else 0 for k in self.kind))

    @classmethod
    def of(cls, client: int, body: int) -> BodyTree:
        """The tree of PyBullet body `body` (links must follow their parents: URDF_MAINTAIN_LINK_ORDER)."""
        count = p.getNumJoints(body, physicsClientId=client)
        info = [p.getJointInfo(body, j, physicsClientId=client) for j in range(count)]
        dynamics = [p.getDynamicsInfo(body, j, physicsClientId=client) for j in range(-1, count)]
        parent = np.array([i[16] + 1 for i in info])
        if np.any(parent > np.arange(count)):
            raise ValueError("humanoid links must come after their parents (load with URDF_MAINTAIN_LINK_ORDER)")
        kind = np.array([_KIND.get(i[2], FIXED) for i in info])
        widths = np.where(kind == BALL, 3, np.where(kind == HINGE, 1, 0))
        pos_widths = np.where(kind == BALL, 4, widths)
        owner = np.concatenate([np.zeros(6, dtype=np.int64), np.repeat(np.arange(1, count + 1), widths)])
        matrix = lambda quats: np.array([p.getMatrixFromQuaternion(q) for q in quats]).reshape(-1, 3, 3)
        vel_col = 6 + np.concatenate([[0], np.cumsum(widths)[:-1]])
        return cls(
            parent=parent, kind=kind, pos_col=np.concatenate([[0], np.cumsum(pos_widths)[:-1]]), vel_col=vel_col,
            joint_pos=np.array([i[14] for i in info]), joint_rot=matrix([i[15] for i in info]),
            axis=np.array([i[13] for i in info]), com_pos=np.array([d[3] for d in dynamics]),
            com_rot=matrix([d[4] for d in dynamics]), mass=np.array([d[0] for d in dynamics]), owner=owner,
            inertia_diagonal=np.array([d[2] for d in dynamics]),
            velocity_parent=_velocity_parents(parent, widths, vel_col),
        )  # fmt: skip

    def arrays(self) -> tuple:
        """The fields, in order, as the kernels take them."""
        return (self.parent, self.kind, self.pos_col, self.vel_col, self.joint_pos, self.joint_rot, self.axis,
                self.com_pos, self.com_rot, self.mass, self.owner, self.velocity_parent)  # fmt: skip


def _velocity_parents(parent: np.ndarray, widths: np.ndarray, vel_col: np.ndarray) -> np.ndarray:
    """Each generalised velocity's predecessor on its branch: the one before it in its joint, else the last one of
    the nearest ancestor body that has a joint (the base's six form a chain). M is nonzero only between a velocity
    and its predecessors, so it factors without fill-in along these (mhc.sim.stable_pd)."""
    out = [-1, 0, 1, 2, 3, 4]
    for link, width in enumerate(widths):
        if not width:
            continue
        up = parent[link]
        while up and not widths[up - 1]:
            up = parent[up - 1]
        out.append(5 if up == 0 else vel_col[up - 1] + widths[up - 1] - 1)
        out += [vel_col[link] + i for i in range(width - 1)]
    return np.array(out)


# -- small dense helpers on preallocated arrays (the kernels allocate nothing per humanoid) -----------------------


@compiled_inline
def _quat_matrix(x, y, z, w, out):
    out[0, 0], out[0, 1], out[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    out[1, 0], out[1, 1], out[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    out[2, 0], out[2, 1], out[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)


@compiled_inline
def _axis_angle_matrix(axis, angle, out):
    s, c = np.sin(angle), np.cos(angle)
    x, y, z = axis[0], axis[1], axis[2]
    t = 1.0 - c
    out[0, 0], out[0, 1], out[0, 2] = c + t * x * x, t * x * y - s * z, t * x * z + s * y
    out[1, 0], out[1, 1], out[1, 2] = t * x * y + s * z, c + t * y * y, t * y * z - s * x
    out[2, 0], out[2, 1], out[2, 2] = t * x * z - s * y, t * y * z + s * x, c + t * z * z


@compiled_inline
def _matmul(a, b, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@compiled_inline
def _matvec(m, v, out):
    """out = m v."""
    for i in range(3):
        out[i] = m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2]


@compiled_inline
def _matvec_add(m, v, base, out):
    """out = base + m v."""
    for i in range(3):
        out[i] = base[i] + m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2]


@compiled_inline
def _cross_add(a, b, out, sign):
    """out += sign (a x b)."""
    out[0] += sign * (a[1] * b[2] - a[2] * b[1])
    out[1] += sign * (a[2] * b[0] - a[0] * b[2])
    out[2] += sign * (a[0] * b[1] - a[1] * b[0])


@compiled_inline
def _inertia_times(rot, h, m, w, u, out):
    """The spatial inertia (rot, first moment h, mass m) applied to the motion (w; u): (rot w + h x u; m u - h x w)."""
    _matvec(rot, w, out[:3])
    _cross_add(h, u, out[:3], 1.0)
    for i in range(3):
        out[3 + i] = m * u[i]
    _cross_add(h, w, out[3:], -1.0)


class Workspace:
    """Scratch arrays for one humanoid's dynamics, reused across humanoids and calls."""

    def __init__(self, tree: BodyTree):
        bodies, links, d = len(tree.mass), len(tree.parent), tree.num_velocities
        self.arrays = (
            np.empty((bodies, 3, 3)), np.empty((bodies, 3)), np.empty((links, 3)), np.empty((links, 3, 3)),
            np.empty((d, 6)), np.empty((bodies, 3)), np.empty((bodies, 3, 3)), np.empty(bodies),
            np.empty((bodies, 6)), np.empty((bodies, 6)), np.empty((bodies, 6)), np.empty((3, 3)), np.empty(6),
        )  # fmt: skip


@compiled
def dynamics_into(parent, kind, pos_col, vel_col, joint_pos, joint_rot, axis, com_pos, com_rot, mass, owner, before,
                  inertia, base, positions, velocity, mass_out, bias_out,
                  com_r, com_p, jpos, link_r, s, h, rot, mass_c, vel, acc, force, tmp, f6):  # fmt: skip
    """M (D, D) and C (D,) of one humanoid into mass_out, bias_out; velocity (D,) = base linear, angular, DoFs;
    before: BodyTree.velocity_parent. Only M's nonzeros are written, between each velocity and those before it on
    its branch: the rest of mass_out is left as it was (zero, as the caller allocates it)."""
    links, bodies, d = parent.shape[0], mass.shape[0], owner.shape[0]
    # frames: COM rotations and positions (about the base COM), joint positions and link rotations
    _quat_matrix(base[3], base[4], base[5], base[6], com_r[0])
    com_p[0, :] = 0.0
    for link in range(links):
        b, up = link + 1, parent[link]
        _matmul(com_r[up], joint_rot[link], tmp)
        _matvec_add(com_r[up], joint_pos[link], com_p[up], jpos[link])
        if kind[link] == FIXED:
            link_r[link, :, :] = tmp
        else:
            c = pos_col[link]
            if kind[link] == BALL:
                _quat_matrix(positions[c], positions[c + 1], positions[c + 2], positions[c + 3], com_r[b])
            else:
                _axis_angle_matrix(axis[link], positions[c], com_r[b])
            _matmul(tmp, com_r[b], link_r[link])
        _matmul(link_r[link], com_rot[b], com_r[b])
        _matvec_add(link_r[link], com_pos[b], jpos[link], com_p[b])
    # motion columns
    s[:, :] = 0.0
    for i in range(3):
        s[i, 3 + i] = 1.0  # base linear velocity
        s[3 + i, i] = 1.0  # base angular velocity, about the base COM
    for link in range(links):
        if kind[link] == FIXED:
            continue
        k = vel_col[link]
        for i in range(3 if kind[link] == BALL else 1):
            if kind[link] == BALL:
                for x in range(3):
                    s[k + i, x] = link_r[link, x, i]  # the child frame's axes
            else:
                _matvec(link_r[link], axis[link], s[k, :3])
            _cross_add(jpos[link], s[k + i, :3], s[k + i, 3:], 1.0)
    # body inertias about the base COM: first moments m c and rotational parts R I R^T + m (|c|^2 - c c^T)
    for b in range(bodies):
        m, c = mass[b], com_p[b]
        _matmul(com_r[b], inertia[b], tmp)
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        for i in range(3):
            h[b, i] = m * c[i]
            for j in range(3):
                rot[b, i, j] = (tmp[i, 0] * com_r[b, j, 0] + tmp[i, 1] * com_r[b, j, 1] + tmp[i, 2] * com_r[b, j, 2]
                                + m * ((cc if i == j else 0.0) - c[i] * c[j]))  # fmt: skip
    _bias(parent, kind, vel_col, mass, owner, s, h, rot, com_r[0], velocity, vel, acc, force, f6, bias_out)
    # composite inertias, leaves first
    mass_c[:] = mass
    for b in range(bodies - 1, 0, -1):
        up = parent[b - 1]
        mass_c[up] += mass_c[b]
        h[up] += h[b]
        rot[up] += rot[b]
    for k in range(d):
        o = owner[k]
        _inertia_times(rot[o], h[o], mass_c[o], s[k, :3], s[k, 3:], f6)
        j = k  # k and the velocities before it on its branch: 310 (j, k) of the 595 with j <= k
        while j >= 0:
            value = 0.0
            for x in range(6):
                value += s[j, x] * f6[x]
            mass_out[j, k] = value
            mass_out[k, j] = value
            j = before[j]


@compiled
def _bias(parent, kind, vel_col, mass, owner, s, h, rot, base_rot, velocity, vel, acc, force, f6, bias_out):
    """C: recursive Newton-Euler at zero joint accelerations, gravity as an upward acceleration of the base;
    base_rot: the base's world rotation (3, 3)."""
    links, bodies, d = parent.shape[0], mass.shape[0], owner.shape[0]
    vel[0, :3], vel[0, 3:] = velocity[3:6], velocity[0:3]
    acc[0, :] = 0.0
    acc[0, 5] = GRAVITY
    # PyBullet's base term: v x (R omega), R the base orientation (see the module docstring)
    r_omega, joint = f6[:3], f6  # f6: scratch until the forces
    _matvec(base_rot, velocity[3:6], r_omega)
    _cross_add(velocity[0:3], r_omega, acc[0, 3:], 1.0)
    for link in range(links):
        b, up = link + 1, parent[link]
        vel[b, :], acc[b, :] = vel[up], acc[up]
        if kind[link] == FIXED:
            continue
        k = vel_col[link]
        joint[:] = 0.0
        for i in range(3 if kind[link] == BALL else 1):
            for x6 in range(6):
                joint[x6] += s[k + i, x6] * velocity[k + i]
        for x6 in range(6):
            vel[b, x6] += joint[x6]
        # the joint's columns are fixed in the child body: d/dt s = V_child x s
        _cross_add(vel[b, :3], joint[:3], acc[b, :3], 1.0)
        _cross_add(vel[b, :3], joint[3:], acc[b, 3:], 1.0)
        _cross_add(vel[b, 3:], joint[:3], acc[b, 3:], 1.0)
    for b in range(bodies):
        _inertia_times(rot[b], h[b], mass[b], vel[b, :3], vel[b, 3:], f6)  # momentum
        _inertia_times(rot[b], h[b], mass[b], acc[b, :3], acc[b, 3:], force[b])
        _cross_add(vel[b, :3], f6[:3], force[b, :3], 1.0)
        _cross_add(vel[b, 3:], f6[3:], force[b, :3], 1.0)
        _cross_add(vel[b, :3], f6[3:], force[b, 3:], 1.0)
    for b in range(bodies - 1, 0, -1):
        force[parent[b - 1]] += force[b]
    for k in range(d):
        value = 0.0
        for x6 in range(6):
            value += s[k, x6] * force[owner[k], x6]
        bias_out[k] = value


@compiled
def _dynamics_many(parent, kind, pos_col, vel_col, joint_pos, joint_rot, axis, com_pos, com_rot, mass, owner, before,
                   inertia, base, positions, dof_vel, mass_out, bias_out, *work):  # fmt: skip
    d = owner.shape[0]
    velocity = np.empty(d)
    for n in range(base.shape[0]):
        velocity[:6] = base[n, 7:13]
        velocity[6:] = dof_vel[n]
        dynamics_into(parent, kind, pos_col, vel_col, joint_pos, joint_rot, axis, com_pos, com_rot, mass, owner,
                      before, inertia[n % inertia.shape[0]], base[n], positions[n], velocity, mass_out[n],
                      bias_out[n], *work)  # fmt: skip


def mass_and_bias(tree: BodyTree, inertia: np.ndarray, base: np.ndarray, positions: np.ndarray, dof_vel: np.ndarray,
                  workspace: Workspace | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """M (N, D, D) and C (N, D) of N humanoids at raw states (N, 13), (N, W), (N, 28), with rotational inertias
    (K, B, 3, 3) in the COM frames (humanoid n takes inertias n mod K)."""
    n, d = base.shape[0], tree.num_velocities
    mass, bias = np.zeros((n, d, d)), np.empty((n, d))  # M's zeros are not written
    work = (workspace or Workspace(tree)).arrays
    _dynamics_many(*tree.arrays(), *_contiguous(inertia, base, positions, dof_vel), mass, bias, *work)
    return mass, bias


def _contiguous(*arrays):
    return tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays)


# -- PyBullet's own M and C, and the inertia fit ----------------------------------------------------------------


def pybullet_generalised(tree: BodyTree, base: np.ndarray, positions: np.ndarray, dof_vel: np.ndarray):
    """One humanoid's q and v in PyBullet's flags=1 layout (a ball joint's velocity padded with a 0)."""
    q, v = [*base[:7]], [*base[7:13], 0.0]
    for link, kind in enumerate(tree.kind):
        c, k = tree.pos_col[link], tree.vel_col[link] - 6
        if kind == BALL:
            q += positions[c : c + 4].tolist()
            v += [*dof_vel[k : k + 3].tolist(), 0.0]
        elif kind == HINGE:
            q.append(float(positions[c]))
            v.append(float(dof_vel[k]))
    return q, v


def pybullet_mass_and_bias(client: int, body: int, tree: BodyTree, base, positions, dof_vel):
    """PyBullet's flags=1 M (D, D) and C (D,) of one humanoid, its ball joints' padding rows dropped."""
    keep, column = list(range(6)), 7
    for kind in tree.kind:
        width = {BALL: 4, HINGE: 1}.get(int(kind), 0)
        keep += list(range(column, column + min(width, 3)))
        column += width
    q, v = pybullet_generalised(tree, base, positions, dof_vel)
    mass = np.array(p.calculateMassMatrix(body, q, flags=1, physicsClientId=client))[keep][:, keep]
    bias = np.array(p.calculateInverseDynamics(body, q, v, [0.0] * len(v), flags=1, physicsClientId=client))[keep]
    return mass, bias


def random_states(tree: BodyTree, count: int, seed: int, speed: float = 0.0):
    """Raw states (count, 13), (count, W), (count, 28): random base and joint rotations (hinges within [-2, 0]
    rad), base positions within 1 m, and velocities of the given scale."""
    rng = np.random.default_rng(seed)
    base = np.zeros((count, 13))
    base[:, :3] = rng.uniform(-1.0, 1.0, (count, 3))
    base[:, 3:7] = rng.normal(size=(count, 4))
    base[:, 3:7] /= np.linalg.norm(base[:, 3:7], axis=1, keepdims=True)
    base[:, 7:13] = speed * rng.normal(size=(count, 6))
    positions = np.zeros((count, tree.position_width))
    for link, kind in enumerate(tree.kind):
        c = tree.pos_col[link]
        if kind == BALL:
            quat = rng.normal(size=(count, 4))
            positions[:, c : c + 4] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        elif kind == HINGE:
            positions[:, c] = rng.uniform(-2.0, 0.0, count)
    return base, positions, speed * rng.normal(size=(count, tree.num_velocities - 6))


_FITTED: dict[bytes, np.ndarray] = {}


def fitted_inertia(client: int, body: int, tree: BodyTree, poses: int = 3) -> np.ndarray:
    """The rotational inertias (1, B, 3, 3) in each body's COM frame that make our M equal PyBullet's flags=1 mass
    matrix: least squares (minimum norm) over `poses` random poses. M is affine in them, so one solve fits it
    wherever PyBullet's M is rigid-body dynamics with some inertias. Cached per model (masses and frames)."""
    key = np.concatenate(
        [tree.mass, tree.com_pos.ravel(), tree.joint_pos.ravel(), tree.inertia_diagonal.ravel()]
    ).tobytes()
    if key in _FITTED:
        return _FITTED[key]
    bodies = len(tree.mass)
    basis = np.zeros((len(_INERTIA_PAIRS) * bodies, bodies, 3, 3))
    for k, (b, (i, j)) in enumerate((b, pair) for b in range(bodies) for pair in _INERTIA_PAIRS):
        basis[k, b, i, j] = basis[k, b, j, i] = 1.0
    rows, rhs = [], []
    base, positions, dof_vel = random_states(tree, poses, seed=0)
    for pose in range(poses):
        state = base[pose : pose + 1], positions[pose : pose + 1], dof_vel[pose : pose + 1]
        plain = mass_and_bias(tree, np.zeros((1, bodies, 3, 3)), *state)[0][0]
        many = tuple(np.repeat(x, len(basis), 0) for x in state)
        rows.append((mass_and_bias(tree, basis, *many)[0] - plain).reshape(len(basis), -1).T)
        rhs.append((pybullet_mass_and_bias(client, body, tree, *(x[0] for x in state))[0] - plain).ravel())
    values = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)[0]
    _FITTED[key] = np.tensordot(values, basis, axes=1)[None]
    return _FITTED[key]
