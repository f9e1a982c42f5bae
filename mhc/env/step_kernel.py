"""The compiled env's post-physics work in one numba loop: the same values as mhc.env.vec_env.after_physics
(without the observations, which mhc.env.observation_kernel computes).

Per env, from the simulator's state: the frame in the layout (DoF positions from the joint rotations and back, FK
down the body tree, the heading, every channel of mhc.motion.compute_frames), blow-ups (the frame replaced by the
directive's where one is found, as after_physics does), the tracking cascade of mhc.rewards under the mask, the
energy, the reward without style and the falls of mhc.env.termination. The geometry is computed in float64 and
each frame stored in float32; the rewards are computed from the stored frame, as torch computes them.

Why: torch.compile ran this as one inductor kernel of ~150 loops over intermediate buffers, ~0.45 ms at N = 64
with warm caches and more inside a step, behind ~0.1 ms of guards and wrappers; it also took ~7 s (~50 s the
first time) to compile.
"""

from __future__ import annotations

import numpy as np
import torch

from mhc.env import termination
from mhc.humanoid import spec
from mhc.jit import BALL, FIXED, HINGE, compiled, compiled_inline
from mhc.kinematics import dof_slots
from mhc.layout import LAYOUT
from mhc.rewards import GATE

EPS = 1e-9  # mhc.rotations' clamp of norms
_CHANNELS = ("root_pos", "root_quat", "root_rot6d", "root_lin_vel", "root_ang_vel", "root_heading", "dof_pos",
             "dof_vel", "joint_rot6d", "local_pos", "global_pos", "global_rot6d")  # fmt: skip
# the columns of the float outputs, in order
FLOATS = ("reward", "tracking", "r_height", "r_orientation", "r_velocity", "r_joints", "energy", "torque_l1")


def _tables() -> tuple[np.ndarray, ...]:
    """(parents, offsets, joint kind and first DoF of each body, channel starts in _CHANNELS order, feet, limits:
    gate, near ground, lying root, root drop, max DoF speed, max root speed)."""
    kind, first = np.zeros(spec.NUM_BODIES, np.int64), np.zeros(spec.NUM_BODIES, np.int64)
    for body, joint_kind, start in dof_slots():
        kind[body], first[body] = (BALL if joint_kind == "ball" else HINGE), start
    if spec.HINGE_AXIS != (0.0, 1.0, 0.0):
        raise ValueError(f"the step kernel turns hinges about +y, the spec's axis is {spec.HINGE_AXIS}")
    t = termination
    limits = [GATE, t.NEAR_GROUND, t.LYING_ROOT, t.ROOT_DROP, t.MAX_DOF_SPEED, t.MAX_ROOT_SPEED]
    return (np.asarray(spec.PARENTS, np.int64), np.asarray(spec.OFFSETS, np.float64), kind, first,
            np.asarray([LAYOUT.channel(name).start for name in _CHANNELS], np.int64), t.FEET.numpy().astype(np.int64),
            np.asarray(limits, np.float64))  # fmt: skip


TABLES = _tables()


@compiled_inline
def _quat_mul(ax, ay, az, aw, bx, by, bz, bw):
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)  # fmt: skip


@compiled_inline
def _rotate(x, y, z, w, vx, vy, vz):
    """v + 2w (u x v) + 2 u x (u x v), u = (x, y, z)."""
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)


@compiled_inline
def _rot6d_into(x, y, z, w, out, c):
    """The first two columns of the rotation matrix of (x, y, z, w) into out[c : c + 6]."""
    out[c], out[c + 1], out[c + 2] = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)
    out[c + 3], out[c + 4], out[c + 5] = 2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)


@compiled_inline
def _gram_schmidt(r, c):
    """The orthonormal frame (a, b, a x b) of the 6D rotation r[c : c + 6], as 9 values."""
    norm = max(np.sqrt(r[c] ** 2 + r[c + 1] ** 2 + r[c + 2] ** 2), EPS)
    a0, a1, a2 = r[c] / norm, r[c + 1] / norm, r[c + 2] / norm
    dot = a0 * r[c + 3] + a1 * r[c + 4] + a2 * r[c + 5]
    b0, b1, b2 = r[c + 3] - dot * a0, r[c + 4] - dot * a1, r[c + 5] - dot * a2
    norm = max(np.sqrt(b0 * b0 + b1 * b1 + b2 * b2), EPS)
    b0, b1, b2 = b0 / norm, b1 / norm, b2 / norm
    return a0, a1, a2, b0, b1, b2, a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@compiled_inline
