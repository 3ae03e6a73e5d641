"""Time the data generator: shapes per second on one core, per category and generator, and where the time goes.

Issue 25's throughput target: at least 50 chairs per second per core, or files of at least 20 000
shapes per category pre-generated with --workers. One process, no workers, shapes 0 .. --shapes - 1
of seed 0 (each shape generated, processed into the dataset conventions and merged, as
`scorepa-viz data generate` does); --profile adds the functions that take the most time.

    python benchmarks/generator.py --shapes 40
    python benchmarks/generator.py --shapes 40 --category chair --profile
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import torch

from scorepa_viz.data.generate import generate_record

CATEGORIES = ("chair", "table", "lamp")
GENERATORS = ("grammar", "families")


def shapes_per_second(category: str, generator: str, shapes: int) -> float:
    generate_record(category, 0, 10_000, generator=generator)  # imports and caches warm
    start = time.perf_counter()
    for i in range(shapes):
        generate_record(category, 0, i, generator=generator)
    return shapes / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", type=int, default=40, help="shapes timed per category and generator")
    parser.add_argument("--category", choices=CATEGORIES, action="append", help="default: all three")
    parser.add_argument("--generator", choices=GENERATORS, action="append", help="default: both")
    parser.add_argument("--profile", action="store_true", help="also print the 12 costliest functions")
    args = parser.parse_args()
    torch.set_num_threads(1)  # the generator is numpy and scipy; one core
    print(f"{'category':<8} {'generator':<9} {'shapes/s/core':>13} {'s/shape':>8}   (target: 50 chairs/s/core)")
    for category in args.category or CATEGORIES:
        for generator in args.generator or GENERATORS:
            profile = cProfile.Profile() if args.profile else None
            if profile:
                profile.enable()
            rate = shapes_per_second(category, generator, args.shapes)
            print(f"{category:<8} {generator:<9} {rate:>13.2f} {1 / rate:>8.3f}", flush=True)
            if profile:
                profile.disable()
                pstats.Stats(profile).sort_stats("tottime").print_stats(12)


if __name__ == "__main__":
    main()
