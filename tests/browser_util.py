"""Helpers shared by the browser tests: Debian's chromium through Playwright, headless, software WebGL.

Never runs `playwright install`: without /usr/bin/chromium the tests fail (ValueError), never skip.
"""

from __future__ import annotations

import time
from pathlib import Path

from scorepa_viz.app.headless import launch_chromium

TIMEOUT_MS = 60_000  # software WebGL on two shared cores is slow to start


def launch(playwright, profile: Path, size: tuple[int, int] = (1280, 800)):
    """A fresh headless chromium (own profile dir) with a page of `size` (width, height)."""
    return launch_chromium(playwright, profile, size)


def wait_until(condition, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting for the server to see the browser's change"
        time.sleep(0.05)
