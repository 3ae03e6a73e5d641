"""`write_filmstrip(...)`: sample one test shape headless and write its coarse-to-fine filmstrip PNG.

The CLI's `scorepa-viz still`. Drives a viewer in Debian's chromium, as `headless.record` does, and
renders through the same path as the viewer's Stills folder (stills.filmstrip).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Sequence

from playwright.sync_api import sync_playwright

from ..samplers import SamplerConfig
from .headless import CHROMIUM, CONNECT_TIMEOUT_S, check_chromium, launch_chromium
from .resources import load_resources
from .server import start_viewer
from .stills import DEFAULT_SIGMAS, PANEL, filmstrip, parse_sigmas


def write_filmstrip(out: str | os.PathLike, *, category: str = "chair", shape: int = 0,
                    levels: Sequence[float] = DEFAULT_SIGMAS, config: SamplerConfig | None = None, seed: int = 0,
                    panel: tuple[int, int] = PANEL, checkpoint=None, data=None, resources=None,
                    chromium: str | None = None) -> Path:
    """Sample one test shape (one sample) in a headless viewer and write its filmstrip PNG to `out`; returns it."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"--out must be a .png, got {out.name}")
    levels = parse_sigmas(levels)
    chromium = chromium or CHROMIUM
    check_chromium(chromium)
    if resources is None:
        resources = load_resources(category, checkpoint, data, samples=1)
    if not 0 <= shape < len(resources.shapes):
        raise ValueError(f"--shape must be in [0, {len(resources.shapes) - 1}], got {shape}")
    viewer = start_viewer(resources, host="127.0.0.1", port=0)
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory(prefix="scorepa-chromium-") as profile:
            ctx = launch_chromium(pw, profile, (max(panel[0], 640), max(panel[1], 480)), chromium)
            try:
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                page.goto(viewer.url)
                session = viewer.wait_for_session(CONNECT_TIMEOUT_S)
                session.sample(config=config or resources.initial_config(), shape=shape, k=1, seed=seed,
                               compare=False)
                time.sleep(0.05)
                session.wait()
                if session.state != "done":
                    raise RuntimeError(f"sampling did not finish: {session.panels.gui_status.content}")
                img = filmstrip(session, levels, panel)
            finally:
                ctx.close()
    finally:
        viewer.stop()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    img.save(tmp, format="PNG")
    os.replace(tmp, out)
    return out
