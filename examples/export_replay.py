"""Export a sampling run as a replay that plays in any browser, no Python needed, and serve it.

    python examples/export_replay.py --category chair --shape 12 --out chair_replay

Writes chair_replay/ (viser's web client index.html + recording.viser + play.html): put the folder
on any static web host and open play.html. This script then serves it on 127.0.0.1 and prints the URL
(as `scorepa-viz replay chair_replay` does). No browser is needed to export.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal

import tyro

from scorepa_viz import RecordConfig, Source, record, serve_replay


def main(category: Literal["chair", "table", "lamp"] = "chair", shape: int = 12, samples: int = 4, seed: int = 0, every: int = 2,
         out: Path = Path("chair_replay"), no_serve: bool = False) -> None:
    """Export the replay, then serve it.

    Args:
        category: chair, table or lamp.
        shape: index into the fixed test split.
        samples: K samples side by side.
        seed: seed of the initial noise.
        every: keep every n-th update (and the last).
        out: the folder to write.
        no_serve: only write the folder.
    """
    folder = record(RecordConfig(replay_out=out, source=Source(category=category), shape=shape, samples=samples,
                                 seed=seed, every=every))["replay"]
    if no_serve:
        return
    httpd, url = serve_replay(folder)
    print(f"open {url}  (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(0.2)  # short: a Ctrl-C that lands on the server thread is handled at the next wake
    except KeyboardInterrupt:  # Ctrl-C is how this example stops: no traceback
        print("stopped")
    finally:
        httpd.shutdown()


if __name__ == "__main__":
    tyro.cli(main, description=__doc__)
