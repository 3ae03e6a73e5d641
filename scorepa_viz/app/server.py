"""`run_viewer(...)`: load the test split and the models, serve the viewer, one Session per browser tab."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Sequence

import torch
import viser

from ..data.process import ShapeRecord
from ..model import ModelConfig, ScoreNet
from .address import check_serve_address
from .session import Resources, Session

# The CPU-sized network used when no checkpoint exists yet (clearly labelled UNTRAINED in the GUI).
UNTRAINED_CONFIG = ModelConfig(feat_len=128, pointnet_channels=(64, 64, 128, 256), encoder_points=256)


class Viewer:
    """A running viewer: the viser server, the shared Resources, and a Session per connected client."""

    def __init__(self, server: viser.ViserServer, res: Resources):
        self.server = server
        self.res = res
        self.sessions: dict[int, Session] = {}
        self._lock = threading.Lock()
        server.scene.set_up_direction("+y")  # our shapes are +y up

        @server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            session = Session(client, res)
            with self._lock:
                self.sessions[client.client_id] = session

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            with self._lock:
                session = self.sessions.pop(client.client_id, None)
            if session is not None:
                session.close()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "localhost" if host in ("0.0.0.0", "::") else host
        return f"http://{host}:{self.server.get_port()}"

    def wait_for_session(self, timeout: float = 30.0) -> Session:
        """The first client's session, once a browser has connected (for scripts and tests)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if self.sessions:
                    return next(iter(self.sessions.values()))
            time.sleep(0.05)
        raise TimeoutError(f"no browser connected to {self.url} within {timeout} s")

    def stop(self) -> None:
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for session in sessions:
            session.close()
        self.server.stop()


def untrained_model(seed: int = 0) -> ScoreNet:
    """A deterministic, untrained ScoreNet of UNTRAINED_CONFIG, in eval mode."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = ScoreNet(UNTRAINED_CONFIG)
    return model.eval()


def load_models(category: str, checkpoint: str | os.PathLike | None, bglobal_checkpoint: str | os.PathLike | None):
    """(score model, its GUI label, B-Global or None, notes for the terminal).

    An explicitly given checkpoint that is missing or does not match raises CheckpointError; a missing
    default checkpoint falls back to an UNTRAINED network, a missing default B-Global is skipped.
    """
    from ..checkpoint import CheckpointError, load_checkpoint
    from ..paths import default_checkpoint

    notes = []
    path = Path(checkpoint) if checkpoint is not None else default_checkpoint(category)
    if checkpoint is None and not path.exists():
        model = untrained_model()
        label = f"⚠ **UNTRAINED model** — no checkpoint at `{path}`; assemblies will not converge."
        notes.append(f"warning: no checkpoint at {path}: using an UNTRAINED model (train one, or pass --checkpoint)")
    else:
        loaded = load_checkpoint(path, category=category, kind="score")
        model = loaded.model
        steps = loaded.meta.get("training", {}).get("steps")
        label = f"Model: `{path.name}`" + (f" · {steps} training steps" if steps is not None else "")
        source = loaded.meta.get("provenance", {}).get("source")
        if source:  # e.g. the paper's own pretrained model, brought in by import-official
            label += f" · {source} (`{loaded.meta['provenance'].get('file', '?')}`)"

    bglobal = None
    bg_path = Path(bglobal_checkpoint) if bglobal_checkpoint is not None else default_checkpoint(category, "bglobal")
    if bglobal_checkpoint is not None or bg_path.exists():
        try:
            bglobal = load_checkpoint(bg_path, category=category, kind="bglobal").model
            label += f"\n\nB-Global: `{bg_path.name}`"
        except CheckpointError:
            if bglobal_checkpoint is not None:
                raise
            notes.append(f"warning: B-Global checkpoint {bg_path} can't be used; showing no baseline")
    return model, label, bglobal, notes


def start_viewer(res: Resources, host: str = "127.0.0.1", port: int = 8080) -> Viewer:
    """Serve `res` on host:port, or the next free port (said in the terminal)."""
    server = viser.ViserServer(host=host, port=port, label="Score-PA viewer", verbose=False)
    viewer = Viewer(server, res)
    if port != 0 and server.get_port() != port:
        print(f"port {port} is in use; using port {server.get_port()} instead", flush=True)
    return viewer


def run_viewer(
    category: str = "chair",
    checkpoint: str | os.PathLike | None = None,
    data: str | os.PathLike | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    bglobal_checkpoint: str | os.PathLike | None = None,
    samples: int = 4,
    max_fps: float = 30.0,
    block: bool = True,
    shapes: Sequence[ShapeRecord] | None = None,
    allow_remote: bool = False,
) -> Viewer:
    """Serve the interactive viewer for a category's test split; prints the URL to open.

    checkpoint: the score network (default: the shipped one for `category`, or an UNTRAINED network
    when none exists). data: an HDF5 dataset file (default: the fixed test split). samples: initial K.
    max_fps: most frames a second streamed to each browser. block: serve until Ctrl-C (else return the
    running Viewer). shapes: records to show instead of a file (scripts and tests). allow_remote:
    permit a host other than loopback (see `address.check_serve_address`).
    Raises ValueError for a bad host, port or max_fps before anything is loaded; DatasetError / CheckpointError (ValueError subclasses) with a clear message on bad inputs.
    """
    warning = check_serve_address(host, port, allow_remote)
    if not max_fps > 0:
        raise ValueError(f"--max-fps must be > 0, got {max_fps}")
    if warning:
        print(warning, flush=True)
    if shapes is None:
        from ..data.h5format import ShapeFile
        from ..paths import test_split

        shapes = ShapeFile(data if data is not None else test_split(category), category=category)
    model, label, bglobal, notes = load_models(category, checkpoint, bglobal_checkpoint)
    for note in notes:
        print(note, flush=True)
    res = Resources(category, shapes, model, label, bglobal, max_fps=max_fps, default_k=int(min(max(samples, 1), 10)))
    viewer = start_viewer(res, host, port)
    print(f"Score-PA viewer ({category}, {len(shapes)} test shapes): open {viewer.url}", flush=True)
    if not block:
        return viewer
    try:
        wait_for_interrupt()
    finally:
        viewer.stop()
    return viewer


def wait_for_interrupt() -> None:
    """Block the main thread until Ctrl-C (servers run in their own threads)."""
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
