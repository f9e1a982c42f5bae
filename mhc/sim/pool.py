"""Physics for many envs: P worker processes, each a BulletWorld of N humanoids, exchanging through shared memory.

The calling env keeps every env's logic (observations, rewards, resets) batched in torch; workers only run
PyBullet: reset some humanoids to given states, step all toward given targets, and write back the state and
ground contacts. The first share of the humanoids is a world in the calling process, stepped while the workers
step the others (so P shares take P processes, one a core); with workers=1 it is the only one (no copies, no
processes). Training with several workers uses mhc.env.sharded instead, which moves the env logic into the
workers too.
"""

from __future__ import annotations

from dataclasses import fields
from typing import NamedTuple

import numpy as np

from mhc.humanoid import spec
from mhc.ipc import (
    SPIN_SECONDS,
    Doorbell,
    SharedArrays,
    WorkerError,
    await_all,
    ring_all,
    spawn_worker,
    split_rows,
    stop_workers,
)
from mhc.sim.world import BulletWorld, PhysicsConfig, SimState, empty_state, pd_target_sources


def _buffer_shapes(n: int) -> dict[str, tuple[tuple[int, ...], type]]:
    shapes = {f"state_{f.name}": (getattr(empty_state(1), f.name).shape[1:], np.float64) for f in fields(SimState)}
    shapes = {k: ((n, *s), t) for k, (s, t) in shapes.items()}
    shapes.update({f"reset_{k[6:]}": v for k, v in shapes.items()})
    shapes["targets"] = ((n, len(pd_target_sources())), np.float64)
    shapes["reset_flag"] = ((n,), np.bool_)
    shapes["contacts"] = ((n, spec.NUM_BODIES), np.bool_)
    shapes["torque_l1"] = ((n,), np.float64)
    return shapes


class _Buffers(SharedArrays):
    """The pool's arrays (see _buffer_shapes) over one shared-memory block."""

    def __init__(self, n: int, name: str | None = None):
        super().__init__(_buffer_shapes(n), name)
        self._views: dict[tuple, SimState] = {}

    def state(self, prefix: str, rows: slice = slice(None)) -> SimState:
        """The SimState views of `prefix` ("state" or "reset") over some rows, made once (a step asks for them)."""
        key = (prefix, rows.start, rows.stop, rows.step)
        if key not in self._views:
            self._views[key] = SimState(*(self.arrays[f"{prefix}_{f.name}"][rows] for f in fields(SimState)))
        return self._views[key]


def _serve(world: BulletWorld, buffers: _Buffers, rows: slice, command: str) -> BulletWorld:
    """Run one command on the rows this world owns; returns the world (a new one after a restore)."""
    flags = buffers.arrays["reset_flag"][rows]
    if command == "reset":  # the pool has already written the reset rows' state (see PhysicsPool.reset)
        which = np.flatnonzero(flags)
        world.reset_many(which.tolist(), buffers.state("reset", rows), which)
        return world
    elif command == "step":
        targets, state = buffers.arrays["targets"][rows], buffers.state("state", rows)
        if world.step_and_read(targets, state, buffers.arrays["contacts"][rows]):  # the step and its reads in one
            buffers.arrays["torque_l1"][rows] = world.torque_l1
            return world
        world.step_flat(targets)
        buffers.arrays["torque_l1"][rows] = world.torque_l1
    elif command == "limp":
        world.step_flat(None)
        buffers.arrays["torque_l1"][rows] = world.torque_l1
    elif command.startswith("save:"):
        world.save_snapshot(command[5:])
    elif command.startswith("restore:"):
        # into a new world: one that ran on keeps caches a restore does not overwrite (measured: a restored
        # old world drifts from a restored new one after ~40 steps), so resumed and continuing runs both rebuild
        world.close()
        world = BulletWorld(len(flags), world.config)
        world.restore_snapshot(command[8:])
    world.read_state(buffers.state("state", rows))
    world.ground_contacts(buffers.arrays["contacts"][rows])
    return world


class StepCall(NamedTuple):
    """PhysicsPool.step_call's arguments of mhc.sim.world.step_and_read_loop: those before the flat targets, the
    targets (the pool's buffer), and those after them (the pool's state and contacts its outputs); and the world's
    |tau|_1 (N,) that the pool's torque_l1 takes after the step."""

    before: tuple
    targets: np.ndarray
    after: tuple
    world_torque_l1: np.ndarray


# the commands whose data is all in the shared buffers go by their doorbell codes alone; snapshots' go as messages
_CODES = {"step": 1, "reset": 2, "limp": 3}
_COMMANDS = {code: command for command, code in _CODES.items()}


def _worker_main(conn, bell: Doorbell, shm_name: str, total: int, rows: slice, config: PhysicsConfig) -> None:
    buffers = _Buffers(total, shm_name)
    world = BulletWorld(rows.stop - rows.start, config)
    try:
        while (code := bell.wait_go()) is not None:
            command = conn.recv() if code == Doorbell.MESSAGE else _COMMANDS[code]
            if command == "close":
                break
            try:
                world = _serve(world, buffers, rows, command)
                bell.reply(0, False)
            except Exception as error:  # report, keep serving: the parent decides
                bell.reply(0, True)
                conn.send(f"{type(error).__name__}: {error}")
    finally:
        world.close()
        buffers.close()


