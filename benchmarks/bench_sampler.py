"""Print episode-sampler throughput (episodes/s assembled, one core) on the embedded dataset's M+.

Target (issue 3): >= 2,000 episodes/s (L = 300 frames, pieces of 120-240, masks, 10 % fallen starts).
usage: python benchmarks/bench_sampler.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

from mhc.augment import mplus_from_dataset
from mhc.episodes import EpisodeSampler
from mhc.prepare import expand_inputs, prepare, resolve_manifest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0, help="time per batch size")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, 1 thread"
    )
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    mplus = mplus_from_dataset(dataset)
    start = time.perf_counter()
    for k in range(len(mplus)):
        mplus.get(k)
    print(f"M+: {len(mplus)} entries, all combinations built in {time.perf_counter() - start:.2f} s (then cached)")
    fallen = torch.stack(
        [dataset.get("humanoid3d_getup_faceup").frames[0], dataset.get("humanoid3d_getup_facedown").frames[0]]
    )
    sampler = EpisodeSampler(mplus, fallen=fallen, seed=0)
    for batch in (1, 16, 64, 256):
        sampler.sample(batch)
        count, start = 0, time.perf_counter()
        while time.perf_counter() - start < args.seconds:
            sampler.sample(batch)
            count += batch
        print(f"batch {batch:>4}: {count / (time.perf_counter() - start):8.0f} episodes/s")


if __name__ == "__main__":
    main()
