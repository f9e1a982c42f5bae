"""This checkout's env against another commit's, measured in one process: the other commit's `mhc` package is
imported under another name (mhc_before), and the two envs and the bare loop alternate in 0.5 s slices, so all
three share the machine's moments. The bare loop is bench_env.ReplayLoop, this checkout's env's PyBullet work
replayed with no env logic, with PyBullet's own stable PD call as in bench_env.py, whatever the envs use (stops 17
and 18 measured against the settled bench_env.BareLoop, which flatters the env). Separate bench_env runs here drift by 10 % and more, and the env / bare ratio itself moves with the
machine's state (P = 1, N = 64 against the settled loop: 0.78 one day, 0.84-0.92 another, for the same code), so
a change to the env is measured this way.

Both envs step uniform random actions with episodes from their own package's M+ sampler (the same seeds) over
this checkout's embedded DeepMimic dataset. mode "in-process" (one HumanoidVecEnv of N envs, against one bare loop),
"sharded" (a ShardedVecEnv of 2 shards x N, one in this process and one in a worker, against two bare loops side
by side, per core), "physics" (a HumanoidVecEnv of 2 x N envs whose PyBullet is split over this process and a
physics worker, against the same two loops) or "collect" (the sharded env stepped by its collect, as bench_env's
CollectLoop; both commits need it). Prints the medians over the slices of this / before, this / bare and before /
bare.

The env built (and run) first in a process runs slower: the same code against itself gave this / before 0.949
built first and 1.014-1.024 built second (in-process, N = 64). So by default (--order both) the comparison runs
twice, in two processes, each env first once, and prints both and their geometric mean.
usage: python benchmarks/bench_env_ab.py [--against REV] [--mode in-process|sharded|physics|collect] [--n 64]
       [--seconds 10] [--order both|this-first|before-first]
example: python benchmarks/bench_env_ab.py --against HEAD~2 --mode sharded   (~3 min)
"""

from __future__ import annotations

import argparse
import importlib
import io
import pickle
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import torch
from bench_env import CollectLoop, EnvLoop, LoopWorkers, ReplayLoop, interleaved

from mhc.augment import MPlus, build_pairs
from mhc.env.vec_env import EnvConfig
from mhc.episodes import EpisodeSampler, shard_seeds
from mhc.prepare import expand_inputs, prepare, resolve_manifest
from mhc.sim.world import PhysicsConfig

REPO = Path(__file__).resolve().parent.parent
BEFORE = "mhc_before"
MODULES = {"augment": "augment", "episodes": "episodes", "vec_env": "env.vec_env", "sharded": "env.sharded"}


def export_package(rev: str, into: Path) -> None:
    """The `mhc` package of commit `rev` written under `into` as BEFORE, its imports of itself renamed."""
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", rev, "mhc"], capture_output=True, check=False
    )
    if archive.returncode != 0:
        sys.exit(f"bench_env_ab: git archive {rev}: {archive.stderr.decode().strip()}")
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(into, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))  # filter: 3.10.12+
    (into / "mhc").rename(into / BEFORE)
    for path in (into / BEFORE).rglob("*.py"):
        text = re.sub(r"\b(from|import) mhc(?=[. ])", rf"\1 {BEFORE}", path.read_text())
        path.write_text(text)


def load(package: str) -> dict:
    """The modules of MODULES from a package ("mhc" or BEFORE)."""
    return {name: importlib.import_module(f"{package}.{module}") for name, module in MODULES.items()}


def build_env(package: dict, dataset, mode: str, n: int):
    """mode's env from a package's modules (see load)."""
    mplus = package["augment"].MPlus(dataset, package["augment"].build_pairs(dataset, 64))
    for entry in range(len(mplus)):  # built on first use: build them all before any timing
        mplus.get(entry)
    samplers = [package["episodes"].EpisodeSampler(mplus, p_fallen=0.0, seed=seed) for seed in shard_seeds(0, 2)]
    config = package["vec_env"].EnvConfig(compiled=True)
    if mode in ("sharded", "collect"):
        return package["sharded"].ShardedVecEnv(2 * n, samplers, config)
    return package["vec_env"].HumanoidVecEnv(2 * n if mode == "physics" else n, samplers[0], config,
                                             workers=2 if mode == "physics" else 1)  # fmt: skip