class PhysicsPool:
    """num_envs humanoids split over `workers` processes, this one and workers - 1 spawned."""

    def __init__(self, num_envs: int, workers: int = 1, config: PhysicsConfig = PhysicsConfig()):
        if num_envs < workers or workers < 1:
            raise ValueError(f"need at least one env per worker: {num_envs} envs, {workers} workers")
        self.num_envs, self.config = num_envs, config
        self.buffers = _Buffers(num_envs)
        self.rows = split_rows(num_envs, workers)
        self.procs, self.conns, self.bells = [], [], []
        for rows in self.rows[1:]:  # the first rows' world is this process's, stepped while the workers step theirs
            bell = Doorbell()
            proc, conn = spawn_worker(_worker_main, bell, self.buffers.name, num_envs, rows, config)
            self.procs.append(proc)
            self.conns.append(conn)
            self.bells.append(bell)
        self.world = BulletWorld(self.rows[0].stop, config)
        self.state = self.buffers.state("state")
        self.contacts = self.buffers.arrays["contacts"]
        self.torque_l1 = self.buffers.arrays["torque_l1"]  # see BulletWorld.torque_l1
        self.reports_torques = config.batched_stable_pd
        self._step_call: tuple = (None, None)  # (the world it is of, its StepCall or None)

    def _run(self, command: str | list[str]) -> None:
        """Send one command to every worker (or one per worker, from a list) and wait for all of them."""
        commands = command if isinstance(command, list) else [command] * len(self.rows)
        if not self.bells:  # no workers: the in-process env's every step, kept free of the empty rings and waits
            self.world = _serve(self.world, self.buffers, slice(None), commands[0])
            return
        ring_all(self.bells, self.conns, self.procs, [_CODES.get(c, c) for c in commands[1:]], "physics worker")
        try:
            self.world = _serve(self.world, self.buffers, self.rows[0], commands[0])
        finally:  # the workers' replies are read even when this world failed, so the next command finds none
            failed = [e for e in await_all(self.bells, self.conns, self.procs, "physics worker", SPIN_SECONDS)
                      if e is not None]  # fmt: skip
        if failed:
            raise WorkerError(f"physics worker failed: {failed[0]}")

    def reset(self, env_ids: np.ndarray, state: SimState) -> None:
        """Put envs env_ids (K,) in the states (K, ...); the pool's state then holds every env's state, the reset
        ones as given (PyBullet gives them back within 1e-5, tests/sim/test_world.py: reading them back cost
        ~0.25 ms a step at N = 64) and touching nothing."""
        for mine, given in zip(self.state.arrays(), state.arrays(), strict=True):
            mine[env_ids] = given
        self.contacts[env_ids] = False
        if not self.bells:  # all in this process: straight from the given states
            self.world.reset_many(env_ids, state, np.arange(len(env_ids)))
            return
        flags = self.buffers.arrays["reset_flag"]
        flags[:] = False
        flags[env_ids] = True
        target = self.buffers.state("reset")
        for f in fields(SimState):
            getattr(target, f.name)[env_ids] = getattr(state, f.name)
        self._run("reset")

    def step(self, targets: np.ndarray | None) -> None:
        """One control step of every env toward flat targets (N, W) (mhc.sim.world.pd_target_sources); None: no
        torques. Updates state, contacts and torque_l1."""
        if targets is None:
            self._run("limp")
        else:
            self.buffers.arrays["targets"][:] = targets
            self._run("step")

    def step_call(self) -> StepCall | None:
        """The pool's step as one compiled call, for a compiled caller that runs more around it (mhc.env.fused_step:
        step_and_read_loop(*before, targets, *after), then torque_l1 copied from world_torque_l1, is step()): where
        every humanoid is in this process's world and its step is one call already; None where not (physics
        workers, PyBullet's own stable PD, no C API). Made again for a new world (a restore makes one)."""
        if self.bells:
            return None
        world, call = self._step_call
        if world is not self.world:
            arguments = self.world.step_and_read_arguments(self.state, self.contacts)
            targets = self.buffers.arrays["targets"]
            call = None if arguments is None else StepCall(arguments[0], targets, arguments[1], self.world.torque_l1)
            self._step_call = (self.world, call)
        return call

    def step_error(self, code: int) -> RuntimeError:
        """The error of a failed step_call (step_and_read_loop's non-zero code)."""
        return self.world.step_error(code)

    def snapshot_paths(self, prefix: str) -> list[str]:
        """The snapshot file of each worker's world under a path prefix."""
        return [f"{prefix}.{w}.bullet" for w in range(len(self.rows))]

    def save_snapshot(self, prefix: str) -> list[str]:
        """Write each world's full physics state (see BulletWorld.save_snapshot); returns the files."""
        paths = self.snapshot_paths(prefix)
        self._run([f"save:{path}" for path in paths])
        return paths

    def restore_snapshot(self, prefix: str) -> None:
        """Restore the files of save_snapshot(prefix) into this pool (same num_envs and workers)."""
        self._run([f"restore:{path}" for path in self.snapshot_paths(prefix)])

    def close(self) -> None:
        """Stop the workers and free the shared memory."""
        if self.world is not None:
            self.world.close()
            self.world, self._step_call = None, (None, None)
        stop_workers(self.conns, self.procs, "close", timeout=5, bells=self.bells)
        self.procs, self.conns, self.bells = [], [], []
        if self.buffers is not None:
            self.buffers.close()
            self.buffers = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
