"""SamplerConfig is the one carrier of sampler settings: each field has a range, a GUI control and CLI flags."""

from __future__ import annotations

from dataclasses import fields

import pytest
import viser

import scorepa_viz.cli as cli
from scorepa_viz.app import Session
from scorepa_viz.app.controls.layout import knob
from scorepa_viz.app.capture.headless import RecordConfig
from scorepa_viz.app.server import ViewConfig
from scorepa_viz.configs import sampler_config
from scorepa_viz.sampler_settings import CUSTOM, PAPER_SNR, SAMPLER_KNOBS, TUNED_SNR, SamplerConfig
from fixtures import tiny_resources

FIELDS = [f.name for f in fields(SamplerConfig)]


def other_value(name: str):
    """A valid value of field `name` that differs from every category's default."""
    knob = SAMPLER_KNOBS[name]
    if knob.choices:
        value = knob.choices[-1]
    elif knob.integer:
        value = int((knob.lo + knob.hi) // 2)
    else:
        value = round((knob.lo + knob.hi) / 2, 6)
    assert all(getattr(SamplerConfig.for_category(c), name) != value for c in TUNED_SNR)
    return value


def test_every_field_has_exactly_one_range():
    assert list(SAMPLER_KNOBS) == FIELDS


@pytest.mark.parametrize("name", [n for n in FIELDS if not SAMPLER_KNOBS[n].choices])
def test_the_config_refuses_a_number_outside_its_range(name):
    knob = SAMPLER_KNOBS[name]
    with pytest.raises(ValueError, match=name):
        SamplerConfig(**{name: knob.hi * 2 + 1})
    with pytest.raises(ValueError, match=name):
        SamplerConfig(**{name: knob.lo - 1})


def test_for_category_holds_the_paper_and_the_tuned_snr():
    assert SamplerConfig.for_category("lamp", tuned=False).snr == PAPER_SNR["lamp"] == 0.12
    assert SamplerConfig.for_category("chair").snr == TUNED_SNR["chair"]
    assert SamplerConfig.for_category("table", steps=9) == SamplerConfig(steps=9, snr=TUNED_SNR["table"])
    with pytest.raises(ValueError, match="category"):
        SamplerConfig.for_category("sofa")


def test_presets_set_their_knobs_and_a_config_names_its_preset():
    quality = SamplerConfig.preset("lamp", "quality")
    assert quality == SamplerConfig.for_category("lamp", steps=500)
    assert SamplerConfig.preset("chair", "default") == SamplerConfig.for_category("chair")
    assert quality.preset_name("lamp") == "quality"
    assert SamplerConfig.for_category("chair").preset_name("chair") == "default"
    assert SamplerConfig.for_category("chair", steps=499).preset_name("chair") == CUSTOM
    # r is the category's: the chair's quality preset is not a lamp's with another r
    assert SamplerConfig.for_category("chair", steps=500, snr=0.3).preset_name("chair") == CUSTOM
    with pytest.raises(ValueError, match="unknown preset 'fast'; choose one of default, quality"):
        SamplerConfig.preset("chair", "fast")


def test_every_field_has_a_gui_control_with_its_label_and_default():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server, tiny_resources())
    try:
        handles = session.panels.sampler_handles
        assert list(handles) == FIELDS
        defaults = SamplerConfig.for_category("chair")
        for name, handle in handles.items():
            assert handle.label == knob(name).label  # the GUI's wording of the field, over SAMPLER_KNOBS's range
            assert handle.value == pytest.approx(getattr(defaults, name)) if not SAMPLER_KNOBS[name].choices \
                else handle.value == getattr(defaults, name)
        assert session.panels.sampler_config() == defaults
    finally:
        session.close()
        server.stop()


def flag(name: str) -> str:
    return "--sampler" if name == "sampler" else f"--sampler.{name.replace('_', '-')}"


def dispatched(monkeypatch, kind) -> dict:
    """Replace the function that runs `kind`'s command; returns where the config it gets lands."""
    got = {}
    monkeypatch.setitem(cli.COMMANDS, kind, lambda config: got.update(config=config))
    return got


def knobs_of(config) -> SamplerConfig:
    return sampler_config(config.sampler, config.source.category)


@pytest.mark.parametrize("name", FIELDS)
def test_every_field_has_a_view_flag(name, monkeypatch):
    got = dispatched(monkeypatch, ViewConfig)
    assert cli.main(["--category", "lamp", flag(name), str(other_value(name))]) == 0
    expected = SamplerConfig.for_category("lamp", **{name: other_value(name)})
    assert knobs_of(got["config"]) == expected and got["config"].source.category == "lamp"


@pytest.mark.parametrize("name", FIELDS)
def test_every_field_has_a_record_flag(name, monkeypatch):
    got = dispatched(monkeypatch, RecordConfig)
    assert cli.main(["record", "--out", "x.mp4", flag(name), str(other_value(name))]) == 0
    assert knobs_of(got["config"]) == SamplerConfig.for_category("chair", **{name: other_value(name)})


def test_view_flags_without_a_subcommand_start_the_viewer_with_those_knobs(monkeypatch):
    got = dispatched(monkeypatch, ViewConfig)
    assert cli.main(["--category", "chair", "--sampler.steps", "500", "--sampler.snr", "0.2"]) == 0
    assert knobs_of(got["config"]) == SamplerConfig(steps=500, snr=0.2)


def test_an_invalid_flag_value_is_a_one_line_error(monkeypatch, capsys):
    got = dispatched(monkeypatch, ViewConfig)
    assert cli.main(["--sampler.steps", "1"]) == 2 and not got
    assert "steps" in capsys.readouterr().err
