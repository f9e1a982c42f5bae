"""Worker processes' plumbing: named numpy arrays over one shared-memory block (created by a parent process,
attached by its workers), a command receive that stays awake through short gaps, and the caller's exchange with
its workers, which names a worker that died instead of passing on its pipe's error."""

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


def exchange(conns: list, procs: list, messages: list, role: str) -> list:
    """Send worker k messages[k], then wait for every reply (blocking: a polling caller takes a core from the
    workers); returns the replies in worker order. A worker gone meanwhile (killed, out of memory, crashed in C)
    is a WorkerError naming it and how it ended, not the pipe's BrokenPipeError or EOFError."""
    send_all(conns, procs, messages, role)
    return receive_all(conns, procs, role)


def send_all(conns: list, procs: list, messages: list, role: str) -> None:
    """Send worker k messages[k] (exchange's first half, for a caller that works while its workers do)."""
    for k, (conn, message) in enumerate(zip(conns, messages, strict=True)):
        try:
            conn.send(message)
        except _GONE:
            raise WorkerError(_gone(role, k, procs[k])) from None


def receive_all(conns: list, procs: list, role: str, spin_seconds: float = 0.0) -> list:
    """Every worker's reply, in worker order (exchange's second half); polling for up to spin_seconds each before
    blocking (see receive), which suits a caller that has a core of its own."""
    replies = []
    for k, conn in enumerate(conns):
        try:
            replies.append(receive(conn, spin_seconds))
        except _GONE:
            raise WorkerError(_gone(role, k, procs[k])) from None
    return replies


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


def stop_workers(conns: list, procs: list, message, timeout: float) -> None:
    """Send each worker its close message, wait up to `timeout` s for each, and terminate the ones still alive."""
    for conn in conns:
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


def receive(conn, spin_seconds: float = SPIN_SECONDS):
    """conn.recv(), polling (and yielding the core) for up to spin_seconds before it blocks.

    On this machine's virtual CPUs a process that blocks between short commands runs its next command ~1.4x
    slower (a worker's env step of 64 envs: 42-45 ms after a blocking wait, 32-39 ms after a polling one),
    probably because an idle virtual CPU is descheduled and comes back with cold caches. Polling bridges the caller's short gaps between steps;
    the limit keeps a long gap (the learner's update) from costing a core."""
    deadline = time.perf_counter() + spin_seconds
    while not conn.poll(0):
        if time.perf_counter() > deadline:
            break
        os.sched_yield()
    return conn.recv()
