"""The sampler's settings: `SamplerConfig` (the paper's defaults), each knob's range, label and hint,
and r tuned per category. The algorithms that use them are samplers.py's.

A knob's wording is the viewer's ("N: time steps"), so the GUI, the CLI's help and every error
message name a setting alike; `hint` is the viewer's tooltip, `step` and `marks` its widget's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

SamplerName = Literal["fpc", "pc", "fpc-nodecay", "ode"]
SAMPLERS: tuple[str, ...] = ("fpc", "pc", "fpc-nodecay", "ode")
NOISE_NORMS: tuple[str, ...] = ("official", "drawn")


@dataclass(frozen=True)
class Knob:
    """One setting's label and valid values ([lo, hi] for numbers, `choices` for names), and its widget.

    SamplerConfig checks its fields against these; the viewer builds its controls from them and
    clamps typed-in numbers to them.
    """

    label: str
    lo: float = 0.0
    hi: float = 0.0
    integer: bool = False
    step: float = 1.0  # the widget's increment
    choices: tuple[str, ...] = ()
    hint: str | None = None  # the widget's tooltip
    marks: tuple | None = None  # a slider with these marks (a number box beside it); None: a number box
    log: bool = False  # the slider even in log (a knob spanning decades), its value in its label, no box

    def check(self, name: str, value) -> None:
        """Raise ValueError (one line) unless `value` is valid."""
        if self.choices:
            if value not in self.choices:
                raise ValueError(f"unknown {name} {value!r}; choose one of {', '.join(self.choices)}")
        elif not self.lo <= value <= self.hi or (self.integer and value != int(value)):
            kind = "an integer" if self.integer else "a number"
            raise ValueError(f"{name} ({self.label}) must be {kind} in [{self.lo:g}, {self.hi:g}], got {value}")

    def clamp(self, value: float) -> tuple[float, bool]:
        """(value inside [lo, hi] (rounded for integers), whether it had to change)."""
        v = float(value)
        fixed = min(max(v, self.lo), self.hi)
        if self.integer:
            fixed = int(round(fixed))
        return fixed, fixed != v


# Every SamplerConfig field's valid values, keyed by field name (a test checks the keys match). The
# hints follow the order the code runs: at each time step the C correctors first, then the predictor
# (as Song et al.'s PC sampler runs them).
SAMPLER_KNOBS: dict[str, Knob] = {
    "sampler": Knob("Sampler", choices=SAMPLERS, hint=(
        "pc: predictor-corrector (Song et al.). fpc: PC, then C_F final Langevin corrections with decaying "
        "noise (Score-PA, the paper's choice). fpc-nodecay: FPC without the decay. ode: the deterministic "
        "probability-flow ODE.")),
    # One slider, even in log N (2..250 gets two thirds of the track), showing N itself in its label.
    "steps": Knob("N: time steps", 2, 2000, True, marks=(2, 10, 50, 250, 2000), log=True, hint=(
        "Time steps of the reverse SDE from t0 down to eps, each a predictor step after its correctors. "
        "Paper: 250. The track is even in log N; the arrow keys step it finely.")),
    "corrector_steps": Knob("C: correctors per step", 0, 10, True, marks=(0, 1, 5, 10), hint=(
        "Langevin corrector updates at each time step, before its predictor step. Paper: 1.")),
    "final_corrector_steps": Knob("C_F: final correctors", 0, 500, True, marks=(0, 50, 250, 500), hint=(
        "FPC's Langevin corrections at the end (t = eps), noise scaled by (1 - i / C_F)^d. Paper: 50.")),
    "decay": Knob("d: noise-decay power", 0.0, 10.0, step=0.1, marks=(0, 1, 5, 10), hint=(
        "Power of the final stage's noise scale (1 - i / C_F)^d; 0 keeps the full noise. Paper: 1.")),
    "snr": Knob("r: Langevin step-size ratio (snr)", 0.01, 2.0, step=0.01, marks=(0.01, 0.2, 1, 2), hint=(
        "Signal-to-noise ratio that sets each corrector's step size eps = 2 (r |z| / |score|)^2. Paper: 0.2 "
        "for chair and table, 0.12 for lamp; ours is tuned per category.")),
    "t0": Knob("t0: start time", 0.01, 1.0, step=0.01, hint=(
        "Diffusion time the reverse run starts from (the prior). Paper: 1.")),
    "eps": Knob("eps: end time", 1e-6, 0.5, step=1e-4, hint="Diffusion time the reverse run stops at. Paper: 1e-3."),
    "noise_norm": Knob("Noise norm", choices=NOISE_NORMS, hint=(
        "The |z| in the corrector step size: official = sqrt(6 x real parts), the expected norm; "
        "drawn = the norm of the noise drawn.")),
}

PAPER_SNR = {"chair": 0.2, "table": 0.2, "lamp": 0.12}
# r for the shipped checkpoints, picked on 24 generated validation shapes per category (not the
# test split) from r in {0.08, 0.12, 0.16, 0.2, 0.26, 0.34, 0.45}, FPC N 250 + C_F 50, K = 4. The
# attention table's: 0.2 over 0.26 for its PA per sample (84.6 / 83.5) and success (69 / 63 %); the
# attention chair of 2026-12-24's: 0.2 over 0.16 / 0.26 / 0.34 (PA per sample 72.1 against 61.8 /
# 70.8 / 63.2, success 34 against 21 / 30 / 25 %).
TUNED_SNR = {"chair": 0.2, "table": 0.2, "lamp": 0.2}

# Named settings, one click each in the viewer. "default": the paper's N 250 + C_F 50 (FPC-300),
# r tuned per category; K 4 of a 10-part chair in about a second. "quality": N 500, twice the time;
# on test split v3 (K 10, the shipped checkpoints) it placed every part in 54.5 / 75.8 / 46.1 % of the
# chair / table / lamp samples against 45.7 / 68.7 / 39.8 % (docs/results.md, "More sampler steps on
# test split v3").
PRESETS: dict[str, dict] = {"default": {}, "quality": {"steps": 500}}
CUSTOM = "custom"  # what the viewer's preset read-out says when the knobs match no preset


@dataclass(frozen=True)
class SamplerConfig:
    """Sampler knobs; defaults are the paper's (§3.4, appendix). Valid values: SAMPLER_KNOBS.

    The one per-category setting is r: `SamplerConfig.for_category(category)` gives it.
    """

    sampler: str = "fpc"
    steps: int = 250  # N
    corrector_steps: int = 1  # C
    final_corrector_steps: int = 50  # C_F (FPC only)
    decay: float = 1.0  # d: final-stage noise scale (1 - i / C_F) ** d; 0 means no decay
    snr: float = 0.2  # r: the paper's for chair and table; for_category gives each category's
    t0: float = 1.0
    eps: float = 1e-3
    # The noise norm in the Langevin step size: "official" is sqrt(D x real parts), the expected norm,
    # as the official sampler computes it; "drawn" is the norm of the noise actually drawn (Song et al.).
    noise_norm: str = "official"

    def __post_init__(self):
        for name, knob in SAMPLER_KNOBS.items():
            knob.check(name, getattr(self, name))
        if not self.eps < self.t0:
            raise ValueError(f"need 0 < eps < t0, got eps={self.eps}, t0={self.t0}")

    @classmethod
    def for_category(cls, category: str, tuned: bool = True, **overrides) -> "SamplerConfig":
        """The defaults for `category`: the paper's knobs with r tuned for our checkpoints (TUNED_SNR),
        or the paper's r (PAPER_SNR) when `tuned` is False; `overrides` replace any field."""
        table = TUNED_SNR if tuned else PAPER_SNR
        if category not in table:
            raise ValueError(f"unknown category {category!r}; choose one of {', '.join(table)}")
        return cls(**{"snr": table[category], **overrides})

    @classmethod
    def preset(cls, category: str, name: str) -> "SamplerConfig":
        """The category's defaults with preset `name`'s knobs (PRESETS)."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
        return cls.for_category(category, **PRESETS[name])

    def preset_name(self, category: str) -> str:
        """The name of the preset this config is for `category`, or CUSTOM when it is none of them."""
        return next((name for name in PRESETS if self == SamplerConfig.preset(category, name)), CUSTOM)

    def num_updates(self) -> int:
        """How many Step records the sampler yields."""
        N, C, CF = self.steps, self.corrector_steps, self.final_corrector_steps
        return {"pc": N * (C + 1), "fpc": (N - 1) * (C + 1) + CF + 1,
                "fpc-nodecay": (N - 1) * (C + 1) + CF + 1, "ode": N}[self.sampler]