def _rot6d_angle(sim, tgt, c):
    """The angle between the 6D rotations sim[c : c + 6] and tgt[c : c + 6] (rewards._angle_between_rot6d)."""
    p = _gram_schmidt(sim, c)
    q = _gram_schmidt(tgt, c)
    total = 0.0
    for k in range(9):
        total += p[k] * q[k]
    return np.arccos(min(max((total - 1.0) / 2.0, -1.0), 1.0))


@compiled_inline
def _frame_into(i, root_pos, root_quat, lin_vel, ang_vel, joint_quat, dof_vel, parents, offsets, kind, first, ch,
                pos, rot, out):  # fmt: skip
    """Env i's frame in the layout into out (F,) (mhc.motion.compute_frames of its state); pos (J, 3) and rot
    (J, 4) are scratch."""
    c_pos, c_quat, c_rot6d, c_lin, c_ang, c_heading, c_dof, c_dof_vel, c_joint, c_local, c_global, c_grot = (
        ch[0], ch[1], ch[2], ch[3], ch[4], ch[5], ch[6], ch[7], ch[8], ch[9], ch[10], ch[11])  # fmt: skip
    f64 = np.float64  # the inputs are float32: numba would compute in float32 from them
    qx, qy, qz, qw = f64(root_quat[i, 0]), f64(root_quat[i, 1]), f64(root_quat[i, 2]), f64(root_quat[i, 3])
    px, py, pz = f64(root_pos[i, 0]), f64(root_pos[i, 1]), f64(root_pos[i, 2])
    yaw = np.arctan2(2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qy * qy + qz * qz))
    hz, hw = -np.sin(yaw / 2.0), np.cos(yaw / 2.0)  # the heading's inverse, about +z
    for k in range(3):
        out[c_pos + k], out[c_lin + k], out[c_ang + k] = root_pos[i, k], lin_vel[i, k], ang_vel[i, k]
    for k in range(4):
        out[c_quat + k] = root_quat[i, k]
    for k in range(dof_vel.shape[1]):
        out[c_dof_vel + k] = dof_vel[i, k]
    _rot6d_into(qx, qy, qz, qw, out, c_rot6d)
    out[c_heading], out[c_heading + 1] = np.cos(yaw), np.sin(yaw)
    pos[0, 0], pos[0, 1], pos[0, 2] = px, py, pz
    rot[0, 0], rot[0, 1], rot[0, 2], rot[0, 3] = qx, qy, qz, qw
    lx, ly, lz, lw = _quat_mul(0.0, 0.0, hz, hw, qx, qy, qz, qw)  # the pelvis: relative to the heading
    for j in range(parents.shape[0]):
        if j > 0:
            # the DoF of the body's joint from its rotation, and the rotation back from them (as compute_frames)
            jx, jy, jz, jw = (
                f64(joint_quat[i, j, 0]),
                f64(joint_quat[i, j, 1]),
                f64(joint_quat[i, j, 2]),
                f64(joint_quat[i, j, 3]),
            )
            d = c_dof + first[j]
            if kind[j] == BALL:
                if jw < 0.0:
                    jx, jy, jz, jw = -jx, -jy, -jz, -jw
                sin_half = np.sqrt(jx * jx + jy * jy + jz * jz)
                if sin_half < 1e-6:
                    scale = 2.0 / max(jw, EPS)
                else:
                    scale = 2.0 * np.arctan2(sin_half, jw) / max(sin_half, EPS)
                v0, v1, v2 = np.float32(jx * scale), np.float32(jy * scale), np.float32(jz * scale)
                out[d], out[d + 1], out[d + 2] = v0, v1, v2
                v0, v1, v2 = (
                    f64(out[d]),
                    f64(out[d + 1]),
                    f64(out[d + 2]),
                )  # the stored (float32) DoF, as torch has them
                angle = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                s = 0.5 - angle * angle / 48.0 if angle < 1e-4 else np.sin(angle / 2.0) / angle
                lx, ly, lz, lw = v0 * s, v1 * s, v2 * s, np.cos(angle / 2.0)
            elif kind[j] == HINGE:
                angle = 2.0 * np.arctan2(jy, jw)
                out[d] = np.float32(np.mod(angle + np.pi, 2.0 * np.pi) - np.pi)
                half = f64(out[d]) / 2.0
                lx, ly, lz, lw = 0.0, np.sin(half), 0.0, np.cos(half)
            else:
                lx, ly, lz, lw = 0.0, 0.0, 0.0, 1.0
            parent = parents[j]
            ax, ay, az, aw = rot[parent, 0], rot[parent, 1], rot[parent, 2], rot[parent, 3]
            sx, sy, sz = _rotate(ax, ay, az, aw, offsets[j, 0], offsets[j, 1], offsets[j, 2])
            pos[j, 0], pos[j, 1], pos[j, 2] = pos[parent, 0] + sx, pos[parent, 1] + sy, pos[parent, 2] + sz
            if kind[j] == FIXED:  # the hands: the parent's rotation
                rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3] = ax, ay, az, aw
            else:
                rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3] = _quat_mul(ax, ay, az, aw, lx, ly, lz, lw)
        _rot6d_into(lx, ly, lz, lw, out, c_joint + 6 * j)
        _rot6d_into(rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3], out, c_grot + 6 * j)
        rx, ry, rz = _rotate(0.0, 0.0, hz, hw, pos[j, 0] - px, pos[j, 1] - py, pos[j, 2] - pz)
        out[c_local + 3 * j], out[c_local + 3 * j + 1], out[c_local + 3 * j + 2] = rx, ry, rz
        out[c_global + 3 * j], out[c_global + 3 * j + 1], out[c_global + 3 * j + 2] = pos[j, 0], pos[j, 1], pos[j, 2]


