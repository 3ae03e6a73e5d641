"""Export a sampling run as a replay that plays in any browser, no Python needed, and serve it.

    python examples/export_replay.py --category chair --shape 12 --out chair_replay

Writes chair_replay/ (viser's web client index.html + recording.viser + play.html): put the folder
on any static web host and open play.html. This script then serves it on 127.0.0.1 and prints the URL
(as `scorepa-viz replay chair_replay` does). No browser is needed to export.
"""

from __future__ import annotations

import argparse
import time

from scorepa_viz.app.record import record
from scorepa_viz.app.replay import serve_replay


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", default="chair", choices=["chair", "table", "lamp"])
    ap.add_argument("--shape", type=int, default=12, help="index into the fixed test split")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=2, help="keep every n-th update (and the last)")
    ap.add_argument("--out", default="chair_replay")
    ap.add_argument("--no-serve", action="store_true", help="only write the folder")
    args = ap.parse_args()

    folder = record(None, replay_out=args.out, category=args.category, shape=args.shape, samples=args.samples,
                    seed=args.seed, every=args.every)["replay"]
    print(f"wrote {folder}/")
    if args.no_serve:
        return
    httpd, url = serve_replay(folder)
    print(f"open {url}  (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        httpd.shutdown()


if __name__ == "__main__":
    main()
