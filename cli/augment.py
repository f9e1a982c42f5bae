"""Build M+ from a prepared dataset: the index of upper/lower-body combinations (frames are built on demand).

The original clips are always entries; combinations pair the root and legs of one clip with the torso, head and
arms of another. Yaw rotations are applied at sampling time. The index file refers to the dataset file, which
must not change afterwards.

examples:
  mhc augment out/deepmimic.npz -o out/mplus.npz
  mhc augment out/deepmimic.npz -o out/mplus.npz --exclude-lower '*getup*' '*crawl*' '*roll*' --json
  mhc augment out/big.npz -o out/mplus.npz --pairs 2000 --seed 1 --pair-weights uniform
"""

from __future__ import annotations

import time

from cli.common import EXIT_OK, add_json_flag, add_stage_parser, fail, print_json
from mhc.augment import MPlus, build_pairs, save_mplus
from mhc.dataset import load_dataset


def add_parser(subparsers) -> None:
    """Register `mhc augment`."""
    parser = add_stage_parser(
        subparsers, "augment", "build the M+ index (body-part combinations) of a dataset", __doc__
    )
    parser.add_argument("dataset", help="a prepared dataset (.npz)")
    parser.add_argument("-o", "--out", required=True, help="output M+ index (.npz), written atomically")
    parser.add_argument("--pairs", default="all", help="'all' ordered pairs, or how many to sample (default all)")
    parser.add_argument("--seed", type=int, default=0, help="seed for --pairs N")
    parser.add_argument("--pair-weights", choices=["product", "uniform"], default="product",
                        help="entry weight: product of the two clips' weights, or uniform")  # fmt: skip
    parser.add_argument("--exclude-lower", nargs="*", default=[], metavar="PATTERN", help="clips never used for legs")
    parser.add_argument("--exclude-upper", nargs="*", default=[], metavar="PATTERN", help="clips never used for arms")
    add_json_flag(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Build and write the index; print the sizes and the time."""
    start = time.perf_counter()
    try:
        dataset = load_dataset(args.dataset)
        index = build_pairs(dataset, args.pairs if args.pairs == "all" else int(args.pairs), args.seed,
                            args.pair_weights, tuple(args.exclude_lower), tuple(args.exclude_upper))  # fmt: skip
        save_mplus(args.out, args.dataset, index)
    except (ValueError, OSError) as exc:
        return fail(str(exc))
    sizes = MPlus(dataset, index).sizes()
    sizes.update(out=args.out, seconds=time.perf_counter() - start)
    if args.json:
        print_json(sizes)
    else:
        print(f"M+: {sizes['clips']} clips, {sizes['entries']} entries ({sizes['combinations']} combinations), "
              f"{sizes['frames']} frames; {sizes['materialised_bytes'] / 2**20:.1f} MiB if materialised, built on "
              f"demand instead; wrote {args.out} in {sizes['seconds']:.2f} s")  # fmt: skip
    return EXIT_OK