@compiled_inline
def _blown_up(frame, ch, limits):
    """A non-finite frame, or speeds no human body reaches (termination.detect_blowup)."""
    for k in range(frame.shape[0]):
        if not np.isfinite(frame[k]):
            return True
    c_lin, c_dof_vel, c_joint = ch[3], ch[7], ch[8]
    for k in range(c_dof_vel, c_joint):
        if abs(frame[k]) > limits[4]:
            return True
    speed = np.sqrt(frame[c_lin] ** 2 + frame[c_lin + 1] ** 2 + frame[c_lin + 2] ** 2)
    return speed > limits[5]


@compiled_inline
def _any(given, a, b):
    for k in range(a, b):
        if given[k]:
            return True
    return False


@compiled_inline
def _distance(sim, tgt, c):
    return np.sqrt((sim[c] - tgt[c]) ** 2 + (sim[c + 1] - tgt[c + 1]) ** 2 + (sim[c + 2] - tgt[c + 2]) ** 2)


@compiled_inline
def _tracking(sim, tgt, given, ch, bodies, gate, terms):
    """The tracking cascade (rewards.compute_tracking_reward) into terms[0:4]; tgt: the directive frame with its
    masked values replaced by the simulated ones, as there (they add no error)."""
    c_pos, c_quat, c_lin, c_heading, c_joint, c_local, c_global = ch[0], ch[1], ch[3], ch[5], ch[8], ch[9], ch[10]
    r_h = np.exp(-8.0 * (1.0 if given[c_pos + 2] else 0.0) * abs(sim[c_pos + 2] - tgt[c_pos + 2]))
    quat_sel, head_sel = _any(given, c_quat, c_quat + 4), _any(given, c_heading, c_heading + 2)
    d_o = 0.0
    if quat_sel:
        w = _quat_mul(sim[c_quat], sim[c_quat + 1], sim[c_quat + 2], sim[c_quat + 3], -tgt[c_quat], -tgt[c_quat + 1],
                      -tgt[c_quat + 2], tgt[c_quat + 3])[3]  # fmt: skip
        d_o = 2.0 * np.arccos(min(abs(w), 1.0))
    elif head_sel:
        s0, s1, t0, t1 = sim[c_heading], sim[c_heading + 1], tgt[c_heading], tgt[c_heading + 1]
        d_o = abs(np.arctan2(s0 * t1 - s1 * t0, s0 * t0 + s1 * t1))
    r_o = (1.0 if r_h > gate else 0.0) * np.exp(-(1.0 if quat_sel or head_sel else 0.0) * d_o)
    d_v = _distance(sim, tgt, c_lin)
    r_v = (1.0 if r_o > gate else 0.0) * np.exp(-(1.0 if _any(given, c_lin, c_lin + 3) else 0.0) * d_v)
    count, summed = 0.0, 0.0
    for j in range(bodies):  # per body, the first selected of global_pos, local_pos, joint_rot6d
        if _any(given, c_global + 3 * j, c_global + 3 * j + 3):
            delta = _distance(sim, tgt, c_global + 3 * j)
        elif _any(given, c_local + 3 * j, c_local + 3 * j + 3):
            delta = _distance(sim, tgt, c_local + 3 * j)
        elif _any(given, c_joint + 6 * j, c_joint + 6 * j + 6):
            delta = _rot6d_angle(sim, tgt, c_joint + 6 * j)
        else:
            continue
        count += 1.0
        summed += np.exp(-40.0 * delta)
    r_l = (1.0 if r_v > gate else 0.0) * (summed / count if count > 0.0 else 1.0)
    terms[0], terms[1], terms[2], terms[3] = r_h, r_o, r_v, r_l


