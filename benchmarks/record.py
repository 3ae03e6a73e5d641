"""Where the time of a headless `scorepa-viz record` goes, piece by piece (issue 16: 1.2 s a frame before).

Runs `scorepa_viz.app.capture.headless.record(...)` in this process with timers wrapped around its pieces:

  resources      load the checkpoint and the test split
  viewer         start the viser server
  chromium       launch Debian's headless chromium
  connect        load the page and wait for its session (viser's client, software WebGL)
  sampling       the run itself (sampler updates, streamed to the tab), then its metrics
  framing        point the camera at the layout and wait for it to settle
  scene update   Session.show_frame during the capture: the pose messages queued for the tab
  render wait    ClientHandle.get_render: the tab applies the batch, renders, encodes a JPEG, sends it
                 (the first and the last frame render twice: labels lay out a browser frame late)
  caption        the step / phase / σ(t) box drawn into the pixels (PIL)
  encode         frames handed to the encoder (libx264 or the GIF quantiser)
  finish         closing the file, re-opening it to count its frames, the rename
  other          the rest (page navigation, teardown, ...)

`--probe N` then adds, on the same warm tab, N renders of an unchanged scene (pure render + JPEG +
transfer) and N renders that each follow a scene change, to separate drawing from applying updates.

    python benchmarks/record.py --category chair --shape 12 --samples 4 --duration 10 --size 960x540
    python benchmarks/record.py --every 16 --json before.json      # the old interface (--every only)
    python benchmarks/record.py --cli                              # also time the real command, end to end

Take numbers under the shared CPU lock: `flock /tmp/cpu.lock python benchmarks/record.py ...`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import viser

from scorepa_viz.app import session as session_mod
from scorepa_viz.app.capture import encode, headless, video
from scorepa_viz.app.server import Viewer
from scorepa_viz.app.capture.plan import parse_size
from scorepa_viz.configs import Source

PIECES = ("resources", "viewer", "chromium", "connect", "sampling", "framing", "scene update",
          "render wait", "caption", "encode", "finish")


class Timers:
    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.capturing = False

    def wrap(self, owner, attr: str, piece: str, only_capturing: bool = False, sets_capturing: bool = False):
        """Replace owner.attr by a timed wrapper that adds its wall time to `piece` (skips a missing attr)."""
        fn = getattr(owner, attr, None)
        if fn is None:
            return
        timers = self

        def timed(*args, **kwargs):
            if only_capturing and not timers.capturing:
                return fn(*args, **kwargs)
            if sets_capturing:
                timers.capturing = True
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                timers.seconds[piece] += time.perf_counter() - t0
                timers.calls[piece] += 1
                if sets_capturing:
                    timers.capturing = False

        timed.__wrapped__ = fn
        setattr(owner, attr, timed)


def instrument(t: Timers) -> None:
    t.wrap(headless, "load_resources", "resources")
    t.wrap(headless, "start_viewer", "viewer")
    t.wrap(headless, "launch_chromium", "chromium")
    t.wrap(Viewer, "wait_for_session", "connect")
    t.wrap(headless, "_sample", "sampling")
    t.wrap(headless, "settle_camera", "framing")
    t.wrap(headless, "_capture", "capture", sets_capturing=True)
    t.wrap(session_mod.Session, "show_frame", "scene update", only_capturing=True)
    t.wrap(viser.ClientHandle, "get_render", "render wait", only_capturing=True)
    t.wrap(video, "annotate", "caption", only_capturing=True)
    t.wrap(encode.VideoWriter, "append", "encode", only_capturing=True)
    t.wrap(encode.VideoWriter, "close", "finish", only_capturing=True)
    t.wrap(encode, "check_video", "finish", only_capturing=True)


def probe(session, size: tuple[int, int], n: int) -> dict[str, float]:
    """ms per get_render of an unchanged scene, and of one that follows a show_frame each time."""
    W, H = size
    cam = video.camera_pose(session.target)
    last = session.frames - 1
    session.show_frame(last)
    session.target.get_render(H, W, wxyz=cam[0], position=cam[1], fov=cam[2], timeout=30)
    t0 = time.perf_counter()
    for _ in range(n):
        session.target.get_render(H, W, wxyz=cam[0], position=cam[1], fov=cam[2], timeout=30)
    still = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i in range(n):
        video.render_frame(session, last - 1 - i % 20, H, W, cam)
    moving = (time.perf_counter() - t0) / n
    return {"render_unchanged_ms": 1000 * still, "render_after_update_ms": 1000 * moving}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", default="chair")
    ap.add_argument("--shape", type=int, default=12)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of video (new interface)")
    ap.add_argument("--every", type=int, default=None, help="every n-th update instead (the old interface)")
    ap.add_argument("--fps", type=float, default=None)
    ap.add_argument("--size", default="960x540")
    ap.add_argument("--out", default=None, help="the video (default: a temporary .mp4)")
    ap.add_argument("--probe", type=int, default=0, help="also time N still and N changing renders")
    ap.add_argument("--cli", action="store_true", help="also time `scorepa-viz record ...` end to end")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args()

    tmp = tempfile.TemporaryDirectory(prefix="bench-record-")
    out = Path(args.out) if args.out else Path(tmp.name) / f"{args.category}.mp4"
    size = parse_size(args.size)
    t = Timers()
    instrument(t)
    config = headless.RecordConfig(out=out, source=Source(category=args.category), shape=args.shape,
                                   samples=args.samples, size=f"{size[0]}x{size[1]}", fps=args.fps, every=args.every,
                                   duration=None if args.every is not None else args.duration)
    probed: dict[str, float] = {}
    if args.probe:  # keep the session: time renders on the warm tab before chromium closes
        orig = headless._capture

        def capture_then_probe(session, *a, **k):
            path = orig(session, *a, **k)
            probed.update(probe(session, size, args.probe))
            return path

        headless._capture = capture_then_probe
    t0 = time.perf_counter()
    headless.record(config, progress=False)
    total = time.perf_counter() - t0

    frames = encode.count_frames(out)
    pieces = {p: round(t.seconds.get(p, 0.0), 3) for p in PIECES}
    # "other": what no timer covered (the capture loop's own overhead counts as other too).
    pieces["other"] = round(total - sum(v for k, v in pieces.items() if k != "other"), 3)
    renders = t.calls.get("render wait", 0)
    result = {
        "args": {k: v for k, v in vars(args).items() if k not in ("json",)},
        "total_s": round(total, 2),
        "pieces_s": pieces,
        "renders": renders,
        "video_frames": frames,
        "render_wait_ms_per_frame": round(1000 * t.seconds.get("render wait", 0.0) / max(renders, 1), 1),
        "capture_ms_per_render": round(1000 * t.seconds.get("capture", 0.0) / max(renders, 1), 1),
        "probe_ms": {k: round(v, 1) for k, v in probed.items()},
        "size_bytes": out.stat().st_size if out.exists() else None,
    }
    if args.cli:
        cmd = [sys.executable, "-m", "scorepa_viz", "record", "--category", args.category, "--shape",
               str(args.shape), "--samples", str(args.samples), "--size", args.size, "--out", str(out)]
        cmd += ["--every", str(args.every)] if args.every is not None else ["--duration", str(args.duration)]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        result["cli_total_s"] = round(time.perf_counter() - t0, 2)

    print(f"record {args.category} shape {args.shape}, K {args.samples}, {args.size}: {total:.1f} s in all, "
          f"{renders} renders, {frames} video frames")
    for name, sec in pieces.items():
        calls = t.calls.get(name, 0)
        per = f"  ({1000 * sec / calls:.0f} ms x {calls})" if calls > 1 else ""
        print(f"  {name:<13} {sec:8.2f} s{per}")
    for k, v in result["probe_ms"].items():
        print(f"  probe {k}: {v:.0f} ms")
    if "cli_total_s" in result:
        print(f"  the command end to end: {result['cli_total_s']:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
