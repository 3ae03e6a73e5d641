"""Glue between a trained network, a padded batch and a sampler: K assemblies per shape."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterator

import torch

from .data.dataset import Batch
from .model import Condition, ScoreNet
from .samplers import SamplerConfig, Step, initial_state, sample_final, sample_steps


_POOL: tuple[int, ThreadPoolExecutor] | None = None  # (size, pool): `BlockScore`'s helper threads, shared
_POOL_LOCK = threading.Lock()


def _helpers(n: int) -> ThreadPoolExecutor:
    """The process's pool of helper threads for row blocks, with at least n threads."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL[0] < n:
            _POOL = (n, ThreadPoolExecutor(max_workers=n, thread_name_prefix="scorepa-score"))
        return _POOL[1]


class BlockScore:
    """score(x, t | cond) of a (B, P, 6) batch computed as `blocks` row blocks side by side.

    One shape's K samples make a score evaluation a chain of small matmuls that one core runs about
    as fast as two: intra-op threads barely help (benchmarks/nets.py, 1 and 2 threads). Splitting
    the rows into blocks, one per core (the first in the calling thread, the others in helper
    threads), runs them at once. Each block has its own Condition (`Condition.subset`), so the
    no-grad caches stay per block; the result is the whole batch's to float rounding. Use it under
    no_grad or inference mode (each helper thread enters inference mode itself).
    """

    def __init__(self, model: ScoreNet, cond: Condition, blocks: int):
        B, P = cond.valid.shape
        bounds = torch.arange(B).tensor_split(max(1, min(blocks, B)))
        self.model = model
        self.slices = [slice(int(r[0]), int(r[-1]) + 1) for r in bounds]
        self.conds = [cond.subset(r, P) for r in bounds] if len(bounds) > 1 else [cond]

    def _block(self, i: int, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode():
            rows = self.slices[i]
            return self.model.score(x[rows], t[rows], self.conds[i])

    def __call__(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if len(self.slices) == 1:
            return self.model.score(x, t, self.conds[0])
        pool = _helpers(len(self.slices) - 1)
        others = [pool.submit(self._block, i, x, t) for i in range(1, len(self.slices))]
        first = self._block(0, x, t)
        return torch.cat([first] + [f.result() for f in others])


def encode(model: ScoreNet, batch: Batch, samples: int) -> tuple[Condition, torch.Tensor]:
    """Encode the parts once: (the condition repeated for B * K poses, valid (B * K, P)), shape-major."""
    cond = model.condition(batch.part_pcs, batch.instance, batch.valid).repeat(samples)
    return cond, cond.valid


def score_function(model: ScoreNet, batch: Batch, samples: int):
    """Encode the parts once; return (score_fn for (B * K, P, 6) poses, valid (B * K, P))."""
    cond, valid = encode(model, batch, samples)
    return (lambda x, t: model.score(x, t, cond)), valid


@torch.inference_mode()
def assemble_steps(model: ScoreNet, batch: Batch | None, config: SamplerConfig, samples: int = 1,
                   generator: torch.Generator | None = None, *,
                   condition: tuple[Condition, torch.Tensor] | None = None, x_T: torch.Tensor | None = None,
                   on_score: Callable[[torch.Tensor], None] | None = None) -> Iterator[Step]:
    """Every update of sampling K assemblies of each of B shapes; poses are (B * K, P, 6), shape-major.

    condition: (cond, valid (B * K, P)) already encoded and repeated (then `batch` is not read).
    x_T: the initial state (B * K, P, 6) instead of a draw from `generator` (copied, never changed).
    on_score: called with each score evaluation (B * K, P, 6), e.g. to draw it.
    """
    cond, valid = condition if condition is not None else encode(model, batch, samples)
    x = x_T.clone() if x_T is not None else initial_state(model.sde, valid, generator)

    def score_fn(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        s = model.score(x, t, cond)
        if on_score is not None:
            on_score(s)
        return s

    yield from sample_steps(score_fn, model.sde, x, valid, config, generator)


@torch.inference_mode()
def assemble(model: ScoreNet, batch: Batch, config: SamplerConfig, samples: int = 1,
             generator: torch.Generator | None = None) -> torch.Tensor:
    """Noise-free final poses (B, K, P, 6) of K assemblies per shape; keeps no per-step records."""
    score_fn, valid = score_function(model, batch, samples)
    x = initial_state(model.sde, valid, generator)
    out = sample_final(score_fn, model.sde, x, valid, config, generator)
    B, P = batch.valid.shape
    return out.reshape(B, samples, P, 6)
