"""Helpers shared by the browser tests: Debian's chromium through Playwright, headless, software WebGL.

Never runs `playwright install`: without /usr/bin/chromium the tests fail (ValueError), never skip.
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np
from PIL import Image

from scorepa_viz.app.capture.headless import launch_chromium

TIMEOUT_MS = 60_000  # software WebGL on two shared cores is slow to start


def launch(playwright, profile: Path, size: tuple[int, int] = (1280, 800)):
    """A fresh headless chromium (own profile dir) with a page of `size` (width, height)."""
    return launch_chromium(playwright, profile, size)


def wait_until(condition, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting for the server to see the browser's change"
        time.sleep(0.05)


def page_pixels(page) -> np.ndarray:
    """The page's viewport as (H, W, 3) float32 RGB."""
    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(np.float32)


def changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    """How many pixels of two screenshots differ visibly (by more than 30 over the three channels)."""
    return int((np.abs(a - b).sum(-1) > 30).sum())


def settled_pixels(page, timeout: float = 30.0) -> np.ndarray:
    """The viewport once two screenshots 0.3 s apart agree (the camera's ease and the scene's messages
    have landed). Open the page with `?fixedDpr=1`, or viser's client may lower its resolution when
    rendering is slow and change every pixel. Fails (AssertionError) after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    last = page_pixels(page)
    while True:
        time.sleep(0.3)
        now = page_pixels(page)
        if changed_pixels(now, last) == 0:
            return now
        assert time.monotonic() < deadline, f"the page kept changing for {timeout:.0f} s"
        last = now


def wait_for_pixels(page, base: np.ndarray, changed: bool = True, min_pixels: int = 100,
                    timeout: float = 30.0) -> int:
    """Screenshot until more than `min_pixels` pixels differ visibly from `base` (changed), or at most
    a fifth of that (not changed: edges may re-rasterise a few pixels apart); return that count.
    A new kind of scene node costs a shader compile in software WebGL, seconds on a loaded machine,
    so a fixed sleep is not enough. Fails (AssertionError) after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        n = changed_pixels(page_pixels(page), base)
        if (n > min_pixels) if changed else n <= min_pixels // 5:
            return n
        what = "change" if changed else "return to its earlier picture"
        assert time.monotonic() < deadline, f"the page did not {what} within {timeout:.0f} s ({n} pixels differ)"
        time.sleep(0.2)
