"""Links and opening state: the CLI's flags and a URL's query string open a tab at a run, and start it."""

from __future__ import annotations

import pytest
import viser

from browser_util import TIMEOUT_MS, wait_until
from scorepa_viz.app import Session, start_viewer
from scorepa_viz.app.links import LinkState, Links, from_query, to_query
from scorepa_viz.cli import parse
from scorepa_viz.samplers import SamplerConfig
from fixtures import tiny_resources


def test_a_query_string_reads_back_the_state_it_was_written_from():
    state = LinkState(shape=12, seed=3, samples=4, compare=True, autostart=True,
                      sampler={"sampler": "pc", "steps": 500, "snr": 0.123456789, "eps": 1e-3})
    back, problems = from_query(to_query(state))
    assert problems == []
    assert back == state


def test_a_whole_url_is_accepted_and_bad_values_are_reported_not_applied():
    state, problems = from_query("http://127.0.0.1:8080/?shape=2&sampler.steps=-4&sampler.nope=1&colour=red")
    assert state.shape == 2 and state.sampler == {}
    assert len(problems) == 3


def test_the_url_goes_on_top_of_the_cli_state():
    cli = LinkState(shape=5, seed=1, samples=3, sampler={"steps": 50})
    url, _ = from_query("seed=9&sampler.snr=0.3&autostart=1")
    both = url.over(cli)
    assert (both.shape, both.seed, both.samples, both.autostart) == (5, 9, 3, True)
    assert both.sampler == {"steps": 50, "snr": 0.3}


def test_the_issue_command_line_parses_into_the_opening_state():
    argv = "--category chair --shape 12 --seed 3 --samples 4 --sampler.steps 500 --compare --autostart".split()
    view = parse(argv)
    state = view.start_state()
    assert (state.shape, state.seed, state.samples, state.compare, state.autostart) == (12, 3, 4, True, True)
    assert state.sampler["steps"] == 500


def test_an_autostart_state_opens_the_shape_and_runs_it_on_a_server_session():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server, tiny_resources())
    try:
        start = LinkState(shape=2, seed=7, samples=2, compare=True, autostart=True,
                          sampler={"steps": 5, "final_corrector_steps": 3})
        links = Links(session, start, read_url=False)
        assert links.ready.is_set()
        assert session.wait(60)
        assert session.shape.index == 2 and session.panels.gui_seed.value == 7
        assert [r.name for r in session.recordings] == ["PC", "FPC"]
        assert session.recordings[1].n_updates == SamplerConfig(steps=5, final_corrector_steps=3).num_updates()
        assert session.recordings[0].x.shape[1] == 2
        # The link reproduces it: its state is the one applied.
        again, problems = from_query(links.link())
        assert problems == [] and (again.shape, again.seed, again.samples, again.compare) == (2, 7, 2, True)
        assert again.sampler["steps"] == 5
    finally:
        session.close()
        server.stop()


def test_a_link_to_the_quality_knobs_names_that_preset():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    session = Session(server, tiny_resources())
    try:
        Links(session, LinkState(sampler={"steps": 500}), read_url=False)
        assert session.panels.gui_steps.value == 500 and session.panels.gui_preset.value == "quality"
        Links(session, LinkState(sampler={"steps": 741}), read_url=False)
        assert session.panels.gui_preset.value == "custom"
    finally:
        session.close()
        server.stop()


@pytest.mark.slow
def test_a_link_opened_in_the_browser_starts_that_run_and_copy_link_gives_it_back(browser):
    start = LinkState(shape=1, samples=2, sampler={"final_corrector_steps": 2})  # as the CLI would pass
    viewer = start_viewer(tiny_resources(assembling=True), host="127.0.0.1", port=0, start=start)
    try:
        page = browser.new_page()
        page.goto(f"{viewer.url}/?seed=7&sampler.steps=6&autostart=1")
        session = viewer.wait_for_session()
        page.get_by_text("done —", exact=False).wait_for(timeout=TIMEOUT_MS)
        assert session.shape.index == 1  # from the CLI
        assert session.panels.gui_seed.value == 7 and session.panels.gui_steps.value == 6  # from the URL
        assert session.recordings[0].n_updates == SamplerConfig(steps=6, final_corrector_steps=2).num_updates()

        links = viewer.links[session.target.client_id]
        assert links.page_url.startswith(viewer.url)
        session.set_quietly(session.panels.gui_seed, 11)
        links.refresh()
        browser.grant_permissions(["clipboard-read", "clipboard-write"], origin=viewer.url)
        page.get_by_text("Link", exact=True).click()  # open the folder
        page.locator("[data-scorepa=copy-link]").click()
        wait_until(lambda: page.evaluate("navigator.clipboard.readText()").startswith(viewer.url))
        copied = page.evaluate("navigator.clipboard.readText()")
        state, problems = from_query(copied)
        assert problems == []
        assert (state.shape, state.seed, state.samples, state.autostart) == (1, 11, 2, True)
        assert state.sampler["steps"] == 6 and state.sampler["final_corrector_steps"] == 2
    finally:
        viewer.stop()


@pytest.mark.parametrize("query, problem", [("shape=-1", "shape='-1': must be >= 0"),
                                            ("samples=0", "samples='0': must be in [1, 10]"),
                                            ("samples=99", "samples='99': must be in [1, 10]"),
                                            ("seed=-2", "seed='-2': must be in [0, "),
                                            ("autostart=maybe", "autostart='maybe': must be one of"),
                                            ("compare=perhaps", "compare='perhaps': must be one of")])
def test_out_of_range_or_unreadable_link_values_are_reported_not_applied(query, problem):
    state, problems = from_query(query)
    assert state == LinkState() and len(problems) == 1 and problems[0].startswith(problem), problems
