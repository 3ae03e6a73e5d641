"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest

from browser_util import launch


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """One headless chromium per module (starting it is most of the cost); tests open their own pages.
    A module that needs another page size defines its own."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = launch(pw, tmp_path_factory.mktemp("profile"))
        yield ctx
        ctx.close()