@compiled_inline
def _fall(sim, raw, given, contacts, i, ch, feet, limits):
    """termination.detect_fall of one env."""
    c_pos, c_global = ch[0], ch[10]
    height_given = given[c_pos + 2]
    target_height = raw[c_pos + 2] if height_given else 1.0
    lying = height_given and target_height < limits[2]
    bad_contact = False
    for j in range(contacts.shape[1]):
        if contacts[i, j] and j != feet[0] and j != feet[1]:
            low = given[c_global + 3 * j + 2] and raw[c_global + 3 * j + 2] < limits[1]
            bad_contact = bad_contact or not low
    dropped = height_given and sim[c_pos + 2] < target_height - limits[3]
    return (bad_contact and not lying) or dropped


@compiled
def after_physics_loop(root_pos, root_quat, lin_vel, ang_vel, joint_quat, dof_vel, contacts, directive, mask, t,
                       action, prev_action, terminate_on_fall, torque, parents, offsets, kind, first, ch, feet, limits,
                       tick, frames, floats, flags):  # fmt: skip
    """Every env's frame into frames (N, F), its FLOATS into floats (8, N), fall and blow-up into flags (2, N) (rows:
    one view a term), each env's t advanced by one first where tick; returns the first env whose time is outside its
    directive (nothing written for it or after it: numba does not check bounds), -1 when none is."""
    n, bodies = root_pos.shape[0], parents.shape[0]
    pos, rot, terms = np.empty((bodies, 3)), np.empty((bodies, 4)), np.empty(4)
    sim, tgt = np.empty(frames.shape[1]), np.empty(frames.shape[1])  # float64 copies the rewards read
    for i in range(n):
        t[i] += tick
        if t[i] < 0 or t[i] >= directive.shape[1]:
            return i
        out, raw, given = frames[i], directive[i, t[i]], mask[i, t[i]]
        _frame_into(i, root_pos, root_quat, lin_vel, ang_vel, joint_quat, dof_vel, parents, offsets, kind, first, ch,
                    pos, rot, out)  # fmt: skip
        invalid = _blown_up(out, ch, limits)
        if invalid:  # keep NaN out of everything below, as after_physics does
            out[:] = raw
        for k in range(out.shape[0]):
            sim[k] = out[k]
            tgt[k] = raw[k] if given[k] else out[k]
        _tracking(sim, tgt, given, ch, bodies, limits[0], terms)
        applied = 0.0 if invalid else torque[i]
        change = 0.0
        for k in range(action.shape[1]):
            change += abs(action[i, k] - prev_action[i, k])
        energy = 0.01 * change + 0.0002 * applied
        tracking = (terms[0] + terms[1] + terms[2] + terms[3]) / 4.0
        values = (0.5 * tracking - energy, tracking, terms[0], terms[1], terms[2], terms[3], energy, applied)
        for k in range(8):
            floats[k, i] = values[k]
        flags[0, i] = _fall(sim, raw, given, contacts, i, ch, feet, limits) and terminate_on_fall[i]
        flags[1, i] = invalid
    return -1


