"""Silencing what PyBullet writes straight to the process's stdout and stderr (its build banner at import, the
URDF importer's warnings), which Python's own redirection cannot catch."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys


@contextlib.contextmanager
def silenced_output(fds: tuple[int, ...] = (1, 2)):
    """While inside, everything written to the file descriptors fds (Python's and C's) goes to /dev/null."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in fds]
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in fds:
        os.dup2(devnull, fd)
    os.close(devnull)
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        ctypes.CDLL(None).fflush(None)  # C's stdio buffers, while they still point at /dev/null
        for fd, copy in zip(fds, saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
