"""A session's run in its sampling thread: advance the sampler, stream frames, score the result.

`sample_run` is the body of the `scorepa-sample-*` thread (Session._run calls it; the session then
starts the playback). It streams at most `max_fps` frames a second while every update is recorded,
so a slow browser costs frames on screen, never steps of the run.
"""

from __future__ import annotations

import threading
import time

from .runs import Job, Run, score_run
from .trace import Cancelled, curve_frames


def sample_run(session, job: Job, cancel: threading.Event) -> None:
    """Run `job` on `session` until it ends or `cancel` is set; leaves `session.state` done or stopped."""
    run = Run(job, session.res.model)
    with session.drawing:
        session.recordings, session.scores = run.recordings, []
        session.reveal(False)
        prepare_timeline(session, running=True)
    total = run.total
    session.set_status(f"sampling — {total} updates × {job.k} samples")
    session.show_frame(0)
    interval = 1.0 / max(session.res.max_fps, 1e-3)
    start = next_draw = time.perf_counter()
    frames_sent = 1
    while not cancel.is_set() and run.advance():
        now = time.perf_counter()
        if now >= next_draw:
            session.show_frame(session.frames - 1)
            frames_sent += 1
            next_draw = now + interval
    elapsed = time.perf_counter() - start
    session.show_frame(session.frames - 1)
    updates = run.updates
    session.stats = {"updates": updates, "seconds": elapsed, "frames_sent": frames_sent + 1,
                     "updates_per_s": updates / max(elapsed, 1e-9), "frames_per_s": (frames_sent + 1) / max(elapsed, 1e-9)}
    if cancel.is_set():
        session.state = "stopped"
        session.set_status(f"stopped at update {session.frames - 1} of {total}")
        return

    session.state = "metrics"
    session.set_status(f"computing metrics… ({updates} updates in {elapsed:.1f} s)")
    metrics_start = time.perf_counter()
    frames = curve_frames(session.frames)
    try:
        scores = score_run(session.recordings, job.shape.truth, frames, cancel.is_set)
    except Cancelled:
        session.state = "stopped"
        session.set_status("stopped while computing metrics")
        return
    with session.drawing:
        session.scores = scores
        session.revealed = False
        # With autoplay the playback reveals them at its end; without, the run stands at its end now.
        session.reveal(not session.panels.gui_autoplay.value and session.frame >= session.frames - 1)
    session.stats["metrics_seconds"] = time.perf_counter() - metrics_start
    session.state = "done"
    session.set_status(f"done — {updates} updates in {elapsed:.1f} s "
                       f"({session.stats['updates_per_s']:.0f} updates/s, {session.stats['frames_per_s']:.0f} frames/s streamed)")


def prepare_timeline(session, running: bool) -> None:
    """The Stop button, the timeline and Play for a run that is `running` or over."""
    p = session.panels
    n = session.frames
    p.gui_stop.disabled = not running
    p.gui_timeline.disabled = p.gui_play.disabled = running or n < 2
    if n >= 2:
        total = max(r.x.shape[0] for r in session.recordings) - 1
        p.gui_timeline.max = total if running else n - 1
