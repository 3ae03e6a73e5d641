"""What the commands share: `Source` (what a command loads) and `SamplerFlags` (the sampler's knobs as flags).

Each command has one config dataclass, defined beside the function that does its work, as
`TrainConfig` is beside `train`: `ViewConfig` (app.server.run_viewer), `EvalConfig`
(evaluate.run_evaluation), `RecordConfig` and `StillConfig` (app.capture.headless.record and
write_filmstrip), and the data, replay and official-model commands' configs. tyro parses them all
(cli.py); a script builds them the same way:

    record(RecordConfig(out=Path("chair.mp4"), source=Source(category="chair"), shape=12))

No torch, no viser, no file I/O here: every layer above the sampler settings may import it.
"""

from __future__ import annotations

import typing
from dataclasses import asdict, dataclass, field, fields, make_dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import tyro

from .constants import Category
from .sampler_settings import PRESETS, SAMPLER_KNOBS, TUNED_SNR, SamplerConfig

Precision = Literal["fp32", "bf16"]
CHROMIUM = "/usr/bin/chromium"  # Debian's chromium: the one browser the headless commands drive (never downloaded)


@dataclass(frozen=True)
class Source:
    """What a command loads: the category's score network, its shapes, and the B-Global baseline."""

    category: Category = "chair"  # chair, table or lamp.
    checkpoint: Optional[Path] = None  # Score-PA checkpoint (default: the shipped one; without it, an UNTRAINED network, labelled so).
    data: Optional[Path] = None  # HDF5 dataset file (default: the fixed test split).
    bglobal_checkpoint: Optional[Path] = None  # B-Global checkpoint (default: the shipped one, if any).
    precision: Precision = "fp32"  # bf16: the network's edge matmuls in bfloat16, faster on CPUs with AMX (docs/results.md, speed).


# A config field holding a Source, its flags unprefixed: `--category chair`, not `--source.category chair`.
SourceField = Annotated[Source, tyro.conf.OmitArgPrefixes]


def _sampler_flags() -> type:
    """A dataclass of SamplerConfig's fields as `--sampler.<field>` flags (the sampler's name as `--sampler`).

    Generated from SamplerConfig, so a new field is a new flag. A field whose default differs by
    category (r) defaults to None here: the category's value (SamplerConfig.for_category). One
    more flag, `--sampler.preset`, names a preset (sampler_settings.PRESETS; `given_knobs`).
    """
    hints = typing.get_type_hints(SamplerConfig)
    paper = SamplerConfig()
    by_category = {f.name for f in fields(SamplerConfig)
                   if any(getattr(SamplerConfig.for_category(c), f.name) != getattr(paper, f.name) for c in TUNED_SNR)}
    specs = []
    for f in fields(SamplerConfig):
        knob = SAMPLER_KNOBS[f.name]
        kind = Literal[knob.choices] if knob.choices else hints[f.name]
        if f.name in by_category:
            per_category = ", ".join(f"{c} {getattr(SamplerConfig.for_category(c), f.name):g}" for c in TUNED_SNR)
            kind = Annotated[Optional[kind], tyro.conf.arg(help=f"{knob.label} (default: the category's, {per_category})")]
            specs.append((f.name, kind, field(default=None)))
        elif f.name == "sampler":  # `--sampler fpc`, as `record` always spelled it
            specs.append((f.name, Annotated[kind, tyro.conf.arg(name="sampler", prefix_name=False,
                                                                help="fpc, pc, fpc-nodecay or ode")],
                          field(default=f.default)))
        else:
            specs.append((f.name, Annotated[kind, tyro.conf.arg(help=knob.label)], field(default=f.default)))
    specs.append(("preset", Annotated[Optional[Literal[tuple(PRESETS)]], tyro.conf.arg(
        help=f"a named set of knobs ({', '.join(PRESETS)}: the viewer's Preset menu); a knob given beside it "
             "wins over it")], field(default=None)))
    flags = make_dataclass("SamplerFlags", specs, frozen=True)
    flags.__module__ = __name__
    return flags


SamplerFlags = _sampler_flags()


def given_knobs(sampler: Any) -> dict:
    """The knobs `sampler` (SamplerFlags) sets, without those left to the category; a SamplerConfig sets all.

    With `--sampler.preset`, the preset's knobs in place of those left at their flag defaults (a
    knob the command line gives at its default value is not told apart from one not given).
    """
    knobs = {k: v for k, v in asdict(sampler).items() if v is not None and k != "preset"}
    if getattr(sampler, "preset", None) is not None:
        defaults = SamplerFlags()
        knobs.update({k: v for k, v in PRESETS[sampler.preset].items()
                      if knobs.get(k) == getattr(defaults, k, None)})
    return knobs


def sampler_config(sampler: Any, category: str) -> SamplerConfig:
    """The SamplerConfig a config's `sampler` field asks for.

    SamplerFlags (what tyro parses): the category's defaults with what was given. A SamplerConfig (a
    script's): itself. None: the category's defaults.
    """
    if sampler is None:
        return SamplerConfig.for_category(category)
    if isinstance(sampler, SamplerConfig):
        return sampler
    return SamplerConfig.for_category(category, **given_knobs(sampler))
