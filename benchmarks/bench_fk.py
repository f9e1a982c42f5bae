"""Print batched FK throughput (ours vs pytorch-kinematics) on CPU (and GPU if present) and prepare-data's time.

Targets (issue 2): FK >= 1 M frames/s on one core in batches; the embedded dataset prepared in under 10 s.
usage: python benchmarks/bench_fk.py [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytorch_kinematics as pk
import torch

from mhc.humanoid import spec
from mhc.humanoid.urdf import build_kinematic_urdf
from mhc.kinematics import dof_to_joint_quat, dof_to_urdf_angles, forward_kinematics
from mhc.rotations import quat_normalize


def _rate(fn, frames: int, repeats: int = 5) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return frames * repeats / (time.perf_counter() - start)


def bench_ours(batch: int, device: str, compiled: bool = False) -> float:
    dof = torch.randn(batch, spec.NUM_DOFS, device=device)
    root_pos, root_quat = torch.randn(batch, 3, device=device), quat_normalize(torch.randn(batch, 4, device=device))
    joint_quat = dof_to_joint_quat(dof)

    def run():
        forward_kinematics(root_pos, root_quat, joint_quat, compiled=compiled)
        if device == "cuda":
            torch.cuda.synchronize()

    return _rate(run, batch)


def _sample(batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    dof = torch.randn(batch, spec.NUM_DOFS, generator=g)
    return (
        torch.randn(batch, 3, generator=g),
        quat_normalize(torch.randn(batch, 4, generator=g)),
        dof_to_joint_quat(dof),
    )


def bench_pk(batch: int) -> float:
    chain = pk.build_chain_from_urdf(build_kinematic_urdf())
    angles = dof_to_urdf_angles(torch.randn(batch, spec.NUM_DOFS))
    return _rate(lambda: chain.forward_kinematics(angles), batch, repeats=2)


def bench_prepare() -> float:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        cmd = [
            sys.executable,
            "-m",
            "cli.main",
            "prepare-data",
            "--dataset",
            "deepmimic",
            "-o",
            str(Path(tmp) / "d.npz"),
        ]
        subprocess.run(cmd, check=True, capture_output=True, cwd=Path(__file__).resolve().parent.parent)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: per-core figures)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{args.threads} thread(s)")  # fmt: skip
    for batch in (1_000, 10_000, 100_000):
        print(f"FK ours              batch {batch:>7}: {bench_ours(batch, 'cpu') / 1e6:6.2f} M frames/s (cpu)")
    start = time.perf_counter()
    eager, _ = forward_kinematics(*(x[:1000] for x in _sample(1000)))
    fused, _ = forward_kinematics(*_sample(1000)[:3], compiled=True)
    print(
        f"torch.compile of the FK kernel: {time.perf_counter() - start:.1f} s (cached by inductor after the first run)"
    )
    print(f"  compiled vs eager max |diff|: {(eager - fused).abs().max().item():.2e} m")
    for batch in (10_000, 100_000):
        print(
            f"FK ours, compiled    batch {batch:>7}: {bench_ours(batch, 'cpu', compiled=True) / 1e6:6.2f} M frames/s (cpu)"
        )
    if torch.cuda.is_available():
        for batch in (100_000, 1_000_000):
            print(f"FK ours              batch {batch:>7}: {bench_ours(batch, 'cuda') / 1e6:6.2f} M frames/s (cuda)")
    for batch in (1_000, 10_000):
        print(f"FK pytorch-kinematics batch {batch:>6}: {bench_pk(batch) / 1e3:6.1f} k frames/s (cpu)")
    print(f"prepare-data --dataset deepmimic (15 clips, incl. process start): {bench_prepare():.2f} s")


if __name__ == "__main__":
    main()
