"""Record a coarse-to-fine sampling video of a test chair: K samples side by side, every 2nd update.

    python examples/record_video.py --category chair --shape 12 --samples 4 --out chair.mp4
    python examples/record_video.py --sampler pc --sampler.steps 500 --out chair_pc.mp4

The frames are rendered by Debian's headless chromium (/usr/bin/chromium) connected to the viewer,
so the video shows exactly what the viewer shows; step, phase and sigma(t) are drawn into each frame.
Name the file .gif for a GIF. Same as `scorepa-viz record ...`.
"""

from __future__ import annotations

from pathlib import Path

import tyro

from scorepa_viz.app.headless import record
from scorepa_viz.app.video import parse_size
from scorepa_viz.cli import SamplerFlags, sampler_config
from scorepa_viz.constants import Category


def main(category: Category = "chair", shape: int = 12, samples: int = 4, seed: int = 0,
         sampler: SamplerFlags = SamplerFlags(), every: int = 2, size: str = "1280x720",
         out: Path = Path("chair.mp4")) -> None:
    """Record the video.

    Args:
        category: chair, table or lamp.
        shape: index into the fixed test split.
        samples: K samples side by side.
        seed: seed of the initial noise.
        sampler: the sampler and its knobs (defaults: the category's).
        every: render every n-th update (and the last).
        size: WIDTHxHEIGHT.
        out: the .mp4 or .gif to write.
    """
    written = record(out, category=category, shape=shape, config=sampler_config(sampler, category), samples=samples, seed=seed, every=every,
                     size=parse_size(size))
    print(f"wrote {written['video']}")


if __name__ == "__main__":
    tyro.cli(main, description=__doc__)
