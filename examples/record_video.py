"""Record a coarse-to-fine sampling video of a test chair: K samples side by side, every 2nd update.

    python examples/record_video.py --category chair --shape 12 --samples 4 --out chair.mp4
    python examples/record_video.py --sampler pc --steps 500 --out chair_pc.mp4

The frames are rendered by Debian's headless chromium (/usr/bin/chromium) connected to the viewer,
so the video shows exactly what the viewer shows; step, phase and sigma(t) are drawn into each frame.
Name the file .gif for a GIF. Same as `scorepa-viz record ...`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import tyro

from scorepa_viz import RecordConfig, SamplerConfig, Source, record


def main(category: Literal["chair", "table", "lamp"] = "chair", shape: int = 12, samples: int = 4, seed: int = 0,
         sampler: Literal["fpc", "pc", "fpc-nodecay", "ode"] = "fpc", steps: int = 250, every: int = 2,
         width: int = 1280, height: int = 720, out: Path = Path("chair.mp4")) -> None:
    """Record the video.

    Args:
        category: chair, table or lamp.
        shape: index into the fixed test split.
        samples: K samples side by side.
        seed: seed of the initial noise.
        sampler: fpc, pc, fpc-nodecay or ode (its other knobs: the category's defaults).
        steps: N, the sampler's time steps.
        every: render every n-th update (and the last).
        width: the video's width in pixels.
        height: the video's height in pixels.
        out: the .mp4 or .gif to write.
    """
    config = SamplerConfig.for_category(category, sampler=sampler, steps=steps)
    record(RecordConfig(out=out, source=Source(category=category), shape=shape, sampler=config,
                        samples=samples, seed=seed, every=every, size=f"{width}x{height}"))


if __name__ == "__main__":
    tyro.cli(main, description=__doc__)
