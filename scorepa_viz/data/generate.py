"""Generate a split of synthetic shapes: seeded, one independent seed per shape."""

from __future__ import annotations

from typing import Iterable, Iterator

import numpy as np

from .granularity import COARSE_P, merge_parts
from .process import ShapeRecord, process_raw_shape
from .synthetic import generate_raw_shape


def shape_seed(seed: int, index: int) -> np.random.SeedSequence:
    """Shape `index` of a split seeded `seed`: independent of how many shapes the split has."""
    return np.random.SeedSequence([seed, index])


def generate_record(category: str, seed: int, index: int, coarse_p: float = COARSE_P,
                    family: str | None = None, exclude_families: Iterable[str] = ()) -> ShapeRecord:
    """Shape `index` of the split seeded `seed`, processed into the dataset conventions.

    coarse_p: chance that its touching parts are merged into compound parts (data.granularity).
    family: only this family (None: any).
    exclude_families: family names never drawn (held-out families); the rest keep their weights.
    """
    gen_seed, proc_seed, merge_seed = shape_seed(seed, index).spawn(3)
    raw = generate_raw_shape(category, np.random.default_rng(gen_seed), family, exclude=exclude_families)
    raw = merge_parts(raw, np.random.default_rng(merge_seed), coarse_p)
    return process_raw_shape(raw, shape_id=f"{category}_{seed}_{index:05d}",
                             seed=int(proc_seed.generate_state(1)[0]))


def generate_records(category: str, num: int, seed: int, start: int = 0, coarse_p: float = COARSE_P,
                     exclude_families: Iterable[str] = ()) -> Iterator[ShapeRecord]:
    """Shapes start .. start + num - 1 of the split seeded `seed`, none of a family in exclude_families."""
    for i in range(start, start + num):
        yield generate_record(category, seed, i, coarse_p, exclude_families=exclude_families)
