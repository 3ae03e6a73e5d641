"""How a recorded run is paced on screen: which recorded frame shows at each moment of a playback or video.

A run's updates are not evenly interesting. Linear in updates, most of the time goes to large σ(t),
where the parts fly far beyond the view, and the C_F final correctors at the smallest σ barely move.
Evenly in log σ(t) (the default) gives each octave of noise the same screen time, so the shape is
seen forming; the final correctors then get a short fixed share (`FINAL_SHARE`), and the end holds.
Pure numpy, no viser: the session's player and the video capture both use it.
"""

from __future__ import annotations

import numpy as np

PACES = ("even in log σ(t)", "updates")  # the Timeline pace choices; the first is the default
FINAL_SHARE = 0.12  # of the playback given to the final-corrector stage (when the run has one)
HOLD_S = 1.5  # the final assembly stays on screen this long before a loop restarts
FINAL_PHASES = ("final-corrector", "final-predictor")


def frame_at(sigma: np.ndarray, phase: list[str], fraction: float, pace: str = PACES[0]) -> int:
    """The recorded frame to show `fraction` (0..1) of the way through a playback; see `paced_frames`."""
    return int(paced_frames(sigma, phase, np.array([fraction]), pace)[0])


def paced_frames(sigma: np.ndarray, phase: list[str], fractions: np.ndarray, pace: str = PACES[0]) -> np.ndarray:
    """Recorded frame indices (len(fractions),) for playback positions `fractions` in [0, 1].

    sigma: (F,) σ(t) of each recorded frame (frame 0 the prior draw); phase: (F,) phase labels.
    pace "updates": evenly in update index. pace "even in log σ(t)": the frames before the final stage
    evenly in log σ(t) over the first 1 - FINAL_SHARE of the playback (the updates of one σ, a step's
    correctors and predictor, sharing its time: `log_sigma_progress`), then the final stage (constant
    σ) evenly in updates. Position 0 is frame 0 and position 1 the last frame, always.
    """
    if pace not in PACES:
        raise ValueError(f"unknown pace {pace!r}; choose one of {', '.join(PACES)}")
    n = len(sigma)
    f = np.clip(np.asarray(fractions, dtype=np.float64), 0.0, 1.0)
    if n <= 1:
        return np.zeros(len(f), dtype=np.int64)
    if pace == PACES[1]:
        return np.round(f * (n - 1)).astype(np.int64)
    final = np.array([p in FINAL_PHASES for p in phase[:n]])
    first_final = int(np.argmax(final)) if final.any() else n
    share = FINAL_SHARE if first_final < n else 0.0
    main_last = max(first_final - 1, 0)  # the last frame before the final stage
    progress = log_sigma_progress(sigma[: main_last + 1])
    out = np.empty(len(f), dtype=np.int64)
    in_main = f <= 1.0 - share
    target = f[in_main] / max(1.0 - share, 1e-12)
    # The first frame whose progress reaches the target.
    out[in_main] = np.minimum(np.searchsorted(progress, target - 1e-12, side="left"), main_last)
    if share > 0:
        g = (f[~in_main] - (1.0 - share)) / share  # 0..1 through the final stage
        out[~in_main] = main_last + np.maximum(np.round(g * (n - 1 - main_last)), 1).astype(np.int64)
    return out


def log_sigma_progress(sigma: np.ndarray) -> np.ndarray:
    """(M,) progress 0..1 of each frame along a run's main stage, evenly in log σ(t), strictly increasing.

    The updates of one time step share its σ: its correctors, then its predictor. Each such group
    shares out the progress up to the next σ evenly, in update order, so that a playback shows
    the corrector and the predictor updates alike. (The first version gave the group one value,
    and a playback then showed only each step's first update: always a corrector, never a predictor.)
    """
    log_s = np.log(np.maximum(np.asarray(sigma, dtype=np.float64), 1e-12))
    m = len(log_s)
    span = log_s[0] - log_s[-1] if m else 0.0
    if m < 2 or not span > 0:
        return np.linspace(0.0, 1.0, max(m, 1))[:m]
    level = np.maximum.accumulate((log_s[0] - log_s) / span)  # non-decreasing: a group repeats its σ
    starts = np.flatnonzero(np.r_[True, level[1:] > level[:-1]])  # first frame of each group
    ends = np.r_[starts[1:], m]
    # Each group runs up to where the next begins; the last (at level 1) gets one average group's width.
    nxt = np.r_[level[starts[1:]], 1.0 + 1.0 / max(len(starts) - 1, 1)]
    out = np.empty(m)
    for a, b, v, w in zip(starts, ends, level[starts], nxt):
        out[a:b] = v + (w - v) * np.arange(b - a) / (b - a)
    return out / nxt[-1]


def video_frames(sigma: np.ndarray, phase: list[str], count: int, pace: str = PACES[0]) -> np.ndarray:
    """`count` (>= 2) recorded frame indices for a video, spread as a playback is; first 0, last the result."""
    if count < 2:
        raise ValueError(f"a video needs at least 2 frames, got {count}")
    return paced_frames(sigma, phase, np.linspace(0.0, 1.0, count), pace)