def after_physics(state: tuple, contacts, directive: torch.Tensor, mask: torch.Tensor, t: torch.Tensor,
                  action: torch.Tensor, prev_action: torch.Tensor, terminate_on_fall: torch.Tensor,
                  torque_l1) -> dict[str, torch.Tensor]:  # fmt: skip
    """vec_env.after_physics' outputs but the observations. state: the pool's state, its arrays (float64, as the
    env passes them: no conversion) or state_tensors of it (float32); contacts (N, J) bool and torque_l1 (N,)
    (the applied |tau|_1 or its estimate), arrays or tensors."""
    n = t.shape[0]
    arrays = [x.contiguous().numpy() if isinstance(x, torch.Tensor) else x for x in (
        *state, contacts, directive, mask, t, action, prev_action, terminate_on_fall, torque_l1)]  # fmt: skip
    if any(x.shape[0] != n for x in arrays):
        raise ValueError(f"step kernel: inputs of {[x.shape[0] for x in arrays]} envs do not fit {n} envs' times")
    return after_physics_of_arrays(arrays)


def after_physics_of_arrays(arrays: list | tuple, flags: np.ndarray | None = None,
                            tick: bool = False) -> dict[str, torch.Tensor]:  # fmt: skip
    """after_physics of numpy arrays in its order (the state's six, contacts, directive, mask, t, action,
    prev_action, terminate_on_fall, torque_l1) whose env counts are known to agree: the env's own buffers, of a
    size fixed when it is built, which it passes each step without the checks and conversions (with
    observation_kernel.observe_of_arrays: the env's post-physics work took 34 us a step at N = 1 against 53).
    flags: bool (R >= 2, N) whose rows 0 and 1 take fall and invalid (the env's, for episode_ends). tick: advance
    t by one first, in the kernel (the env's clock for the step: as a numpy call of its own it took ~8-10 us at
    N = 1, in the caches' state of a step)."""
    flags = np.empty((2, arrays[9].shape[0]), np.bool_) if flags is None else flags
    frames, floats = after_physics_arrays(arrays, flags, tick)
    # a tensor from each numpy row: the outputs' wrapping took 16 us at N = 1 after the physics against 25 with torch's
    # unbind of the (8, N) tensor (bench_env_ab in process N = 1: 1.006, within the noise)
    return {"frames": torch.from_numpy(frames), **dict(zip(FLOATS, map(torch.from_numpy, floats), strict=True)),
            "fall": torch.from_numpy(flags[0]), "invalid": torch.from_numpy(flags[1])}  # fmt: skip


def after_physics_arrays(arrays: list | tuple, flags: np.ndarray, tick: bool) -> tuple[np.ndarray, np.ndarray]:
    """after_physics_of_arrays without tensors: frames (N, F) and the FLOATS (8, N) as the loop writes them (fall and
    invalid into flags); the env's separate calls take these."""
    n = arrays[9].shape[0]
    frames, floats = np.empty((n, LAYOUT.size), np.float32), np.empty((len(FLOATS), n), np.float32)
    bad = after_physics_loop(*arrays, *TABLES, tick, frames, floats, flags)
    if bad >= 0:
        raise outside_directive_error(bad, arrays[9], arrays[7])
    return frames, floats


def outside_directive_error(env: int, t: np.ndarray, directive: np.ndarray) -> ValueError:
    """after_physics_loop's failure: env's time t is outside its directive's frames."""
    return ValueError(f"step kernel: env {env} at time {int(t[env])} does not fit its {directive.shape[1]} directive "
                      f"frames")  # fmt: skip


@compiled
def episode_ends(t, last_frame, written, length, horizon, flags):
    """The step's end flags and top-up check for every env after the post-physics kernel, in one loop (as numpy
    operations they were ~8 of the step's calls, each ~3-5 us after the physics at N = 1). flags: bool (4, N), rows
    0 and 1 fall and invalid (the kernel's); writes row 2, timeout (the directive's last frame reached, not in a
    fall or a blow-up), and row 3, done (any of the three). t: each env's time after the step; written: the
    directive frames written (of `length`, the padded directive's). Returns (how many envs are done, how many will
    read frames t + 1..t + horizon that are not yet written)."""
    ended, due = 0, 0
    for i in range(t.shape[0]):
        end, fall, invalid = t[i] >= last_frame[i], flags[0, i], flags[1, i]
        flags[2, i] = end and not fall and not invalid
        flags[3, i] = end or fall or invalid
        ended += flags[3, i]
        due += t[i] + horizon >= written[i] and written[i] < length
    return ended, due
