"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest

from browser_util import launch

SLOW_FIXTURES = {"ran"}  # test_bad_inputs' module fixture runs every CLI case
BROWSER_FIXTURES = {"browser", "recorded"}  # fixtures that start chromium (test_record's `recorded` records a video)
ROOT_FIXTURES = {"disks", "small_disk", "full_disk"}
ROOT_TESTS = ("test_an_unwritable_destination_is_refused_before_the_work", "test_record_onto_a_full_disk")


def pytest_collection_modifyitems(config, items):
    """The tiers: `browser` and `root` follow from a test's fixtures; `slow` is set where the test is."""
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        if names & BROWSER_FIXTURES:
            item.add_marker(pytest.mark.browser)
        if names & SLOW_FIXTURES:
            item.add_marker(pytest.mark.slow)
        if names & ROOT_FIXTURES or item.name.startswith(ROOT_TESTS):
            item.add_marker(pytest.mark.root)


@pytest.fixture(scope="session")
def warm_cli():
    """`scorepa-viz` in children of one interpreter that has imported it already (see warm_cli.py)."""
    from warm_cli import WarmCli

    warm = WarmCli()
    yield warm
    warm.close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """One headless chromium per module (starting it is most of the cost); tests open their own pages.
    A module that needs another page size defines its own."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = launch(pw, tmp_path_factory.mktemp("profile"))
        yield ctx
        ctx.close()


@pytest.fixture
def viewer():
    """A viewer on a free local port over three fake chairs and the AssemblingModel stand-in."""
    from scorepa_viz.app import start_viewer
    from fixtures import tiny_resources

    v = start_viewer(tiny_resources(assembling=True), host="127.0.0.1", port=0)
    yield v
    v.stop()


@pytest.fixture(scope="module")
def server():
    """A local viser server on a free port, one per module (sessions on it take turns)."""
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()
