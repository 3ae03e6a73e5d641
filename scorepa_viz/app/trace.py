"""What a sampling run leaves behind: every update's poses, and the metrics of its samples.

A `RunTrace` holds one sampler's run of K samples of one shape as frames: frame 0 is the prior
draw x_T, frame i (1..n_updates) the i-th `Step` of the sampler. Memory is tiny next to a browser
tab: (frames, K, P, 6) float32 twice plus the score translation, e.g. 550 x 10 x 20 x 15 x 4 B = 6.6 MB.
No viser here: the session draws from it, tests read it.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field

import numpy as np
import torch

from ..geometry import pose6_to_pose7
from ..metrics import QDS_TAU, MetricsCancelled, assembly_metrics, contact_checks, qds_wqds, shape_chamfer
from ..samplers import SamplerConfig, Step

PHASE_LABELS = {
    "prior": "initial noise x_T",
    "corrector": "corrector step",
    "predictor": "predictor step",
    "final-corrector": "final correction",
    "final-predictor": "final prediction",
    "ode": "ODE step",
}

# What the sampler is doing, in two levels (plain words, then the update's equations), in the order
# the code runs: at each time step the C correctors, then the predictor; FPC then adds C_F final
# correctors at the smallest σ and one noise-free prediction. Keyed by stage, not by update: with
# C = 1 corrector and predictor alternate every update, and a caption that flipped between them 50
# times a second could not be read. The viewer's caption, the video's and the replay's all read it.
# S is the trained score S_θ(x, t | P); z fresh unit Gaussian noise; {k}, {N}, {C_F} are filled in.
NARRATION = {
    "prior": ("Start: every part's pose is drawn from wide Gaussian noise. Nothing is assembled yet.",
              "x_T ~ N(0, σ(1)² I)"),
    "pc": ("Step {k} of {N}: the corrector nudges every pose along the learned score at this noise level "
           "(a Langevin step, sized by r), then the predictor follows the score down to the next, lower level.",
           "corrector: ε = 2 (r ‖z‖ / ‖S‖)²,  x ← x + ε S + √(2ε) z     "
           "predictor: x ← x + g(t)² S Δt + g(t) √Δt z"),
    "predictor": ("Step {k} of {N}: the predictor follows the learned score down to the next, lower noise level "
                  "and adds that step's share of noise (a reverse-diffusion step).",
                  "x ← x + g(t)² S Δt + g(t) √Δt z"),
    "final-corrector": ("Final corrections at the smallest noise level: {C_F} Langevin steps whose added noise "
                        "fades to zero (decay d), so the parts settle into place.",
                        "x ← x + ε S + √(2ε (1 − i / C_F)^d) z"),
    "final-predictor": ("Final prediction: one last step along the score with no noise added. This is the assembly.",
                        "x₀ = x + g(t)² S Δt"),
    "ode": ("Step {k} of {N}: the probability-flow ODE moves every pose along half the score, with no noise at all.",
            "x ← x + ½ g(t)² S Δt"),
}


def narration(rec: "RunTrace", frame: int, equation: bool = False) -> str:
    """What `rec` is doing at recorded `frame` (clamped) in plain words; with `equation`, its
    update's equations on a second line."""
    j = min(max(frame, 0), rec.n_frames - 1)
    phase = rec.phase[j]
    key = "pc" if phase in ("corrector", "predictor") and rec.config.corrector_steps > 0 else phase
    plain, eq = NARRATION.get(key, (PHASE_LABELS.get(phase, phase), ""))
    plain = plain.format(k=int(rec.step[j]) + 1, N=rec.config.steps, C_F=rec.config.final_corrector_steps)
    return f"{plain}\n{eq}" if equation and eq else plain


def wrapped(text: str, width: int = 72) -> str:
    """`text` with each of its lines broken at spaces into lines of at most `width` characters: a 3D
    label is one line per line break, and the caption's longest sentence is wider than a laptop."""
    return "\n".join(textwrap.fill(line, width) for line in text.split("\n"))


def narrate_rows(recs: list["RunTrace"], frame: int, equation: bool = False) -> str:
    """The narration of recorded `frame` for every row: one text, or one line per row named by the
    row when the rows say different things (PC beside FPC in their last steps)."""
    said = [(rec.name, narration(rec, frame, equation)) for rec in recs]
    if len({text for _, text in said}) <= 1:
        return said[0][1] if said else ""
    return "\n".join(f"{name}: {text}" for name, text in said)


