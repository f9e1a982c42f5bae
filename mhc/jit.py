"""What mhc's numba loops share (mhc.sim.dynamics, stable_pd, world and bullet_api; mhc.env.actions, step_kernel and
observation_kernel): their decorators and the joint-kind codes of their tables.

error_model numpy: a blown-up state gives NaN, not an exception (the env detects and resets it). cache: compiled
once (~10 s for the dynamics), then loaded from beside the module. Helpers are inlined (`compiled_inline`): called,
each array view they take costs two atomic reference counts (58 % of the stable PD's time before).

numba's cache is invalidated only by a change to the file a cached function is defined in, not by a change to a
compiled function or a global it uses from another file (numba 0.68, the version here): after editing such a piece,
delete the users' caches (`__pycache__/*.nbi`, `*.nbc`; `make clean` does). So each module's loops call only helpers
of their own file, or name the modules whose loops they call (`compiled_after`: mhc.sim.stable_pd's, which call
mhc.sim.dynamics' and mhc.sim.bullet_api's), and the codes below never change.

A fresh machine compiles them all on first use (~45 s, silently: numba says nothing), so the commands that build
an env say so first where `uncached_kernels` finds loops with no cached copy.
"""

from __future__ import annotations

import os

import numba

_njit = numba.njit(cache=True, error_model="numpy")
compiled_inline = numba.njit(cache=True, error_model="numpy", inline="always")
_KERNELS: list = []  # every `compiled` loop of the modules imported so far


def compiled(function):
    """A numba loop, compiled on first call and cached beside its module (see above)."""
    kernel = _njit(function)
    _KERNELS.append(kernel)
    return kernel


def compiled_after(*modules):
    """`compiled` for a loop that calls the loops of other modules: numba's cache would keep its copy after their
    files change (see above), so a copy older than any of those files is dropped, and the loop compiled again."""

    def decorate(function):
        kernel = compiled(function)
        index = _index_path(kernel)
        newest = max(os.path.getmtime(m.__file__) for m in modules)
        try:
            if index is not None and newest > os.path.getmtime(index):
                os.remove(index)
        except OSError:  # no copy, another process (a worker starting beside it) dropped it, or a read-only cache
            pass
        return kernel

    return decorate


def _index_path(kernel) -> str | None:
    """Where numba keeps the kernel's cache index, through its (private) cache object; None where that object is
    laid out otherwise."""
    try:
        return kernel._cache._cache_file._index_path  # numba 0.5x-0.6x
    except AttributeError:
        return None


def uncached_kernels(kernels=None) -> list[str]:
    """Names of the loops (of `kernels`, default every `compiled` one imported) that numba's cache holds no copy
    of, so that their first call compiles them. Best effort: it looks for each one's cache index file through
    numba's own (private) cache object, and finds none missing where that object is laid out otherwise."""
    missing = []
    for kernel in _KERNELS if kernels is None else kernels:
        index = _index_path(kernel)
        if index is None:
            return []
        if not os.path.exists(index):
            missing.append(kernel.__name__)
    return missing


def first_compile_note() -> str | None:
    """What to say before the loops imported so far are first used, where some have no cached copy (None where
    all have): the commands print it, the trainer logs it."""
    missing = uncached_kernels()
    return f"compiling {len(missing)} numba kernels, once on this machine (~45 s; cached after)" if missing else None


# a body's joint in the loops' tables
FIXED, BALL, HINGE = 0, 1, 2