ORDERS = ("both", "this-first", "before-first")


def both_orders(argv: list[str]) -> None:
    """The comparison in two processes, each env built and run first once; prints both and their geometric mean."""
    ratios = []
    for order in ORDERS[1:]:
        run = subprocess.run([sys.executable, __file__, *argv, "--order", order], capture_output=True, text=True,
                             check=False)  # fmt: skip
        if run.returncode != 0:
            sys.exit(f"bench_env_ab --order {order} failed: {run.stderr.strip()[-500:]}")
        lines = [line for line in run.stdout.splitlines() if line.strip()]
        print("\n".join(lines[-2:]))
        ratios.append(float(re.search(r"this / before ([0-9.]+)", lines[-1]).group(1)))
    print(f"this / before, geometric mean of the two orders: {(ratios[0] * ratios[1]) ** 0.5:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--against", default="HEAD", help="the commit to compare with (default HEAD)")
    parser.add_argument("--mode", default="in-process", choices=("in-process", "sharded", "physics", "collect"))
    parser.add_argument("--n", type=int, default=64, help="envs (per worker in the modes over 2 workers)")
    parser.add_argument("--seconds", type=float, default=10.0, help="seconds of each, in 0.5 s slices")
    parser.add_argument("--order", default="both", choices=ORDERS, help="which env is built and run first")
    args = parser.parse_args()
    if args.n < 1:
        parser.error(f"--n must be at least 1, got {args.n}")
    if args.order == "both":
        both_orders(sys.argv[1:])
        return
    torch.set_num_threads(1)
    dataset, _ = prepare(expand_inputs([str(resolve_manifest("deepmimic"))]))
    with tempfile.TemporaryDirectory() as scratch:
        export_package(args.against, Path(scratch))
        sys.path.insert(0, scratch)  # spawned workers get this path too
        workers = 1 if args.mode == "in-process" else 2
        mplus = MPlus(dataset, build_pairs(dataset, 64))
        bare_physics = PhysicsConfig(stable_pd_solver="bullet")
        replay = (args.n, pickle.dumps(EpisodeSampler(mplus, p_fallen=0.0, seed=0)), EnvConfig(physics=bare_physics))
        bare = LoopWorkers(ReplayLoop, replay, 2) if workers == 2 else ReplayLoop(*replay)
        packages = {"this": "mhc", "before": BEFORE}
        first = [name for name in packages if args.order.startswith(name)]
        loop_class = CollectLoop if args.mode == "collect" else EnvLoop
        loops = {name: loop_class(build_env(load(packages[name]), dataset, args.mode, args.n))
                 for name in first + [name for name in packages if name not in first]}  # fmt: skip
        loops["bare"] = bare
        try:
            rates = interleaved(loops, args.seconds)
        finally:
            for loop in loops.values():
                loop.close()
    ratio = lambda a, b: statistics.median(x / y for x, y in zip(rates[a], rates[b], strict=True))
    per_core = {name: statistics.median(r) / workers for name, r in rates.items()}
    print(f"{args.mode}, N = {args.n}{' per worker, 2 workers' if workers == 2 else ''}, against {args.against}, "
          f"{args.order.replace('-', ' ')}; "
          f"control steps/s per core: this {per_core['this']:.0f}, before {per_core['before']:.0f}, bare "
          f"{per_core['bare']:.0f}")  # fmt: skip
    print(
        f"this / before {ratio('this', 'before'):.3f}, this / bare {ratio('this', 'bare'):.3f}, before / bare "
        f"{ratio('before', 'bare'):.3f} (medians over {len(rates['bare'])} slices)"
    )


if __name__ == "__main__":
    main()
