"""Time the data generator: shapes per second on one core, per category and generator, and where the time goes.

Issue 25's throughput target: at least 50 chairs per second per core, or files of at least 20 000
shapes per category pre-generated with --workers. One process, no workers, shapes 0 .. --shapes - 1
of seed 0 (each shape generated, processed into the dataset conventions and merged, as
`scorepa-viz data generate` does); --profile adds the functions that take the most time.

    python benchmarks/generator.py --shapes 40
    python benchmarks/generator.py --shapes 40 --generator grammar --merge to-count
    python benchmarks/generator.py --shapes 40 --category chair --profile
    python benchmarks/generator.py --histogram 300

--histogram N prints instead the part-count histogram of N grammar shapes of the test seed per
category, for each merge (issue 25 asks for 2-20 parts, about as many coarse shapes as fine).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np
import torch

from scorepa_viz.data.generate import DEFAULT_MERGE, MERGES, generate_record, grammar_part_counts
from scorepa_viz.paths import TEST_SPLIT_SEED

CATEGORIES = ("chair", "table", "lamp")
GENERATORS = ("grammar", "families")


def shapes_per_second(category: str, generator: str, shapes: int, merge: str = DEFAULT_MERGE) -> float:
    kw = {"merge": merge} if generator == "grammar" else {}
    generate_record(category, 0, 10_000, generator=generator, **kw)  # imports and caches warm
    start = time.perf_counter()
    for i in range(shapes):
        generate_record(category, 0, i, generator=generator, **kw)
    return shapes / (time.perf_counter() - start)


def print_histograms(categories, shapes: int) -> None:
    print(f"part counts of {shapes} grammar shapes (seed {TEST_SPLIT_SEED}); an even split has "
          f"{shapes * 6 / 19:.0f} / {shapes * 7 / 19:.0f} / {shapes * 6 / 19:.0f} at 2-7 / 8-14 / 15-20")
    for category in categories:
        for merge in MERGES:
            counts = grammar_part_counts(category, shapes, TEST_SPLIT_SEED, merge)[:, 2]
            bins = np.bincount(counts, minlength=21)[2:21]
            print(f"{category:<6} {merge:<9} 2-7 {(counts <= 7).sum():>4}  8-14 {((counts >= 8) & (counts <= 14)).sum():>4}"
                  f"  15-20 {(counts >= 15).sum():>4}  mean {counts.mean():5.1f}  by count 2..20: {bins.tolist()}",
                  flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", type=int, default=40, help="shapes timed per category and generator")
    parser.add_argument("--category", choices=CATEGORIES, action="append", help="default: all three")
    parser.add_argument("--generator", choices=GENERATORS, action="append", help="default: both")
    parser.add_argument("--merge", choices=MERGES, default=DEFAULT_MERGE, help="the grammar's merge (default: %(default)s)")
    parser.add_argument("--profile", action="store_true", help="also print the 12 costliest functions")
    parser.add_argument("--histogram", type=int, metavar="N", help="print part-count histograms of N shapes instead")
    args = parser.parse_args()
    torch.set_num_threads(1)  # the generator is numpy and scipy; one core
    if args.histogram:
        print_histograms(args.category or CATEGORIES, args.histogram)
        return
    print(f"{'category':<8} {'generator':<9} {'shapes/s/core':>13} {'s/shape':>8}   (target: 50 chairs/s/core; "
          f"grammar --merge {args.merge})")
    for category in args.category or CATEGORIES:
        for generator in args.generator or GENERATORS:
            profile = cProfile.Profile() if args.profile else None
            if profile:
                profile.enable()
            rate = shapes_per_second(category, generator, args.shapes, args.merge)
            print(f"{category:<8} {generator:<9} {rate:>13.2f} {1 / rate:>8.3f}", flush=True)
            if profile:
                profile.disable()
                pstats.Stats(profile).sort_stats("tottime").print_stats(12)


if __name__ == "__main__":
    main()
