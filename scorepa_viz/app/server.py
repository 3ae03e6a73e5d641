"""The viewer: a viser server with one Session (and its Recorder) per browser tab."""

from __future__ import annotations

import os
import threading
import time
import warnings
from typing import Sequence

import viser

from ..data.process import ShapeRecord
from ..model import EDGE_PRECISIONS
from ..samplers import SamplerConfig
from .address import check_serve_address, url_host
from .keys import Keys
from .links import LinkState, Links
from .capture.record_panel import Recorder
from .resources import Resources, load_resources
from .session import Session
from .capture.stills import Stills
from .workarounds import guard_http_paths


class Viewer:
    """A running viewer: the viser server, the shared Resources, and a Session per connected client."""

    def __init__(self, server: viser.ViserServer, res: Resources, start: LinkState | None = None):
        self.server = server
        self.res = res
        self.start = start or LinkState()  # what each tab opens with (the CLI's flags; the URL's on top)
        self.links: dict[int, Links] = {}
        self.stills: dict[int, Stills] = {}  # the Stills folder of each client's session
        self.sessions: dict[int, Session] = {}
        self.recorders: dict[int, Recorder] = {}  # the Record folder of each client's session
        self._lock = threading.Lock()
        server.scene.set_up_direction("+y")  # our shapes are +y up

        @server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            session = Session(client, res)
            recorder = Recorder(session)
            with self._lock:
                self.sessions[client.client_id] = session
                self.recorders[client.client_id] = recorder
            Keys(session)
            links, stills = Links(session, self.start), Stills(session)
            with self._lock:
                self.links[client.client_id] = links
                self.stills[client.client_id] = stills

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            with self._lock:
                session = self.sessions.pop(client.client_id, None)
                self.recorders.pop(client.client_id, None)
                self.links.pop(client.client_id, None)
                self.stills.pop(client.client_id, None)
            if session is not None:
                session.close()

    @property
    def url(self) -> str:
        """The address to open: the bound host, or for a wildcard (0.0.0.0) this machine's network address."""
        return f"http://{url_host(self.server.get_host())}:{self.server.get_port()}"

    def recorder_of(self, session: Session) -> Recorder:
        """The Recorder attached to `session`."""
        with self._lock:
            return next(self.recorders[cid] for cid, s in self.sessions.items() if s is session)

    def wait_for_session(self, timeout: float = 30.0) -> Session:
        """The session of the tab that connected last, once it has opened (for scripts and tests).

        "Opened" is `Links.ready`: the tab's address has been read (or could not be) and the state it
        opens with applied. Until then the Links thread may still write every sampler knob back, so a
        knob set by the caller before it could be lost (the first version returned on connect).
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                opened = [s for cid, s in self.sessions.items()
                          if cid in self.links and self.links[cid].ready.is_set() and not s.closed]
            if opened:
                return opened[-1]
            time.sleep(0.05)
        raise TimeoutError(f"no browser tab opened {self.url} within {timeout} s")

    def stop(self) -> None:
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
            self.recorders.clear()
        for session in sessions:
            session.close()
        self.server.stop()


def start_viewer(res: Resources, host: str = "127.0.0.1", port: int = 8080, start: LinkState | None = None) -> Viewer:
    """Serve `res` on host:port, or the next free port (said in the terminal); each tab opens with `start`."""
    # A tab closed mid-playback: its session's player may update the GUI once more before the disconnect
    # closes the session, and viser warns in the terminal for each such update. It is not a fault.
    warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning)
    guard_http_paths()  # a 300-character URL segment is a 414, not viser's HTTP 500
    server = viser.ViserServer(host=host, port=port, label="Score-PA viewer", verbose=False)
    viewer = Viewer(server, res, start)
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
    sampler: SamplerConfig | None = None,
    start: LinkState | None = None,
    precision: str = "fp32",
) -> Viewer:
    """Serve the interactive viewer for a category's test split; prints the URL to open.

    checkpoint: the score network (default: the shipped one for `category`, or an UNTRAINED network
    when none exists). data: an HDF5 dataset file (default: the fixed test split). samples: initial K.
    max_fps: most frames a second streamed to each browser. block: serve until Ctrl-C (else return the
    running Viewer). shapes: records to show instead of a file (scripts and tests). allow_remote:
    permit a host other than loopback (see `address.check_serve_address`). sampler: the knobs each
    tab starts from (default: SamplerConfig.for_category(category)). start: the shape, seed, K, compare
    and autostart each tab opens with (links.LinkState; a link's query string goes on top).
    precision: the score network's edge matmuls, "fp32" or "bf16" (`ScoreNet.set_edge_precision`).
    Raises ValueError for a bad host, port or max_fps before anything is loaded; DatasetError /
    CheckpointError (ValueError subclasses) with a clear message on bad inputs.
    """
    warning = check_serve_address(host, port, allow_remote)
    if precision not in EDGE_PRECISIONS:
        raise ValueError(f"--precision must be one of {tuple(EDGE_PRECISIONS)}, got {precision!r}")
    if not max_fps > 0:
        raise ValueError(f"--max-fps must be > 0, got {max_fps}")
    if warning:
        print(warning, flush=True)
    res = load_resources(category, checkpoint, data, bglobal_checkpoint, shapes, samples=samples, max_fps=max_fps,
                         sampler=sampler)
    if start is not None and start.shape is not None and not 0 <= start.shape < len(res.shapes):
        raise ValueError(f"--shape must be in [0, {len(res.shapes) - 1}], got {start.shape}")
    if precision != "fp32":
        res.model.set_edge_precision(precision)
    viewer = start_viewer(res, host, port, start)
    try:  # the print too: a Ctrl-C the instant the address is read may land before the wait
        print(f"Score-PA viewer ({category}, {len(res.shapes)} test shapes): open {viewer.url}", flush=True)
        if block:
            wait_for_interrupt()
    except BaseException:
        viewer.stop()
        raise
    return viewer


def wait_for_interrupt() -> None:
    """Block the main thread until Ctrl-C, SIGINT or SIGTERM raises KeyboardInterrupt (servers run in
    their own threads). The caller stops its server and lets the interrupt go on to the CLI, which
    leaves with 130 or 143 through the same exit as every interrupted command (`cli.entrypoint`). It
    used to swallow the interrupt: the viewer then left through the interpreter's full teardown, and
    once, in a loaded test run, took over 60 s to exit (cause not found)."""
    while True:
        time.sleep(3600)