@dataclass
class RunTrace:
    """Frames of one sampler run. x, x_mean: (frames, K, P, 6); score_t: (frames, K, P, 3).

    score_t[i] is the translation part of the score the i-th update was computed from (zero at frame
    0); t, sigma: (frames,); step: (frames,) grid index k; phase: one label per frame.
    score, move, noise (frames, K, P, 6), zero at frame 0 and where the update had no such term: the
    whole score of update i (score_t is a view of its first three), its deterministic term (a
    predictor's drift, a corrector's Langevin step: phase[i] says which) and its injected noise,
    as the sampler's Step gave them: x[i] = x[i - 1] + move[i] + noise[i] (issue 17's teaching aids).
    """

    name: str
    config: SamplerConfig
    x: torch.Tensor
    x_mean: torch.Tensor
    score_t: torch.Tensor
    t: np.ndarray
    sigma: np.ndarray
    step: np.ndarray
    phase: list[str]
    n_frames: int = 1
    score: torch.Tensor | None = None
    move: torch.Tensor | None = None
    noise: torch.Tensor | None = None

    @classmethod
    def start(cls, name: str, config: SamplerConfig, x_T: torch.Tensor, sigma_T: float) -> "RunTrace":
        """Preallocate for config.num_updates() updates after the prior draw x_T (K, P, 6)."""
        n = config.num_updates() + 1
        K, P, _ = x_T.shape
        score = torch.zeros(n, K, P, 6)
        rec = cls(
            name, config,
            x=torch.zeros(n, K, P, 6), x_mean=torch.zeros(n, K, P, 6), score_t=score[..., :3],
            t=np.zeros(n), sigma=np.zeros(n), step=np.zeros(n, dtype=np.int64), phase=["prior"] * n,
            score=score, move=torch.zeros(n, K, P, 6), noise=torch.zeros(n, K, P, 6),
        )
        rec.x[0] = x_T
        rec.x_mean[0] = x_T
        rec.t[0], rec.sigma[0] = config.t0, sigma_T
        return rec

    @property
    def n_updates(self) -> int:
        """Updates recorded so far (frames after the prior draw)."""
        return self.n_frames - 1

    @property
    def complete(self) -> bool:
        return self.n_frames == self.x.shape[0]

    def append(self, step: Step, score: torch.Tensor | None) -> int:
        """Record one Step; score (K, P, 6) is the score it was computed from. Returns its frame index."""
        i = self.n_frames
        self.x[i] = step.x
        self.x_mean[i] = step.x_mean
        score = step.score if step.score is not None else score
        if score is not None:
            if self.score is not None:
                self.score[i] = score
            else:
                self.score_t[i] = score[..., :3]
        move = step.drift if step.drift is not None else step.langevin
        if self.move is not None and move is not None:
            self.move[i] = move
        if self.noise is not None and step.noise is not None:
            self.noise[i] = step.noise
        self.t[i], self.sigma[i], self.step[i], self.phase[i] = step.t, step.sigma, step.step, step.phase
        self.n_frames = i + 1
        return i

    def pose7(self, frame: int, noisy: bool = False) -> np.ndarray:
        """Poses of all samples at a frame: (K, P, 7) float32, translation + wxyz."""
        x = (self.x if noisy else self.x_mean)[frame]
        return pose6_to_pose7(x).numpy().astype(np.float32)

    def readout(self, frame: int) -> str:
        """One line: phase, step k of N, t and sigma(t) of a frame."""
        phase = PHASE_LABELS.get(self.phase[frame], self.phase[frame])
        if frame == 0:
            return f"{phase} · t = {self.t[0]:.3f} · σ(t) = {self.sigma[0]:.3f}"
        return (f"{phase} · step {self.step[frame] + 1} of {self.config.steps} · "
                f"update {frame} of {self.x.shape[0] - 1} · t = {self.t[frame]:.4f} · σ(t) = {self.sigma[frame]:.4f}")


@dataclass(frozen=True)
class ShapeTruth:
    """The ground truth of one shape, as the metrics want it.

    part_pcs (P, N, 3); gt_pose7 (P, 7); geo_part_ids (P,); contact_points (P, P, 4); valid (P,) bool;
    sym (P, 3) mirror symmetry flags of the parts (None: no part is symmetric).
    """

    part_pcs: torch.Tensor
    gt_pose7: torch.Tensor
    geo_part_ids: torch.Tensor
    contact_points: torch.Tensor
    valid: torch.Tensor
    sym: torch.Tensor | None = None


@dataclass(frozen=True)
class RunScores:
    """Metrics of the K final samples of one RunTrace, and SCD along the run.

    scd (K,) squared-distance units; pa, ca (K,) fractions in [0, 1]; qds, wqds floats; best: the
    sample with the lowest SCD; curve_frames (F,) frame indices; curve_scd (F, K).
    """

    scd: np.ndarray
    pa: np.ndarray
    ca: np.ndarray
    qds: float
    wqds: float
    best: int
    curve_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    curve_scd: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    # Per sample, its failed contacts (C_k, 2, 3): the two contact points of each pair whose ends
    # landed apart (CA's test failed), placed by the matched poses in the assembly's frame.
    failed_contacts: tuple[np.ndarray, ...] = ()


class Cancelled(Exception):
    """A newer request superseded the metrics being computed."""


