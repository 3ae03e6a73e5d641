"""Playing a finished run back on the timeline at a watchable pace: the Play button, autoplay and the keys.

The session starts and stops it in its player slot (`Session.toggle_play`); this is the loop itself.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import viser

from .pacing import HOLD_S, paced_frames


def play_timeline(cancel: threading.Event, session) -> None:
    """Advance `session`'s timeline in real time: the whole run takes the Playback length, paced as chosen."""
    p = session.panels
    rec = max(session.recordings, key=lambda r: r.n_frames)
    sigma, phase, n = rec.sigma[: rec.n_frames], rec.phase[: rec.n_frames], session.frames
    grid = np.linspace(0.0, 1.0, 1001)
    interval = 1.0 / max(session.res.max_fps, 1e-3)
    # Start where the timeline stands: the first playback position that shows this frame or a later one.
    pace = p.gui_pace.value
    position = float(grid[min(np.searchsorted(paced_frames(sigma, phase, grid, pace), session.frame), 1000)])
    last = time.perf_counter()
    while not cancel.wait(interval):
        now = time.perf_counter()
        position += (now - last) / max(float(p.gui_speed.value), 1e-3)
        last = now
        if position >= 1.0:
            session.show_frame(n - 1)
            if cancel.wait(HOLD_S) or not p.gui_loop.value:
                break
            position, last, pace = 0.0, time.perf_counter(), p.gui_pace.value
        frame = int(paced_frames(sigma, phase, np.array([position]), pace)[0])
        if frame != session.frame:
            session.show_frame(frame)
    p.gui_play.label = "Play"
    p.gui_play.icon = viser.Icon.PLAYER_PLAY
    session.log_event(f"the player ended at frame {session.frame} of {n} (cancelled {cancel.is_set()})")
