"""The viewer, or a replay of one run, inside a Jupyter notebook.

    from scorepa_viz.notebook import show
    show("chair", 12, seed=3, samples=4)                 # a live viewer in the cell (this machine's kernel)
    show("chair", 12, mode="replay")                      # one recorded run, self-contained in the notebook

A live viewer is the ordinary viewer, served on 127.0.0.1 by the kernel and shown in an iframe; it
opens with the given state (the same as a "Copy link" URL) and starts sampling. It needs the browser
on the kernel's machine (local Jupyter). A replay samples the run in the kernel with no browser,
records it as viser's scene recording and embeds the single-file player (`replay.html`) in the
cell, so it needs no server and survives in a saved notebook (Colab, nbviewer, a remote kernel).

viser 1.1.1 has no notebook widget of its own for a live server (its `scene.show()` embeds a static
snapshot of the scene); both objects here render through IPython's `_repr_html_` protocol, so
nothing of Jupyter is imported unless you call `.display()`.
"""

from __future__ import annotations

import contextlib
import html
import io
import os
from dataclasses import dataclass, field
from pathlib import Path

from .samplers import SamplerConfig

MODES = ("viewer", "replay")


@dataclass
class LiveViewer:
    """A viewer served by this kernel; `url` reproduces the run (shape, seed, K, sampler) in any tab."""

    viewer: object  # scorepa_viz.app.Viewer
    url: str
    height: int = 640

    def _repr_html_(self) -> str:
        return (f'<iframe src="{html.escape(self.url, quote=True)}" width="100%" height="{self.height}" '
                'style="border:1px solid #ddd" allow="clipboard-write"></iframe>')

    def display(self) -> None:
        _display(self)

    def stop(self) -> None:
        """Stop the viewer (its port is freed)."""
        self.viewer.stop()

    def __repr__(self) -> str:
        return f"LiveViewer({self.url})"


@dataclass
class Replay:
    """One recorded run as a self-contained HTML page (`html`), shown inline; `save(path)` writes it."""

    html: str
    title: str
    frames: int
    height: int = 520
    data: bytes = field(default=b"", repr=False)  # the .viser recording inside `html`

    def _repr_html_(self) -> str:
        # srcdoc keeps the page inside the notebook: no file to serve, nothing fetched.
        return (f'<iframe srcdoc="{html.escape(self.html, quote=True)}" width="100%" height="{self.height}" '
                'style="border:1px solid #ddd"></iframe>')

    def display(self) -> None:
        _display(self)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the page (atomically); it opens from disk in any browser."""
        from .atomic import atomic_path

        with atomic_path(path) as tmp:
            tmp.write_text(self.html, encoding="utf-8")
        return Path(path)

    def __repr__(self) -> str:
        return f"Replay({self.title!r}, {self.frames} frames, {len(self.html) // 1024} KiB)"


def show(category: str = "chair", shape: int = 0, *, seed: int = 0, samples: int = 4, compare: bool = False,
         sampler: SamplerConfig | None = None, mode: str = "viewer", autostart: bool = True, height: int | None = None,
         checkpoint: str | os.PathLike | None = None, data: str | os.PathLike | None = None, port: int = 0,
         every: int = 2, fps: float = 30.0, resources=None) -> LiveViewer | Replay:
    """A viewer (mode "viewer") or a replay (mode "replay") of `shape` of `category`'s test split, for a notebook cell.

    seed, samples (K), compare (PC and FPC rows), sampler (default: the category's knobs): the run.
    autostart: the live viewer starts sampling when the cell shows it. port: the live viewer's (0: a
    free one). every, fps: the replay's frames (every n-th update, and the last) and pace.
    checkpoint, data: as the CLI's; resources: shapes and model to use instead (scripts and tests).
    Returns an object that Jupyter renders inline (an iframe); raises ValueError for a bad argument.
    """
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
    from .app.resources import load_resources
    from .configs import Source

    res = resources if resources is not None else load_resources(
        Source(category=category, checkpoint=checkpoint, data=data), samples=samples, sampler=sampler)
    res.check_shape(shape, "shape")
    config = sampler if sampler is not None else res.initial_config()
    if mode == "viewer":
        return _live(res, shape, seed, samples, compare, config, autostart, port, height or 640)
    return _replay(res, shape, seed, samples, compare, config, every, fps, height or 520)


def _live(res, shape, seed, samples, compare, config, autostart, port, height) -> LiveViewer:
    from dataclasses import asdict

    from .app.links import LinkState, to_query
    from .app.server import start_viewer

    state = LinkState(shape=shape, seed=seed, samples=samples, compare=compare, autostart=autostart,
                      sampler=asdict(config))
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints its URL banner even when not verbose
        viewer = start_viewer(res, host="127.0.0.1", port=port, start=state)
    return LiveViewer(viewer, f"{viewer.url}/?{to_query(state)}", height)


def _replay(res, shape, seed, samples, compare, config, every, fps, height) -> Replay:
    from .app.capture.replay import private_server, record_replay, single_file_html
    from .app.session import Session

    server = private_server()
    session = None
    try:
        session = Session(server, res)
        session.panels.gui_autoplay.value = False  # nobody watches this session: record right after sampling
        session.sample(config=config, shape=shape, k=samples, seed=seed, compare=compare)
        if not session.wait() or session.state != "done":
            raise RuntimeError(f"sampling did not finish: {session.state}")
        recording, title, frames = record_replay(session, every=every, fps=fps)
    finally:
        if session is not None:
            session.close()
        server.stop()
    return Replay(single_file_html(recording, title), title, frames, height, recording)


def _display(obj) -> None:
    try:
        from IPython.display import display
    except ImportError:
        raise ImportError("showing this needs IPython (a Jupyter kernel has it: pip install jupyterlab); "
                          "without it, open .url in a browser or .save() the replay") from None
    display(obj)