def viewer_metrics(truth: ShapeTruth, pose7: torch.Tensor, cancelled=lambda: False
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """SCD, PA and CA per sample and QDS, WQDS of K poses (K, P, 7) -> (scd (K,), pa (K,), ca (K,), qds, wqds).

    `scorepa_viz.metrics.assembly_metrics` (with diversity) and `qds_wqds`, as numpy float64 and
    floats; pa is the fraction of real parts placed correctly. Raises Cancelled when `cancelled()`
    turns true part-way (assembly_metrics asks it between steps and between-sample chamfers).
    """
    try:
        m = assembly_metrics(truth.part_pcs, pose7, truth.gt_pose7, truth.geo_part_ids, truth.contact_points,
                             truth.valid, cancelled=cancelled, sym=truth.sym)
    except MetricsCancelled:
        raise Cancelled from None
    qds, wqds = qds_wqds(m.scd_between, m.ca)
    pa = m.part_correct.sum(-1).double() / max(m.n_parts, 1)
    c = contact_checks(truth.contact_points, m.matched_pose7, truth.valid, sym=truth.sym)
    once = c.i < c.j  # (C,)
    ends = torch.stack([c.at_i, c.at_j], dim=2)  # (K, C, 2, 3)
    failed = tuple(ends[k][once & ~c.ok[k]].float().numpy() for k in range(ends.shape[0]))
    return m.scd.double().numpy(), pa.numpy(), m.ca.double().numpy(), float(qds), float(wqds), failed


def quick_scd(truth: ShapeTruth, pose7: torch.Tensor, points: int) -> np.ndarray:
    """SCD (K,) of poses (K, P, 7) on the first `points` points of each part, without matching.

    For the SCD-vs-update curve. The assembled cloud does not change when equivalent parts (identical
    clouds) swap poses, so the matching is skipped; with near-identical equivalents it is a close
    approximation, and the curve's last point is the exact value anyway.
    """
    pcs = truth.part_pcs[:, :points]
    return shape_chamfer(pcs, pose7.to(pcs.dtype), truth.gt_pose7.to(pcs.dtype), truth.valid).double().numpy()


def curve_frames(n_frames: int, count: int = 30) -> np.ndarray:
    """Up to `count` frame indices spread evenly over 0 .. n_frames - 1, both ends included."""
    return np.unique(np.linspace(0, n_frames - 1, min(count, n_frames)).round().astype(np.int64))


def score_recording(rec: RunTrace, truth: ShapeTruth, frames: np.ndarray, curve_points: int = 200,
                    cancelled=lambda: False) -> RunScores:
    """Metrics of the final frame (full clouds) and SCD at `frames` (clamped to this run's last frame).

    The curve uses the first `curve_points` points of each part (clouds are stored in random order,
    so that is a uniform subsample): enough to see the trend at a fraction of the cost; its last
    point is the exact final SCD. Raises Cancelled when `cancelled()` turns true part-way.
    """
    last = rec.n_frames - 1
    scd, pa, ca, qds, wqds, failed = viewer_metrics(truth, pose6_to_pose7(rec.x_mean[last]), cancelled=cancelled)
    curve = np.zeros((len(frames), scd.shape[0]))
    for row, f in enumerate(frames):
        f = min(int(f), last)
        if f == last:
            curve[row] = scd
            continue
        if cancelled():
            raise Cancelled
        curve[row] = quick_scd(truth, pose6_to_pose7(rec.x_mean[f]), curve_points)
    return RunScores(scd, pa, ca, qds, wqds, int(np.argmin(scd)), np.asarray(frames), curve, failed)


def format_scores(name: str, s: RunScores) -> str:
    """Markdown table of per-sample SCD / PA / CA, then QDS and WQDS."""
    several = len(s.scd) > 1
    full = int(np.sum(s.pa >= 1.0))  # every real part placed (pa is placed / real parts, exactly 1.0 then)
    whole = (f"**{full} of {len(s.pa)} samples fully assembled** (every part placed)" if several
             else f"**{'Fully assembled' if full else 'Not fully assembled'}** (every part placed: {'yes' if full else 'no'})")
    rows = [f"**{name}**" + (" — best sample ★ (lowest SCD)" if several else ""), "", whole, "",
            "| sample | SCD | PA | CA |", "|---|---|---|---|"]
    for k in range(len(s.scd)):
        star = " ★" if several and k == s.best else ""
        rows.append(f"| {k}{star} | {s.scd[k]:.4f} | {100 * s.pa[k]:.0f}% | {100 * s.ca[k]:.0f}% |")
    # QDS / WQDS are ~1e-5 .. 1e-4 (the paper reports them scaled): scientific notation keeps them readable.
    n = len(s.scd)
    across = f"across the {n} samples" if n > 1 else "need 2 samples or more"
    rows += ["", f"QDS = {_fmt_sci(s.qds)} · WQDS = {_fmt_sci(s.wqds)} ({across})"]
    good = int(np.sum(s.ca > QDS_TAU))
    if n > 1 and good < 2:  # say why QDS is 0, before a student asks
        rows.append(f"QDS is 0 here: only samples with CA above {QDS_TAU:g} count, and "
                    f"{'none has' if good == 0 else 'only one has'} it; WQDS weights every pair by CA instead.")
    return "\n".join(rows)


def _fmt(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v:.4f}"


def _fmt_sci(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v:.3e}"
