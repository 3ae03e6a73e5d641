"""Glue between a trained network, a padded batch and a sampler: K assemblies per shape."""

from __future__ import annotations

from typing import Callable, Iterator

import torch

from .data.dataset import Batch
from .model import Condition, ScoreNet
from .samplers import SamplerConfig, Step, initial_state, sample_final, sample_steps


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
