"""P whole envs in P processes, stepped as one: each shard is a HumanoidVecEnv of its share of the envs, physics
and env logic (FK, rewards, termination, resets, observations) together, with its own episode source, and writes
its rows of every step output into one shared-memory block. Shard 0 runs in the caller's process by default, the
others in worker processes.

Compared with HumanoidVecEnv(workers=P), where the workers run only PyBullet and the caller runs the env logic of
all envs after the physics, the env logic here runs in parallel on the workers' cores instead of serially in the
caller (see docs/architecture.md for the figures). The price: one episode source per shard (for training,
samplers with their own seeds), and the dataset held once per worker process. Per-env settings apply per shard:
with no_termination_fraction, the last envs of each shard never end on a fall.
"""

from __future__ import annotations

import pickle

import numpy as np
import torch

from mhc.env.actions import checked_action_array
from mhc.env.collect import Trajectory, env_rows, rollout_shapes, run_rollout, trajectory_from
from mhc.env.vec_env import STEP_FLAG_ROWS, STEP_FLOAT_ROWS, EnvConfig, HumanoidVecEnv, step_outputs, step_result
from mhc.ipc import (
    SPIN_SECONDS,
    Doorbell,
    SharedArrays,
    WorkerError,
    await_all,
    first_start_failure,
    ring_all,
    spawn_worker,
    split_rows,
    stop_workers,
)

_STEP = 1  # a step's doorbell code: its data (the actions, the outputs) is all in the shared block


def _shapes(num_envs: int, observation_size: int) -> dict[str, tuple[tuple[int, ...], type]]:
    """The shared block: the actions, and step's outputs as StepArrays holds them (a step's numbers per env as the
    rows of one floats and one flags array: a shard writes, and the caller copies out, 5 arrays instead of 15,
    each a few us after the physics)."""
    outputs = step_outputs(observation_size)
    shapes = {name: ((num_envs, *outputs[name][0]), np.float32) for name in ("obs", "final_obs", "frames")}
    shapes["floats"] = ((len(STEP_FLOAT_ROWS), num_envs), np.float32)
    shapes["flags"] = ((len(STEP_FLAG_ROWS), num_envs), np.bool_)
    shapes["fallen_start"] = ((num_envs,), np.bool_)
    shapes["action"] = ((num_envs, 28), np.float32)
    return shapes


_BY_ROW = ("floats", "flags")  # (rows, num_envs): a shard's share is a slice of columns


class _Rows:
    """A worker's rows of the shared arrays, as views made once (a step writes all of them: after the physics each
    lookup and slice of a view cost a few us)."""

    def __init__(self, arrays: dict, rows: slice):
        self.views = {name: array[:, rows] if name in _BY_ROW else array[rows] for name, array in arrays.items()}
        self.action = self.views["action"]  # the caller writes each step's actions here
        self.rows, self.rollout = rows, None  # the rollout block (a SharedArrays), once a collect has named it

    def rollout_arrays(self, name: str, shapes: dict) -> dict[str, np.ndarray]:
        """The arrays of the caller's rollout block `name` (a worker's: attached on its first use)."""
        if self.rollout is None or self.rollout.name != name:
            self.close_rollout()
            self.rollout = SharedArrays(shapes, name)
        return self.rollout.arrays

    def close_rollout(self) -> None:
        if self.rollout is not None:
            self.rollout.close()
            self.rollout = None


def _serve(env: HumanoidVecEnv, mine: _Rows, command: str, argument):
    """Run one command on this shard's env; returns its result (a state_dict's, None for the others)."""
    views = mine.views
    if command == "reset":
        views["obs"][:] = env.reset().numpy()
    elif command == "step":  # the env's arrays, not its tensors: each tensor made after the physics cost ~2 us
        out = env.step_arrays(mine.action)
        views["obs"][:], views["frames"][:], views["fallen_start"][:] = out.obs, out.frames, out.fallen_start
        views["floats"][:], views["flags"][:] = out.floats, out.flags
        out.write_final_obs(views["final_obs"])
    elif command == "collect":  # a worker gets the block's name and the policy pickled, the caller's shard both
        block, policy = argument  # as they are
        arrays = block if isinstance(block, dict) else mine.rollout_arrays(*block)
        run_rollout(env, pickle.loads(policy) if isinstance(policy, bytes) else policy, env_rows(arrays, mine.rows))
    elif command == "state_dict":
        return env.state_dict(argument)
    elif command == "load_state_dict":
        env.load_state_dict(*argument)
    else:
        raise ValueError(f"unknown command {command!r}")
    return None


def _answer(env: HumanoidVecEnv, mine: _Rows, command: str, argument, deferred: str | None) -> tuple | None:
    """Run a command; returns what goes back through the pipe: (error, None) for a failure (the work ahead's,
    deferred, instead of running the command), (None, result) for a result, None when there is nothing to say."""
    if deferred is not None:
        return deferred, None
    try:
        result = _serve(env, mine, command, argument)
    except Exception as error:  # noqa: BLE001 (reported, and the worker keeps serving: the caller decides)
        return f"{type(error).__name__}: {error}", None
    return None if result is None else (None, result)


