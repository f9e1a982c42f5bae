"""Worker processes' plumbing: named numpy arrays over one shared-memory block (created by a parent process,
attached by its workers), and a doorbell per worker (two semaphores) that carries a command whose data is all in
shared memory with no pipe message, and the rest with one; waits that stay awake through short gaps, and name a
worker that died instead of passing on its pipe's error."""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import signal
import time
from multiprocessing import shared_memory

import numpy as np

from mhc.quiet import silenced_output

_ALIGN = 64  # bytes: each array starts on its own cache line
SPIN_SECONDS = 0.02


class SharedArrays:
    """Arrays `shapes` (name -> (shape, dtype)) in one block; name=None creates the block, a name attaches to it."""

    def __init__(self, shapes: dict[str, tuple[tuple[int, ...], type]], name: str | None = None):
        self.shapes = shapes
        sizes = {k: int(np.prod(s)) * np.dtype(t).itemsize for k, (s, t) in shapes.items()}
        total = max(1, sum(-(-v // _ALIGN) * _ALIGN for v in sizes.values()))
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=total)
        self.owner = name is None
        self.arrays, offset = {}, 0
        for k, (shape, dtype) in shapes.items():
            self.arrays[k] = np.ndarray(shape, dtype=dtype, buffer=self.shm.buf, offset=offset)
            offset += -(-sizes[k] // _ALIGN) * _ALIGN

    @property
    def name(self) -> str:
        return self.shm.name

    def close(self) -> None:
        """Detach; the creator also frees the block."""
        self.arrays = {}
        self.shm.close()
        if self.owner:
            self.shm.unlink()


def spawn_worker(target, *args):
    """Start target(conn, *args) in a spawned process (no fork of the caller's torch threads); returns (process,
    conn), the caller's end of its pipe. The worker starts with its stdout and stderr on /dev/null (it inherits the
    descriptors as they are at the start), so PyBullet's import banner and URDF warnings in the worker stay out of
    the caller's --json output; workers report their errors through their pipes."""
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    process = ctx.Process(target=target, args=(child, *args), daemon=True)
    with silenced_output():
        process.start()
    return process, parent


class WorkerError(RuntimeError):
    """A worker that failed a command (its error, passed on) or died while its caller waited on it."""


_GONE = (EOFError, OSError)  # a closed pipe: EOFError on receive, BrokenPipeError (an OSError) on send


def ring_all(bells: list, conns: list, procs: list, messages: list, role: str) -> None:
    """Ring worker k's doorbell for messages[k]: an int is the code of a command whose data is all in shared
    memory (rung alone), anything else is sent through the pipe after the ring."""
    for k, (bell, conn, message) in enumerate(zip(bells, conns, messages, strict=True)):
        bare = isinstance(message, int)
        bell.ring(message if bare else Doorbell.MESSAGE)
        if not bare:
            _send(conn, message, role, k, procs[k])


def await_all(bells: list, conns: list, procs: list, role: str, spin_seconds: float) -> list:
    """Every worker's reply to a ring_all, in worker order: the pipe message that followed its ring, or None."""
    replies = []
    for k, (bell, conn) in enumerate(zip(bells, conns, strict=True)):
        follows = bell.wait_done(procs[k], role, k, spin_seconds)
        replies.append(_recv(conn, role, k, procs[k]) if follows else None)
    return replies


def _send(conn, message, role: str, k: int, proc) -> None:
    try:
        conn.send(message)
    except _GONE:
        raise WorkerError(_gone(role, k, proc)) from None


def _recv(conn, role: str, k: int, proc):
    try:
        return conn.recv()
    except _GONE:
        raise WorkerError(_gone(role, k, proc)) from None


def first_start_failure(conns: list, procs: list, role: str) -> str | None:
    """Wait for every worker's start-up report (None once it is ready, else its error); returns the first failure,
    a worker gone before it reported described by how it ended, or None when all started."""
    failures = []
    for k, conn in enumerate(conns):
        try:
            report = conn.recv()
        except _GONE:
            report = f"{_gone(role, k, procs[k])} before it was ready"
        if report is not None:
            failures.append(report)
    return failures[0] if failures else None


def _gone(role: str, k: int, proc) -> str:
    """How worker k's process ended, in words."""
    proc.join(timeout=1)
    code = proc.exitcode
    if code is None:
        how = "closed its pipe but is still running"
    elif code < 0:
        name = signal.Signals(-code).name if -code in signal.valid_signals() else f"signal {-code}"
        how = f"was killed by {name}" + (" (out of memory?)" if -code == signal.SIGKILL else "")
    else:
        how = f"exited with code {code}"
    return f"{role} {k} (pid {proc.pid}) {how}"


def stop_workers(conns: list, procs: list, message, timeout: float, bells: list | None = None) -> None:
    """Send each worker its close message (after a ring of its doorbell, where it has one), wait up to `timeout`
    s for each, and terminate the ones still alive."""
    for k, conn in enumerate(conns):
        if bells is not None:
            bells[k].ring(Doorbell.MESSAGE)
        try:
            conn.send(message)
        except (BrokenPipeError, OSError):
            pass
    for proc in procs:
        proc.join(timeout=timeout)
        if proc.is_alive():
            proc.terminate()


def split_rows(count: int, workers: int) -> list[slice]:
    """Rows 0..count split into `workers` contiguous, near-equal slices, one per worker."""
    bounds = np.linspace(0, count, workers + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]


class Doorbell:
    """A caller's doorbell to one worker: `go` rung (released) for each command, `done` for each reply, with words
    beside them: the command's code (MESSAGE: a pipe message follows the ring; any other code is the caller's name
    for a command whose data is all in shared memory), whether a pipe message follows the reply, and `count`, a
    number the worker leaves with its reply. A command of the second kind (an env's step) then needs no pipe
    message: a rung semaphore is taken without a system call, where a pipe's send and receive took 20-45 us each
    at 2 x 1 envs, ~90 us of a 490 us cycle. Other commands and replies that carry something go through the pipe,
    sent after the ring, so that a message larger than the pipe's buffer streams to a reader already reading.
    Semaphores order memory: what one side wrote before its ring is what the other reads after its wait."""

    MESSAGE = 0

    def __init__(self, ctx=None):
        ctx = ctx or mp.get_context("spawn")
        self.go, self.done = ctx.Semaphore(0), ctx.Semaphore(0)
        self.code, self.follows, self.count = ctx.RawValue("q", 0), ctx.RawValue("b", 0), ctx.RawValue("q", 0)
        self.caller = os.getpid()  # a worker whose parent is no longer this process is on its own
        self._pending = False  # the worker's side: a ring taken by rung() and not yet waited for

    # -- the caller's side

    def ring(self, code: int) -> None:
        self.code.value = code
        self.go.release()

    def wait_done(self, proc, role: str, k: int, spin_seconds: float) -> bool:
        """Wait for worker k's reply (polling for up to spin_seconds, see _take); returns whether a pipe
        message follows it. A WorkerError naming the worker when its process ends first."""
        if not _take(self.done, spin_seconds, proc.is_alive):
            raise WorkerError(_gone(role, k, proc))
        return bool(self.follows.value)

    # -- the worker's side

    def wait_go(self, spin_seconds: float = SPIN_SECONDS) -> int | None:
        """Wait for the next ring; returns its code (MESSAGE: read the command from the pipe), None when the
        caller's process is gone (the worker's parent is no longer the process that made the doorbell)."""
        if not self._pending and not _take(self.go, spin_seconds, lambda: os.getppid() == self.caller):
            return None
        self._pending = False
        return self.code.value

    def rung(self) -> bool:
        """Whether the next command has come, without waiting (the ring is kept for wait_go)."""
        self._pending = self._pending or self.go.acquire(False)
        return self._pending

    def reply(self, count: int, message_follows: bool) -> None:
        self.count.value = count
        self.follows.value = message_follows
        self.done.release()

    def __getstate__(self):  # to the worker as it is spawned: the semaphores, the words and the caller, not the flag
        return self.go, self.done, self.code, self.follows, self.count, self.caller

    def __setstate__(self, state):
        self.go, self.done, self.code, self.follows, self.count, self.caller = state
        self._pending = False


def _take(semaphore, spin_seconds: float, alive, slice_seconds: float = 0.1) -> bool:
    """Acquire semaphore: polling (yielding the core) for up to spin_seconds, then blocking in slices, checking
    alive() between them; False when alive() turns false first.

    On this machine's virtual CPUs a process that blocks between short commands runs its next command ~1.4x
    slower (a worker's env step of 64 envs: 42-45 ms after a blocking wait, 32-39 ms after a polling one),
    probably because an idle virtual CPU is descheduled and comes back with cold caches. Polling bridges the
    caller's short gaps between steps; the limit keeps a long gap (the learner's update) from costing a core."""
    if semaphore.acquire(False):
        return True
    deadline = time.perf_counter() + spin_seconds
    while time.perf_counter() < deadline:
        os.sched_yield()
        if semaphore.acquire(False):
            return True
    while not semaphore.acquire(timeout=slice_seconds):
        if not alive():
            return semaphore.acquire(False)  # a last reply may have come just before the end
    return True
