"""mhc.ipc's doorbell against a real spawned worker: bare rings and rings with pipe messages both ways (one far
larger than a pipe's buffer, which deadlocks if either side sends before its ring), data written in shared
memory before a ring read after it, a worker that dies while its caller waits named as it ended, and workers
that end when their caller is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mhc.ipc import Doorbell, SharedArrays, WorkerError, await_all, ring_all, spawn_worker, stop_workers

SHAPES = {"x": ((4,), np.int64)}
DOUBLE = 1  # the bare command's code


def _doubler(conn, bell: Doorbell, shm_name: str) -> None:
    """A bare ring: x doubled in place, count = x's sum. A message: echoed back reversed, with count = -1."""
    shared = SharedArrays(SHAPES, shm_name)
    try:
        while (code := bell.wait_go()) is not None:
            if code == DOUBLE:
                shared.arrays["x"] *= 2
                bell.reply(int(shared.arrays["x"].sum()), False)
                continue
            message = conn.recv()
            if message == "close":
                break
            bell.reply(-1, True)
            conn.send(message[::-1])
    finally:
        shared.close()


@pytest.fixture
def worker():
    shared = SharedArrays(SHAPES)
    bell = Doorbell()
    proc, conn = spawn_worker(_doubler, bell, shared.name)
    yield shared, bell, proc, conn
    stop_workers([conn], [proc], "close", timeout=10, bells=[bell])
    shared.close()


def test_bare_rings_and_large_messages_go_both_ways(worker):
    shared, bell, proc, conn = worker
    shared.arrays["x"][:] = [1, 2, 3, 4]
    for expected in (20, 40, 80):  # 10 doubled, written before each ring, read back after each reply
        ring_all([bell], [conn], [proc], [DOUBLE], "test worker")
        assert await_all([bell], [conn], [proc], "test worker", spin_seconds=0.01) == [None]
        assert bell.count.value == expected
    assert shared.arrays["x"].tolist() == [8, 16, 24, 32]
    big = bytes(range(256)) * 16384  # 4 MiB, sixty-four times a Linux pipe's buffer
    replies = []

    def exchange() -> None:
        ring_all([bell], [conn], [proc], [big], "test worker")
        replies.extend(await_all([bell], [conn], [proc], "test worker", spin_seconds=0.0))

    thread = threading.Thread(target=exchange, daemon=True)  # a send before its ring would wait forever
    thread.start()
    thread.join(timeout=30)
    assert not thread.is_alive(), "the exchange of a large message deadlocked"
    assert replies == [big[::-1]]
    assert bell.count.value == -1


def test_a_worker_killed_while_its_caller_waits_is_named(worker):
    _, bell, proc, conn = worker
    os.kill(proc.pid, signal.SIGKILL)
    proc.join(timeout=10)
    ring_all([bell], [conn], [proc], [DOUBLE], "test worker")
    with pytest.raises(WorkerError, match=rf"^test worker 0 \(pid {proc.pid}\) was killed by SIGKILL"):
        await_all([bell], [conn], [proc], "test worker", spin_seconds=0.0)


_KILLED_CALLER = """
import time
from mhc.sim.pool import PhysicsPool
pool = PhysicsPool(2, workers=2)
print(pool.procs[0].pid, flush=True)  # killed while the worker builds its world, before its first wait
time.sleep(60)
"""


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_a_worker_ends_when_its_caller_is_killed():
    """A caller killed outright (SIGKILL: no close, no atexit) leaves its worker waiting on a doorbell nobody
    will ring: it notices that its parent is no longer the doorbell's maker and ends, instead of living on as an
    orphan, even when the caller died before the worker's first wait."""
    caller = subprocess.Popen([sys.executable, "-c", _KILLED_CALLER], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True, cwd=Path(__file__).parents[1])  # fmt: skip
    worker = int(caller.stdout.readline())
    assert _running(worker)
    caller.kill()
    caller.wait(timeout=10)
    deadline = time.monotonic() + 20
    while _running(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _running(worker), f"worker {worker} outlived its killed caller"