def _worker_main(conn, bell: Doorbell, shm_name: str, shapes: dict, rows: slice, source: bytes,
                 config: EnvConfig) -> None:  # fmt: skip
    torch.set_num_threads(1)  # one core per worker: the env's tensors are small, more threads only contend
    shared = SharedArrays(shapes, shm_name)
    try:
        env = HumanoidVecEnv(rows.stop - rows.start, pickle.loads(source), config)
    except Exception as error:
        conn.send(f"{type(error).__name__}: {error}")
        shared.close()
        return
    conn.send(None)
    mine = _Rows(shared.arrays, rows)
    deferred = None  # an error of the work done ahead, reported with the next command's reply
    try:
        while (code := bell.wait_go()) is not None:
            command, argument = conn.recv() if code == Doorbell.MESSAGE else ("step", None)  # see _STEP
            if command == "close":
                break
            reply, deferred = _answer(env, mine, command, argument, deferred), None
            bell.reply(env.blowups, reply is not None)
            if reply is not None:
                conn.send(reply)
            elif command in ("step", "collect"):  # the caller is busy with the outputs: do what the next steps
                # would wait for, until the next command comes
                try:
                    env.prepare_ahead(more=lambda: not bell.rung())
                except Exception as error:  # noqa: BLE001 (reported with the next reply, as a step's own errors are)
                    deferred = f"{type(error).__name__}: {error}"
    finally:
        env.close()
        mine.close_rollout()
        del mine  # its views pin the shared block, which close() would then refuse to release
        shared.close()


