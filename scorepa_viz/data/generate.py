"""Generate a split of synthetic shapes: seeded, one independent seed per shape."""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
from functools import partial
from typing import Iterable, Iterator, Literal, get_args

import numpy as np

from .granularity import COARSE_P, merge_parts, split_parts
from .process import ShapeRecord, process_raw_shape
from .synthetic import GENERATORS, MAX_PARTS, MIN_PARTS, compose_draft, generate_raw_shape


def shape_seed(seed: int, index: int) -> np.random.SeedSequence:
    """Shape `index` of a split seeded `seed`: independent of how many shapes the split has."""
    return np.random.SeedSequence([seed, index])


Merge = Literal["two-way", "to-count", "v4"]  # how the grammar brings a shape to its drawn part count (generate_record)
MERGES: tuple[str, ...] = get_args(Merge)
DEFAULT_MERGE = MERGES[0]


def generate_record(category: str, seed: int, index: int, coarse_p: float = COARSE_P,
                    family: str | None = None, exclude_families: Iterable[str] = (), generator: str = "grammar",
                    held_out: Iterable[str] = (), required: Iterable[str] = (), merge: str = DEFAULT_MERGE) -> ShapeRecord:
    """Shape `index` of the split seeded `seed`, processed into the dataset conventions.

    coarse_p: chance that its touching parts are merged into compound parts (data.granularity).
    generator: "grammar" (the compositional generator) or "families" (the templates of splits v1-v3).
    held_out, required: the grammar's "slot=option" tags never drawn, and always drawn.
    merge (grammar): "two-way" merges a shape above its drawn part count until it is at or below
    it, and cuts parts of one below it into pieces until it is at it or nothing is left to cut
    (data.granularity.split_parts); "to-count" merges as two-way does and leaves the rest whole
    (the training data of the releases of 2026-12-24); "v4" (test splits v4) always merges a shape
    above its count (each applicable rule with chance RULE_P) and the rest with chance coarse_p,
    which overshoots, so coarse shapes outnumber fine ones.
    family: only this family (None: any); exclude_families: families never drawn (held-out
    families), the rest keep their weights. Both for the families generator only.
    """
    gen_seed, proc_seed, merge_seed = shape_seed(seed, index).spawn(3)
    rng = np.random.default_rng(gen_seed)
    if generator == "families":
        raw = merge_parts(generate_raw_shape(category, rng, family, exclude=exclude_families),
                          np.random.default_rng(merge_seed), coarse_p)
    elif generator == "grammar":
        if family is not None or tuple(exclude_families):
            raise ValueError("families are the families generator's: pass generator='families', "
                             "or hold out grammar options instead")
        _, _, raw = grammar_shape(category, rng, np.random.default_rng(merge_seed), tuple(held_out), tuple(required),
                                  merge, coarse_p)
    else:
        raise ValueError(f"unknown generator {generator!r}; choose one of {', '.join(GENERATORS)}")
    return process_raw_shape(raw, shape_id=f"{category}_{seed}_{index:05d}",
                             seed=int(proc_seed.generate_state(1)[0]))


def grammar_shape(category: str, rng: np.random.Generator, merge_rng: np.random.Generator,
                  held_out: tuple[str, ...] = (), required: tuple[str, ...] = (), merge: str = DEFAULT_MERGE,
                  coarse_p: float = COARSE_P):
    """(part count drawn, parts generated, the RawShape merged or cut to `merge`'s rule): a grammar shape
    before processing."""
    if merge not in MERGES:
        raise ValueError(f"unknown merge {merge!r}; choose one of {', '.join(MERGES)}")
    raw, drawn = even_part_counts(category, rng, held_out, required, TWO_WAY_TRIES if merge == "two-way" else EVEN_TRIES)
    if merge == "two-way" and len(raw.parts) < drawn:
        return drawn, len(raw.parts), split_parts(raw, merge_rng, drawn)
    if merge in ("two-way", "to-count"):
        return drawn, len(raw.parts), merge_parts(raw, merge_rng, target=drawn)
    if len(raw.parts) > drawn:  # v4: above its drawn count, every rule may fire
        coarse_p = 1.0
    return drawn, len(raw.parts), merge_parts(raw, merge_rng, coarse_p)


