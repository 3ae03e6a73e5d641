"""The viewer: a viser server with one Session (and its Recorder) per browser tab."""

from __future__ import annotations

import threading
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import tyro
import viser

from ..configs import SamplerFlags, Source, SourceField, given_knobs, sampler_config
from ..constants import CATEGORIES, MAX_SAMPLES
from ..data.process import ShapeRecord
from .address import check_serve_address, url_host
from .keys import Keys
from .links import LinkState, Links
from .capture.record_panel import Recorder
from .resources import Resources, load_resources
from .session import Session
from .capture.replay import serve_replay
from .capture.stills import Stills
from .workarounds import guard_http_paths


WAKE_S = 0.2  # the main thread's sleep slices while it serves (wait_for_interrupt)


class Viewer:
    """A running viewer: the viser server, the shared Resources, and a Session per connected client."""

    def __init__(self, server: viser.ViserServer, res: Resources, start: LinkState | None = None,
                 load: Callable[[str], Resources] | None = None):
        """load: a category's Resources (checkpoint and test split), for the tabs' category selector;
        None offers only `res`'s category."""
        self.server = server
        self.res = res
        self.start = start or LinkState()  # what each tab opens with (the CLI's flags; the URL's on top)
        self.links: dict[int, Links] = {}
        self.stills: dict[int, Stills] = {}  # the Stills folder of each client's session
        self.sessions: dict[int, Session] = {}
        self.recorders: dict[int, Recorder] = {}  # the Record folder of each client's session
        self._lock = threading.Lock()
        self._load = load
        self._loaded: dict[str, Resources] = {res.category: res}  # each category loaded once, shared by the tabs
        self.categories = CATEGORIES if load is not None else (res.category,)
        server.scene.set_up_direction("+y")  # our shapes are +y up

        @server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            self._open(client, res, self.start)

        @server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            session = self._forget(client)
            if session is not None:
                session.close()

    def _open(self, client: viser.ClientHandle, res: Resources, start: LinkState, page_url: str | None = None) -> None:
        """A session of `res` for `client`, with its Record, Step, Link and Stills folders."""
        session = Session(client, res, categories=self.categories)
        session.on_category = lambda category: self.switch_category(client, category)
        recorder = Recorder(session)
        with self._lock:
            self.sessions[client.client_id] = session
            self.recorders[client.client_id] = recorder
        Keys(session)
        links = Links(session, start, read_url=page_url is None)
        if page_url is not None:  # a category switch: the tab's address is known, its query already applied
            links.page_url = page_url
            links.refresh()
        stills = Stills(session)
        with self._lock:
            self.links[client.client_id] = links
            self.stills[client.client_id] = stills

    def _forget(self, client: viser.ClientHandle) -> Session | None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
            self.recorders.pop(client.client_id, None)
            self.links.pop(client.client_id, None)
            self.stills.pop(client.client_id, None)
        return session

    def switch_category(self, client: viser.ClientHandle, category: str) -> None:
        """Give the tab a fresh session of `category` (its model and test split, loaded once), without a restart."""
        old = self.sessions.get(client.client_id)
        try:
            res = self._loaded.get(category) or self._load(category)
        except (ValueError, OSError) as e:  # a missing or bad checkpoint: say so, keep the tab as it was
            if old is not None:
                old.notify(f"Can't load {category}", str(e), error=True)
                old.set_quietly(old.panels.gui_category, old.res.category)
            return
        self._loaded[category] = res
        page_url = self.links[client.client_id].page_url if client.client_id in self.links else None
        session = self._forget(client)
        if session is not None:
            session.close()
        client.gui.reset()
        client.scene.reset()
        self._open(client, res, LinkState(), page_url=page_url or "")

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


def start_viewer(res: Resources, host: str = "127.0.0.1", port: int = 8080, start: LinkState | None = None,
                 load: Callable[[str], Resources] | None = None) -> Viewer:
    """Serve `res` on host:port, or the next free port (said in the terminal); each tab opens with
    `start`; `load` gives the other categories' Resources for the tabs' category selector."""
    # A tab closed mid-playback: its session's player may update the GUI once more before the disconnect
    # closes the session, and viser warns in the terminal for each such update. It is not a fault.
    warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning)
    guard_http_paths()  # a 300-character URL segment is a 414, not viser's HTTP 500
    server = viser.ViserServer(host=host, port=port, label="Score-PA viewer", verbose=False)
    viewer = Viewer(server, res, start, load)
    if port != 0 and server.get_port() != port:
        print(f"port {port} is in use; using port {server.get_port()} instead", flush=True)
    return viewer


