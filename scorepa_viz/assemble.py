"""Glue between a trained network, a padded batch and a sampler: K assemblies per shape."""

from __future__ import annotations

from typing import Iterator

import torch

from .data.dataset import Batch
from .model import ScoreNet
from .samplers import SamplerConfig, Step, initial_state, sample_final, sample_steps


def score_function(model: ScoreNet, batch: Batch, samples: int):
    """Encode the parts once; return (score_fn for (B * K, P, 6) poses, valid (B * K, P))."""
    cond = model.condition(batch.part_pcs, batch.instance, batch.valid).repeat(samples)
    return (lambda x, t: model.score(x, t, cond)), cond.valid


@torch.inference_mode()
def assemble_steps(model: ScoreNet, batch: Batch, config: SamplerConfig, samples: int = 1,
                   generator: torch.Generator | None = None) -> Iterator[Step]:
    """Every update of sampling K assemblies of each of B shapes; poses are (B * K, P, 6), shape-major."""
    score_fn, valid = score_function(model, batch, samples)
    x = initial_state(model.sde, valid, generator)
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
