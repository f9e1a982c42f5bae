"""The compiled env's whole control step as one numba call, where its physics is all in its own process.

The step's compiled parts, called one by one from Python, are the action map (mhc.env.actions), the physics
with its state and contact reads (mhc.sim.world.step_and_read_loop), the post-physics kernel and the end flags
(mhc.env.step_kernel) and the observations (mhc.env.observation_kernel). Here they are one loop. Why: the
physics evicts the step's code from the caches, so after it every Python call, dispatch and temporary costs
several times its warm price (the post-physics kernel: ~5 us warm, ~12 after the physics at N = 1). As one call,
with the same outputs bit for bit, bench_env_ab against the separate calls (215727d) gave in process N = 1 [1.083]
and N = 4 [1.046], sharded 2 x 1 [1.044] and 2 x 4 [1.031] (this / before, geometric mean of both orders).
A step whose lookahead needs directive frames not yet written (a top-up, the env's Python) leaves its
observations to the env.
"""

from __future__ import annotations

import numpy as np

from mhc.env import actions, observation_kernel, step_kernel
from mhc.env.actions import ActionMap, non_finite_error
from mhc.humanoid import spec
from mhc.jit import compiled_after
from mhc.layout import LAYOUT
from mhc.sim import bullet_api, dynamics, stable_pd, world
from mhc.sim.pool import PhysicsPool

# where a step stopped (the loop's first return value); nothing after that stage was done
DONE, ACTIONS_NOT_FINITE, PHYSICS_FAILED, OUTSIDE_DIRECTIVE, LOOK_PAST_END = 0, 1, 2, 3, 4


@compiled_after(actions, step_kernel, observation_kernel, world, stable_pd, dynamics, bullet_api)
def fused_step_loop(action, pd_tables, clipped, joint_quat, before, targets, after, world_torque, torque, state,
                    contacts, directive, mask, t, prev_action, terminate_on_fall, step_tables, frames, floats, flags,
                    last_frame, written, horizon, look, rows, observe_tables, obs):  # fmt: skip
    """pd_targets_loop of the actions into targets, step_and_read_loop (its state and contacts outputs the same
    arrays as `state` and `contacts`), the world's |tau|_1 into torque, after_physics_loop (t advanced), episode_ends
    and, where no frames are due, observe_loop of every env into obs. Returns (stage, value, ended, due): stage
    DONE, or where it stopped with that stage's code (the env with non-finite actions, the physics' code, the env
    outside its directive or looking past it); the envs done and due as episode_ends gives them."""
    bad = actions.pd_targets_loop(action, *pd_tables, clipped, joint_quat, targets)
    if bad >= 0:
        return ACTIONS_NOT_FINITE, bad, 0, 0
    failed = world.step_and_read_loop(*before, targets, *after)
    if failed != 0:
        return PHYSICS_FAILED, failed, 0, 0
    torque[:] = world_torque
    bad = step_kernel.after_physics_loop(*state, contacts, directive, mask, t, clipped, prev_action, terminate_on_fall,
                                         torque, *step_tables, True, frames, floats, flags)  # fmt: skip
    if bad >= 0:
        return OUTSIDE_DIRECTIVE, bad, 0, 0
    ended, due = step_kernel.episode_ends(t, last_frame, written, directive.shape[1], horizon, flags)
    if due == 0:
        bad = observation_kernel.observe_loop(frames, look, rows, t, horizon, *observe_tables, obs)
        if bad >= 0:
            return LOOK_PAST_END, bad, ended, due
    return DONE, 0, ended, due


class FusedStep:
    """An env's step through fused_step_loop, over the env's buffers (BufferViews) and its pool's step_call, which
    must be one (PhysicsPool.step_call is not None)."""

    def __init__(self, action_map: ActionMap, pool: PhysicsPool, views, horizon: int, observation_size: int):
        if pool.step_call() is None:
            raise ValueError("a fused step needs a physics pool whose step is one compiled call (see step_call)")
        self.pool, self.views = pool, views
        n = views.t.shape[0]
        self.shapes = {"clipped": (n, spec.NUM_DOFS), "frames": (n, LAYOUT.size),
                       "floats": (len(step_kernel.FLOATS), n), "obs": (n, observation_size)}  # fmt: skip
        self._tables, self._joint_quat = action_map.loop_tables, np.empty((n, spec.NUM_BODIES, 4), np.float32)
        self._env = (pool.torque_l1, pool.state.arrays(), pool.contacts, views.directive, views.mask, views.t)
        self._kernel = (views.terminate_on_fall, step_kernel.TABLES)
        self._ends = (views.last_frame, views.written, horizon, views.look, np.arange(n),
                      observation_kernel.TABLES.arrays())  # fmt: skip

    def __call__(self, action: np.ndarray, prev_action: np.ndarray) -> tuple[np.ndarray, ...]:
        """One step under actions (N, 28) float32 (action_array's) after prev_action (N, 28). Returns the clipped
        actions (N, 28), frames (N, F), the FLOATS (8, N), the end flags (4, N) (as HumanoidVecEnv._after_physics
        gives them), the observations (N, O) (not yet computed where due), and the envs ended and due as numpy
        ints. A failure raises the error the separate calls raise."""
        shapes, call = self.shapes, self.pool.step_call()
        clipped, frames = np.empty(shapes["clipped"], np.float32), np.empty(shapes["frames"], np.float32)
        floats, obs = np.empty(shapes["floats"], np.float32), np.empty(shapes["obs"], np.float32)
        flags = np.empty((4, clipped.shape[0]), np.bool_)
        stage, value, ended, due = fused_step_loop(action, self._tables, clipped, self._joint_quat, call.before,
                                                   call.targets, call.after, call.world_torque_l1, *self._env,
                                                   prev_action, *self._kernel, frames, floats, flags, *self._ends,
                                                   obs)  # fmt: skip
        if stage != DONE:
            raise self._error(stage, value, action)
        return clipped, frames, floats, flags, obs, ended, due

    def _error(self, stage: int, value: int, action: np.ndarray) -> Exception:
        if stage == ACTIONS_NOT_FINITE:
            return non_finite_error(action)
        if stage == PHYSICS_FAILED:
            return self.pool.step_error(value)
        if stage == OUTSIDE_DIRECTIVE:
            return step_kernel.outside_directive_error(value, self.views.t, self.views.directive)
        return observation_kernel.look_past_end_error(value, self.views.t, self.views.look)
