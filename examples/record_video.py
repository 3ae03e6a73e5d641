"""Record a coarse-to-fine sampling video of a test chair: K samples side by side, every 2nd update.

    python examples/record_video.py --category chair --shape 12 --samples 4 --out chair.mp4

The frames are rendered by Debian's headless chromium (/usr/bin/chromium) connected to the viewer,
so the video shows exactly what the viewer shows; step, phase and sigma(t) are drawn into each frame.
Name the file .gif for a GIF. Same as `scorepa-viz record ...`.
"""

from __future__ import annotations

import argparse

from scorepa_viz.app.record import record
from scorepa_viz.app.video import parse_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", default="chair", choices=["chair", "table", "lamp"])
    ap.add_argument("--shape", type=int, default=12, help="index into the fixed test split")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sampler", default="fpc", choices=["fpc", "pc", "fpc-nodecay", "ode"])
    ap.add_argument("--every", type=int, default=2, help="render every n-th update (and the last)")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--out", default="chair.mp4")
    args = ap.parse_args()

    written = record(args.out, category=args.category, shape=args.shape, sampler=args.sampler,
                     samples=args.samples, seed=args.seed, every=args.every, size=parse_size(args.size))
    print(f"wrote {written['video']}")


if __name__ == "__main__":
    main()
