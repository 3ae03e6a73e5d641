"""One config per command: tyro parses each command into its dataclass, and cli.py only dispatches it."""

from __future__ import annotations

import dataclasses
import inspect
import typing
from pathlib import Path

import pytest

from scorepa_viz import cli
from scorepa_viz.app.capture.headless import RecordConfig, StillConfig
from scorepa_viz.app.server import ViewConfig
from scorepa_viz.configs import SamplerFlags, Source, sampler_config
from scorepa_viz.data.commands import GenerateConfig, ImportMeshConfig
from scorepa_viz.evaluate import EvalConfig
from scorepa_viz.sampler_settings import SamplerConfig


def command_types() -> list[type]:
    """The config dataclass of every subcommand, the data commands' own included."""
    found = []
    for member in typing.get_args(cli.Command):
        kind = typing.get_args(member)[0]
        if kind is cli.Data:
            field_type = typing.get_type_hints(cli.Data, include_extras=True)["command"]
            found += [typing.get_args(m)[0] for m in typing.get_args(typing.get_args(field_type)[0])]
        else:
            found.append(kind)
    return found


def test_every_command_is_a_frozen_config_run_by_a_library_function():
    kinds = command_types()
    assert len(kinds) == 12 and set(kinds) == set(cli.COMMANDS)
    for kind in kinds:
        assert dataclasses.is_dataclass(kind) and kind.__dataclass_params__.frozen, kind
        fn = cli.COMMANDS[kind]
        assert fn.__module__ != "scorepa_viz.cli", f"{kind.__name__}'s work is in cli.py"
        (param, *rest) = inspect.signature(fn).parameters.values()
        assert all(p.default is not inspect.Parameter.empty or p.kind is p.KEYWORD_ONLY for p in rest)


def test_cli_py_defines_no_function_but_the_dispatch():
    own = [name for name, value in vars(cli).items()
           if inspect.isfunction(value) and value.__module__ == "scorepa_viz.cli"]
    assert sorted(own) == ["_check_category", "entrypoint", "main", "parse"]


@pytest.mark.parametrize("argv, kind, check", [
    ("--category lamp --checkpoint c.safetensors --precision bf16 --sampler.steps 500".split(), ViewConfig,
     lambda c: c.source == Source("lamp", Path("c.safetensors"), precision="bf16") and c.sampler.steps == 500),
    ("eval --category table --json e.json --samples 3 --bglobal-checkpoint b.st".split(), EvalConfig,
     lambda c: (c.source.category, c.source.bglobal_checkpoint, c.json_out, c.samples)
     == ("table", Path("b.st"), Path("e.json"), 3)),
    ("record --out x.mp4 --category chair --sampler pc --shape 12".split(), RecordConfig,
     lambda c: c.out == Path("x.mp4") and c.sampler.sampler == "pc" and c.shape == 12),
    ("still --out s.png --data d.h5".split(), StillConfig, lambda c: c.source.data == Path("d.h5")),
    ("data generate --category chair --num 2 --out g.h5 --workers 2".split(), GenerateConfig,
     lambda c: (c.num, c.workers, c.out) == (2, 2, Path("g.h5"))),
    ("data import-mesh a.obj b.glb --category chair --out m.h5".split(), ImportMeshConfig,
     lambda c: c.files == (Path("a.obj"), Path("b.glb"))),
])
def test_each_command_line_parses_into_its_config(argv, kind, check):
    config = cli.parse(argv)
    assert type(config) is kind and check(config)


def test_the_sampler_flags_leave_the_category_s_snr_to_the_category_and_a_script_may_pass_a_samplerconfig():
    flags = SamplerFlags(steps=40)
    for category in ("chair", "lamp"):
        assert sampler_config(flags, category) == SamplerConfig.for_category(category, steps=40)
    own = SamplerConfig(steps=7, snr=0.5)
    assert sampler_config(own, "chair") is own
    assert sampler_config(None, "table") == SamplerConfig.for_category("table")


def test_a_sampler_preset_on_the_command_line_sets_its_knobs_and_a_knob_given_beside_it_wins():
    quality = cli.parse("eval --category lamp --sampler.preset quality".split())
    assert sampler_config(quality.sampler, "lamp") == SamplerConfig.preset("lamp", "quality")
    both = cli.parse("eval --category lamp --sampler.preset quality --sampler.steps 300 --sampler.snr 0.3".split())
    assert sampler_config(both.sampler, "lamp") == SamplerConfig.for_category("lamp", steps=300, snr=0.3)
    view = cli.parse("--category chair --sampler.preset quality".split())
    assert view.start_state().sampler["steps"] == 500 and "preset" not in view.start_state().sampler
    assert sampler_config(SamplerFlags(), "chair").preset_name("chair") == "default"


def test_an_unknown_sampler_preset_is_refused_with_the_names_it_could_be(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.parse("eval --category chair --sampler.preset fastest".split())
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "fastest" in err and "quality" in err
