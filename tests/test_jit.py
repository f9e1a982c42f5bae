"""mhc.jit's cache check: a loop is reported uncached until its first call writes numba's cache, and the
commands' note says so on stderr."""

from __future__ import annotations

import importlib.util
import sys

from cli.common import note_first_compile
from mhc import jit

_DOUBLE = "from mhc.jit import compiled\n\n@compiled\ndef double(x):\n    return 2.0 * x\n"


def _fresh_module(tmp_path, name: str, source: str = _DOUBLE):
    """A module with one `compiled` loop, in a folder of its own, so its cache starts empty."""
    path = tmp_path / f"{name}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_a_loop_is_uncached_until_its_first_call_and_the_note_says_so(tmp_path, capsys):
    module = _fresh_module(tmp_path, "mhc_jit_probe")
    try:
        assert jit.uncached_kernels([module.double]) == ["double"]
        assert module.double in jit._KERNELS  # the registry the commands' note reads
        note_first_compile()
        assert "compiling" in capsys.readouterr().err
        assert module.double(1.5) == 3.0
        assert jit.uncached_kernels([module.double]) == []
        assert list((tmp_path / "__pycache__").glob("mhc_jit_probe.double-*.nbi"))  # where the check looked
    finally:
        jit._KERNELS.remove(module.double)
        del sys.modules["mhc_jit_probe"]


def test_a_loop_that_calls_another_modules_loop_is_compiled_again_when_that_file_changes(tmp_path):
    """numba's cache keys a loop on its own file only: a caller's cached copy would keep a changed callee's old
    code. compiled_after drops the caller's copy when a named module's file is newer than it."""
    callee_source = "from mhc.jit import compiled\n\n@compiled\ndef k():\n    return 1\n"
    _fresh_module(tmp_path, "mhc_jit_callee", callee_source)
    caller_source = ("import mhc_jit_callee\nfrom mhc.jit import compiled_after\n\n"
                     "@compiled_after(mhc_jit_callee)\ndef twice():\n    return 2 * mhc_jit_callee.k()\n")  # fmt: skip
    names = ("mhc_jit_callee", "mhc_jit_caller")
    try:
        caller = _fresh_module(tmp_path, "mhc_jit_caller", caller_source)
        assert caller.twice() == 2
        assert jit.uncached_kernels([caller.twice]) == []
        _fresh_module(tmp_path, "mhc_jit_callee", callee_source.replace("return 1", "return 5"))
        caller = _fresh_module(tmp_path, "mhc_jit_caller", caller_source)  # a new process would import it so
        assert jit.uncached_kernels([caller.twice]) == ["twice"]  # its stale copy dropped
        assert caller.twice() == 10
    finally:
        for name in names:
            sys.modules.pop(name, None)
        jit._KERNELS[:] = [k for k in jit._KERNELS if k.py_func.__module__ not in names]


def test_every_loop_of_the_env_is_registered_for_the_check():
    """A loop made with numba.njit directly would compile without the note: each module's own non-inlined loops
    are all in the registry."""
    import numba

    from mhc import augment
    from mhc.env import actions, observation_kernel, step_kernel
    from mhc.sim import bullet_api, dynamics, stable_pd, world

    loops = [v for m in (augment, actions, observation_kernel, step_kernel, dynamics, stable_pd, world, bullet_api)
             for v in vars(m).values() if isinstance(v, numba.core.registry.CPUDispatcher)
             and v.py_func.__module__ == m.__name__ and v.targetoptions.get("inline") != "always"]  # fmt: skip
    assert len(loops) >= 17
    assert all(loop in jit._KERNELS for loop in loops), [loop.__name__ for loop in loops if loop not in jit._KERNELS]