@dataclass(frozen=True)
class ViewConfig:
    """Serve the interactive Score-PA viewer and print the URL to open."""

    source: SourceField = Source()
    host: str = "127.0.0.1"  # interface to serve on (keep 127.0.0.1 unless you mean to share it).
    port: int = 8080  # port to serve on; the next free one when taken.
    samples: int = 4  # initial number K of side-by-side samples (1-10).
    max_fps: float = 30.0  # most frames a second streamed to each browser tab.
    allow_remote: bool = False  # permit a --host other than loopback (the GUI has no access control).
    sampler: SamplerFlags = SamplerFlags()  # the knobs each tab starts with (a script may give a SamplerConfig).
    shape: int = 0  # test shape each tab opens at.
    seed: int = 0  # seed of each tab's first run.
    compare: bool = False  # start in "Compare PC vs FPC" (two rows from the same noise).
    autostart: bool = False  # sample as soon as a tab opens (a link's ?autostart=1 does the same).
    present: bool = False  # open in presentation mode: caption and labels for a lecture hall (?present=1).

    def start_state(self) -> LinkState:
        """What each tab opens with (a link's query string goes on top of it)."""
        return LinkState(shape=self.shape, seed=self.seed, samples=self.samples, compare=self.compare,
                         present=self.present or None, autostart=self.autostart, sampler=given_knobs(self.sampler))


def run_viewer(config: ViewConfig = ViewConfig(), *, block: bool = True,
               shapes: Sequence[ShapeRecord] | None = None) -> Viewer:
    """Serve the interactive viewer for `config`; prints the URL to open.

    block: serve until Ctrl-C (else return the running Viewer). shapes: records to show instead of a
    file (scripts and tests). Each tab opens with the config's shape, seed, K, compare, autostart and
    knobs (a link's query string goes on top). Raises ValueError for a bad host, port, max_fps, K,
    shape or seed before anything is loaded where it can; DatasetError / CheckpointError (ValueError
    subclasses) with a clear message on bad inputs.
    """
    if not 1 <= config.samples <= MAX_SAMPLES:
        raise ValueError(f"--samples must be between 1 and {MAX_SAMPLES}, got {config.samples}")
    if config.shape < 0 or config.seed < 0:
        raise ValueError(f"--shape and --seed must be >= 0, got {config.shape} and {config.seed}")
    warning = check_serve_address(config.host, config.port, config.allow_remote)
    if not config.max_fps > 0:
        raise ValueError(f"--max-fps must be > 0, got {config.max_fps}")
    if warning:
        print(warning, flush=True)
    category = config.source.category
    res = load_resources(config.source, shapes=shapes, samples=config.samples, max_fps=config.max_fps,
                         sampler=sampler_config(config.sampler, category))
    res.check_shape(config.shape)
    src = config.source
    # The category selector switches between the shipped models and test splits; a tab of a given
    # checkpoint, data file or shape list keeps its category.
    shipped = shapes is None and src.checkpoint is None and src.data is None and src.bglobal_checkpoint is None
    load = (lambda c: load_resources(replace(src, category=c), samples=config.samples, max_fps=config.max_fps,
                                     sampler=sampler_config(config.sampler, c))) if shipped else None
    viewer = start_viewer(res, config.host, config.port, config.start_state(), load)
    try:  # the print too: a Ctrl-C the instant the address is read may land before the wait
        print(f"Score-PA viewer ({category}, {len(res.shapes)} test shapes): open {viewer.url}", flush=True)
        if block:
            wait_for_interrupt()
    except BaseException:
        viewer.stop()
        raise
    return viewer


@dataclass(frozen=True)
class ReplayConfig:
    """Serve an exported replay folder (or a .viser file) locally and print the URL that plays it."""

    path: tyro.conf.Positional[Path]  # a folder written by `record --replay-out` or the viewer's Export replay, or a .viser file.
    port: int = 0  # the port to serve on (0: a free one).
    host: str = "127.0.0.1"  # the address to serve on (127.0.0.1: this machine only).
    allow_remote: bool = False  # permit a host other than loopback (anyone who can reach it can watch).


def run_replay(config: ReplayConfig, *, block: bool = True):
    """Serve `config.path` until Ctrl-C (block) or return (the http server, its URL)."""
    warning = check_serve_address(config.host, config.port, config.allow_remote)
    if warning:
        print(warning, flush=True)
    try:
        httpd, url = serve_replay(config.path, config.host, config.port)
    except FileNotFoundError:  # no recording there: say so, not "can't serve"
        raise
    except OSError as e:  # the port is taken, say
        raise ValueError(f"can't serve on {config.host}:{config.port} ({e.strerror or e})") from None
    if not block:
        return httpd, url
    try:
        print(f"serving {config.path} — open {url}  (Ctrl-C to stop)", flush=True)
        wait_for_interrupt()
    finally:
        httpd.shutdown()


def wait_for_interrupt() -> None:
    """Block the main thread until Ctrl-C, SIGINT or SIGTERM raises KeyboardInterrupt (servers run in
    their own threads). The caller stops its server and lets the interrupt go on to the CLI, which
    leaves with 130 or 143 through the same exit as every interrupted command (`cli.entrypoint`).

    It sleeps in short slices. Python runs signal handlers in the main thread, but the kernel may
    deliver a signal to any thread; one that lands on a server thread only marks the handler due,
    and a main thread asleep in one long `time.sleep(3600)` ran it an hour later. That is how a
    viewer interrupted the instant it printed its address hung for minutes (issue 23: its stack
    was `wait_for_interrupt`, its handler installed, the signal taken). A slice ends at most
    WAKE_S after such a signal, and the handler then runs.
    """
    while True:
        time.sleep(WAKE_S)