class ShardedVecEnv:
    """num_envs envs split into len(sources) shards; shard k samples its episodes from sources[k].

    With caller_shard (the default), shard 0 runs here, stepped while the workers step theirs: P shards take P
    processes, one a core, instead of P workers and a caller that waits on them (at 2 x 1 envs the caller's
    turnaround was a third of a step, and a third process on two cores slowed the workers' steps). Its env uses
    sources[0] itself, so its dataset is not copied either; the workers get pickled copies of theirs.

    step and reset have HumanoidVecEnv's signature and return fresh tensors (copies out of the shared block)."""

    def __init__(self, num_envs: int, sources: list, config: EnvConfig = EnvConfig(), caller_shard: bool = True):
        shards = len(sources)
        if shards < 1 or num_envs < shards:
            raise ValueError(f"need at least one env per worker: {num_envs} envs, {shards} workers")
        self.num_envs, self.config = num_envs, config
        self.observation_size = HumanoidVecEnv.observation_size_for(config)
        self.shared = SharedArrays(_shapes(num_envs, self.observation_size))
        # what a step copies out (final_obs only where an episode ended), looked up once
        self._outputs = tuple(self.shared.arrays[name] for name in ("obs", "frames", "floats", "flags", "fallen_start"))
        self.rows = split_rows(num_envs, shards)
        self.local, self._local_rows = None, None  # shard 0's env and rows, where it runs here
        self._rollout = None  # collect's block (a SharedArrays), made for its steps and inputs' shape
        self.procs, self.conns, self.bells, self._blowups = [], [], [], [0] * shards
        first_worker = 1 if caller_shard else 0
        for rows, source in zip(self.rows[first_worker:], sources[first_worker:], strict=True):
            # plain pickle: multiprocessing's own would pass tensors as shared file descriptors, which breaks on
            # empty storages and ties the worker's dataset to the caller's lifetime
            bell = Doorbell()
            proc, conn = spawn_worker(_worker_main, bell, self.shared.name, self.shared.shapes, rows,
                                      pickle.dumps(source), config)  # fmt: skip
            self.procs.append(proc)
            self.conns.append(conn)
            self.bells.append(bell)
        try:
            if caller_shard:  # built while the workers build theirs
                self.local = HumanoidVecEnv(self.rows[0].stop, sources[0], config)
                self._local_rows = _Rows(self.shared.arrays, self.rows[0])
        except BaseException:
            self.close()
            raise
        failure = first_start_failure(self.conns, self.procs, "env worker")
        if failure is not None:
            self.close()
            raise WorkerError(f"env worker failed to start: {failure}")

    @property
    def blowups(self) -> int:
        """Blown-up envs reset so far, over all workers."""
        return sum(self._blowups)

    def _run(self, command: str, arguments: list | None = None) -> list:
        """Run a command on every shard (with one argument each): the workers' doorbells rung (a step's data is
        all in the shared block, so it goes without a pipe message), the caller's shard run meanwhile, then every
        worker waited for; returns the results in shard order (a state_dict's, None for the others)."""
        arguments = arguments or [None] * len(self.rows)
        local = self.local is not None
        messages = [_STEP if command == "step" else (command, argument) for argument in arguments[local:]]
        ring_all(self.bells, self.conns, self.procs, messages, "env worker")
        replies = []
        if local:
            try:
                replies.append((None, _serve(self.local, self._local_rows, command, arguments[0])))
            except Exception as error:  # noqa: BLE001 (reported as a worker's would be, once all have replied)
                replies.append((f"{type(error).__name__}: {error}", None))
        # the caller polls only while it has a core of its own (its shard's), else it would take one from a worker
        answers = await_all(self.bells, self.conns, self.procs, "env worker", SPIN_SECONDS if local else 0.0)
        replies += [(None, None) if answer is None else answer for answer in answers]
        self._blowups = ([self.local.blowups] if local else []) + [bell.count.value for bell in self.bells]
        failed = [(k, error) for k, (error, _) in enumerate(replies) if error is not None]
        if failed:
            raise WorkerError(f"env shard {failed[0][0]} failed: {failed[0][1]}")
        return [result for _, result in replies]

    def _read(self, name: str) -> torch.Tensor:
        return torch.from_numpy(self.shared.arrays[name].copy())

    def reset(self) -> torch.Tensor:
        """Start a new episode in every env; returns the observations (N, O)."""
        self._run("reset")
        return self._read("obs")

    def step(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """One control step of every env with actions (N, 28); see HumanoidVecEnv.step."""
        self.shared.arrays["action"][:] = checked_action_array(action, self.num_envs)
        self._run("step")
        obs, frames, floats, flags, fallen_start = (torch.from_numpy(array.copy()) for array in self._outputs)
        return step_result(obs, floats, flags, self._final_obs(obs, flags[3]), fallen_start, frames, self.blowups)

    def collect(self, obs: torch.Tensor, policy, inputs: torch.Tensor) -> Trajectory:
        """inputs.shape[0] control steps of every env with a policy, as HumanoidVecEnv.collect: each shard runs the
        policy on its envs, from their rows of obs and inputs, in its own process (pickled to the workers), with no
        exchange between steps; its arrays go through one shared block, copied out at the end."""
        shapes = rollout_shapes(obs, inputs, self.num_envs, self.observation_size)
        if self._rollout is None or self._rollout.shapes != shapes:
            self._close_rollout()
            self._rollout = SharedArrays(shapes)
        arrays = self._rollout.arrays
        arrays["obs"][0], arrays["inputs"][:] = obs.numpy(), inputs.numpy()
        workers = [((self._rollout.name, shapes), pickle.dumps(policy))] * len(self.procs)
        self._run("collect", ([(arrays, policy)] if self.local is not None else []) + workers)
        return trajectory_from(arrays, copy=True)

    def _close_rollout(self) -> None:
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None

    def _final_obs(self, obs: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """The observations before the auto-resets: obs itself where no episode ended (as HumanoidVecEnv gives
        them), the workers' rows of those that did (reading the whole block from the shared memory, ~350 KB at
        2 x 16 envs, was about a fifth of the caller's turnaround between two steps)."""
        ended = np.flatnonzero(done.numpy())
        if not len(ended):
            return obs
        final_obs = obs.clone()
        final_obs[ended] = torch.from_numpy(self.shared.arrays["final_obs"][ended])
        return final_obs

    # -- snapshots (exact resume) --------------------------------------------------------------------------

    def state_dict(self, scratch_prefix: str) -> dict:
        """Every shard's env state; "physics" lists the shards' world snapshots (each shard's env runs its world
        in its own process: one snapshot each), in shard order."""
        shards = self._run("state_dict", [f"{scratch_prefix}.shard{k}" for k in range(len(self.rows))])
        physics = [blob for shard in shards for blob in shard["physics"]]
        return {"physics": physics, "shards": [{k: v for k, v in s.items() if k != "physics"} for s in shards]}

    def load_state_dict(self, state: dict, scratch_prefix: str) -> None:
        """Restore a state_dict of a ShardedVecEnv with the same num_envs, shards and config (the caller's shard
        or not: a shard's state is the same wherever it runs)."""
        shards = state.get("shards")
        if shards is None or len(shards) != len(self.rows):
            found = "none" if shards is None else len(shards)
            raise ValueError(f"snapshot of {found} env shards, this env has {len(self.rows)}")
        if len(state["physics"]) != len(shards):
            raise ValueError(f"snapshot of {len(shards)} env shards holds {len(state['physics'])} world snapshots")
        arguments = [({**shard, "physics": [blob]}, f"{scratch_prefix}.shard{k}")
                     for k, (shard, blob) in enumerate(zip(shards, state["physics"], strict=True))]  # fmt: skip
        self._run("load_state_dict", arguments)

    def close(self) -> None:
        """Stop the workers and free the shared memory."""
        stop_workers(self.conns, self.procs, ("close", None), timeout=10, bells=self.bells)
        self.procs, self.conns, self.bells = [], [], []
        self._close_rollout()
        if self.local is not None:
            self.local.close()
            self.local, self._local_rows = None, None  # the rows' views pin the shared block
        if self.shared is not None:
            self.shared.close()
            self.shared = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
