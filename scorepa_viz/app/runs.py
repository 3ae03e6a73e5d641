"""A sampling run of one session without its threads or drawing: sampler rows stepped in turn, every update recorded."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator

import torch

from ..assemble import assemble_steps
from ..model import ScoreNet
from ..samplers import SamplerConfig, Step, initial_state
from .trace import RunTrace, RunScores, ShapeTruth, score_recording
from .resources import PreparedShape


@dataclass(frozen=True)
class Job:
    """What to sample: K assemblies of `shape` from `seed`, one row per (name, config)."""

    shape: PreparedShape
    k: int
    seed: int
    lanes: tuple[tuple[str, SamplerConfig], ...]


@dataclass(frozen=True)
class RunResult:
    """What the last run left: its state, one RunTrace and (when scored) one RunScores per sampler row."""

    state: str  # idle | sampling | metrics | done | stopped | error
    shape: PreparedShape | None
    recordings: tuple[RunTrace, ...]
    scores: tuple[RunScores, ...]
    stats: dict[str, float]


class Run:
    """The rows of a Job, each a sampler generator and the RunTrace its updates land in."""

    def __init__(self, job: Job, model: ScoreNet):
        shape, K, sde = job.shape, job.k, model.sde
        valid = shape.valid.expand(K, -1)  # (K, P)
        gen = torch.Generator().manual_seed(job.seed)
        with torch.inference_mode():
            x_T = initial_state(sde, valid, gen)  # (K, P, 6)
            cond = shape.cond.repeat(K)
        # Every row continues from the same generator state: "Compare" rows share x_T, and each row
        # reproduces what its sampler alone would draw with this seed.
        after_prior = gen.get_state()
        self._rows: list[tuple[Iterator[Step], RunTrace, dict]] = []
        for name, cfg in job.lanes:
            g = torch.Generator()
            g.set_state(after_prior)
            box: dict[str, torch.Tensor] = {}  # the last score, so each frame can show it
            steps = assemble_steps(model, None, cfg, K, g, condition=(cond, valid), x_T=x_T,
                                   on_score=lambda s, box=box: box.__setitem__("score", s))
            sigma_T = float(sde.marginal_std(torch.tensor(cfg.t0, dtype=torch.float64)))
            self._rows.append((iter(steps), RunTrace.start(name, cfg, x_T, sigma_T), box))
        self._active = list(self._rows)
        self.recordings = [rec for _, rec, _ in self._rows]

    @property
    def total(self) -> int:
        """Updates of the longest row."""
        return max(rec.x.shape[0] for rec in self.recordings) - 1

    @property
    def updates(self) -> int:
        """Updates recorded so far, all rows together."""
        return sum(rec.n_updates for rec in self.recordings)

    def advance(self) -> bool:
        """One update of every unfinished row, recorded; False once every row has finished."""
        with torch.inference_mode():
            for row in list(self._active):
                step = next(row[0], None)
                if step is None:
                    self._active.remove(row)
                    continue
                row[1].append(step, row[2].get("score"))
        return bool(self._active)


def score_run(recordings: list[RunTrace], truth: ShapeTruth, frames, cancelled: Callable[[], bool]) -> list[RunScores]:
    """Each row's scores at `frames` (recording.score_recording); raises Cancelled when `cancelled()` turns true."""
    return [score_recording(rec, truth, frames, cancelled=cancelled) for rec in recordings]