def grammar_part_counts(category: str, num: int, seed: int, merge: str = DEFAULT_MERGE) -> np.ndarray:
    """(num, 3) int: part count drawn, generated, and after merging or cutting, of grammar shapes
    0 .. num - 1 of split `seed`.

    The counts a split of `data generate` will have, without the cost of processing the shapes.
    """
    rows = []
    for i in range(num):
        gen_seed, _, merge_seed = shape_seed(seed, i).spawn(3)
        drawn, made, raw = grammar_shape(category, np.random.default_rng(gen_seed), np.random.default_rng(merge_seed),
                                         merge=merge)
        rows.append((drawn, made, len(raw.parts)))
    return np.array(rows, dtype=int)


EVEN_TRIES = 8  # compositional shapes drawn per record, the one nearest its drawn part count kept
# two-way: after EVEN_TRIES, more draws while the nearest shape is still below its count, as cutting
# cannot reach every count (lamps have few convex parts to cut). Above its count a shape is merged
# down instead (merge_parts with a target): nearer the count, though not always onto it.
TWO_WAY_TRIES = 24


def even_part_counts(category: str, rng: np.random.Generator, held_out: tuple[str, ...],
                     required: tuple[str, ...], tries: int = EVEN_TRIES):
    """(a compositional shape, the part count drawn for it): counts drawn uniform on 2..20.

    Plans have the part counts their options give (most chairs 8-15): left alone, a split has few
    coarse and few very fine shapes. So a count is drawn first, then up to `tries` shapes, and
    the nearest kept; past EVEN_TRIES draws only while the nearest is below the count. One still
    above its count is cut coarse by merging, one below fine by cutting (grammar_shape).
    """
    target = int(rng.integers(MIN_PARTS, MAX_PARTS + 1))
    best = None
    for k in range(tries):  # drafts: only the one kept is finished (its edges rounded)
        draft = compose_draft(category, rng, held_out, required)
        if best is None or abs(draft.count - target) < abs(best.count - target):
            best = draft
        if best.count == target or (k + 1 >= EVEN_TRIES and best.count > target):
            break
    return best.finish(), target


def generate_records(category: str, num: int, seed: int, start: int = 0, coarse_p: float = COARSE_P,
                     exclude_families: Iterable[str] = (), generator: str = "grammar", held_out: Iterable[str] = (),
                     required: Iterable[str] = (), merge: str = DEFAULT_MERGE) -> Iterator[ShapeRecord]:
    """Shapes start .. start + num - 1 of the split seeded `seed` (see generate_record for the options)."""
    for i in range(start, start + num):
        yield generate_record(category, seed, i, coarse_p, exclude_families=exclude_families, generator=generator,
                              held_out=held_out, required=required, merge=merge)


def usable_workers(workers: int, num: int) -> int:
    """The processes worth starting for `num` shapes: `workers`, at most one per core and one per shape.

    Raises ValueError for fewer than one (a user's --workers 0 must not quietly mean "one").
    """
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    return max(1, min(workers, os.cpu_count() or 1, num))


def _worker_init() -> None:
    """In each generator process: die with the parent, leave Ctrl-C to it.

    A worker must never outlive its command, however the command ends (a SIGKILL included): Linux's
    parent-death signal ends it when the parent goes. SIGINT is the parent's to handle (it stops the
    pool); SIGTERM takes the default action, so `pool.terminate()` ends a worker at once.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the pool's own terminate() still ends the workers
        pass
    if os.getppid() == 1:  # the parent died before prctl took effect
        os._exit(0)


def generate_parallel(category: str, num: int, seed: int, workers: int = 1,
                      exclude_families: Iterable[str] = (), generator: str = "grammar", held_out: Iterable[str] = (),
                      required: Iterable[str] = (), merge: str = DEFAULT_MERGE) -> Iterator[ShapeRecord]:
    """Shapes 0 .. num - 1 of the split seeded `seed`, in order, from up to `usable_workers` processes.

    The same shapes as `generate_records`, whatever the number of workers (each depends on (seed, i) only).
    """
    workers = usable_workers(workers, num)
    options = dict(exclude_families=tuple(exclude_families), generator=generator, held_out=tuple(held_out),
                   required=tuple(required), merge=merge)
    if workers == 1:
        yield from generate_records(category, num, seed, **options)
        return
    pool = mp.get_context("fork").Pool(workers, initializer=_worker_init)
    try:
        yield from pool.imap(partial(generate_record, category, seed, **options), range(num), chunksize=8)
        pool.close()
    finally:
        pool.terminate()  # also on an interrupt or an error: no worker is left behind
        pool.join()
