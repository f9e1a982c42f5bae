"""The env's benchmark scripts run to their end at their smallest sizes. Their figures are not checked (the speed
targets live in the scripts, which print them); a script that no longer runs is what these catch (bench_env_parts
divided by zero for a stop before one did)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.conftest import REPO

SCRIPTS = {
    "bench_env_parts.py": (["--n", "1", "--seconds", "0.3", "--rounds", "1"], "physics (PD + substeps) and reads"),
    "bench_env.py": (["--sizes", "1", "--workers", "1", "--seconds", "0.3"], "    collect"),  # its last env row
}


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_a_benchmark_script_runs_to_its_end(script):
    arguments, expected = SCRIPTS[script]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    command = [sys.executable, str(REPO / "benchmarks" / script), *arguments]
    out = subprocess.run(command, env=env, cwd=REPO, capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    assert expected in out.stdout and "Traceback" not in out.stderr
