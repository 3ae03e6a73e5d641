"""Replays that need no Python: a sampling run as a viser scene recording, played by viser's own client.

An exported folder is self-contained and can be put on any static web host:

    out_dir/index.html        viser's client build (copied from the installed viser package)
    out_dir/recording.viser   the run: every shown update as one timed batch of pose updates
    out_dir/play.html         opens index.html?playbackPath=recording.viser
    out_dir/README.txt        how to serve it
    out_dir/replay.html       all of it in one file that opens from disk (double-click, e-mail, slides)

The recording is made on a private, client-less viser server: a Session there adopts the run and
steps through it, and viser's scene serializer records what it draws (`insert_sleep` between frames).
Its GUI is not serialized, so a label in the scene carries the caption (step, phase, σ(t)).
Browsers refuse `fetch` from file:// pages, so the folder must be served over http:
`scorepa-viz replay DIR` does that on 127.0.0.1. `replay.html` needs neither: viser's client build is
one self-contained page (its scripts inlined), and it plays a recording handed to it inline as
`window.__VISER_EMBED_DATA__` (base64), the mechanism of viser's own `StateSerializer.as_html`
(viser >= 1.1); so nothing is fetched and the file plays from a file:// address.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import io
import os
import shutil
import tempfile
import threading
from html import escape as html_escape
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Callable
from urllib.parse import quote

import viser

from ...atomic import atomic_path
from ...signals import on_exit
from ..address import url_host
from ..trace import Cancelled, wrapped
from ..resources import Resources
from ..session import Session
from .captions import caption, run_title
from .plan import frame_indices
from .video import video_framing
from ..scene.stage import FRAME_FOV

REPLAY_FILE = "recording.viser"
REPLAY_ASPECT = 4 / 3  # the window shape the replay's first view is fitted to (wider ones add room)
REPLAY_HTML = "replay.html"  # the single-file replay
PLAY_HTML = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Score-PA replay</title>
<meta http-equiv="refresh" content="0; url=index.html?playbackPath={file}">
</head><body><p>Opening the replay… <a href="index.html?playbackPath={file}">click here</a> if nothing happens.
It must be served over http (e.g. <code>scorepa-viz replay .</code> or <code>python -m http.server</code>
in this folder); browsers do not load it from a file:// address. <a href="replay.html">replay.html</a>
holds the same replay in one file that opens from disk.</p></body></html>
"""
# viser's player starts again from the top when a recording ends. A lecture wants the run played
# once, resting on the result: this script, put in the client's page, presses the player's pause
# button whenever playback reaches the recording's final hold (HOLD_S seconds long; 1 s in). The
# address's ?loop=1 keeps viser's looping. It reads the playback bar's slider (role "slider",
# aria-valuenow / aria-valuemax, in seconds) and its first button (the play / pause toggle).
PLAY_ONCE_JS = """<script>(function () {
  if (new URLSearchParams(location.search).get("loop") === "1") return;
  var before = -1;
  setInterval(function () {
    var s = document.querySelector('[role="slider"][aria-valuemax]');
    if (!s) return;
    var now = parseFloat(s.getAttribute("aria-valuenow")), end = parseFloat(s.getAttribute("aria-valuemax"));
    var bar = s.closest(".mantine-Paper-root"), button = bar && bar.querySelector("button");
    var playing = button && button.querySelector(".tabler-icon-player-pause-filled");
    if (end > 0 && playing && before < end - {lead} && now >= end - {lead}) button.click();
    before = now;
  }, 40);
})();</script>"""


def play_once(page: str, hold_s: float = 1.5) -> str:
    """A viser client page that pauses its player in the recording's final hold (PLAY_ONCE_JS)."""
    head_end = page.index("</head>")
    return page[:head_end] + PLAY_ONCE_JS.replace("{lead}", f"{max(hold_s - 0.5, 0.1):g}") + page[head_end:]


README = """Score-PA sampling replay ({title})

Played back by viser's own web client (viser {version}); no Python needed to watch it.

  index.html        viser's client
  {file}  the recorded scene ({frames} frames at {fps:g} fps)
  play.html         opens index.html?playbackPath={file}
  {html}       the client and the recording in one file: opens straight from disk

Open {html} in a browser (double-click it, or send it on: it needs nothing else).
Or put this folder on any static web host and open play.html, or serve it locally:
  scorepa-viz replay .          (or: python -m http.server, then open /play.html)
Browsers will not load recording.viser itself from a file:// address; {html} has it inside.
"""


def client_build() -> Path:
    """The installed viser's built web client (a folder holding index.html)."""
    build = Path(viser.__file__).parent / "client" / "build"
    if not (build / "index.html").exists():
        raise RuntimeError(f"viser's client build is missing at {build}; reinstall viser")
    return build


def write_replay_dir(data: bytes, out_dir: str | os.PathLike, title: str = "", frames: int = 0,
                     fps: float = 30.0) -> Path:
    """Write a serialized .viser recording with viser's client beside it into `out_dir`; returns it."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copytree(client_build(), out, dirs_exist_ok=True)
    (out / "index.html").write_text(play_once((client_build() / "index.html").read_text(encoding="utf-8")),
                                    encoding="utf-8")
    (out / REPLAY_FILE).write_bytes(data)
    (out / "play.html").write_text(PLAY_HTML.format(file=REPLAY_FILE), encoding="utf-8")
    (out / "README.txt").write_text(README.format(title=title, version=viser.__version__, file=REPLAY_FILE,
                                                  frames=frames, fps=fps, html=REPLAY_HTML), encoding="utf-8")
    with atomic_path(out / REPLAY_HTML) as tmp:
        tmp.write_text(single_file_html(data, title), encoding="utf-8")
    return out


def single_file_html(data: bytes, title: str = "") -> str:
    """One HTML page that plays the serialized .viser recording `data` from disk: viser's client, the recording inline.

    Raises RuntimeError when the installed client build is not one self-contained page (it would load
    its scripts from beside it, so the file would not stand alone).
    """
    page = (client_build() / "index.html").read_text(encoding="utf-8")
    if "<script src=" in page.replace("'", '"') or "</head>" not in page:
        raise RuntimeError(f"viser {viser.__version__}'s client is not a single page; "
                           "a one-file replay needs viser >= 1.1 (the replay folder still works)")
    inline = (f'<script>window.__VISER_EMBED_DATA__="{base64.b64encode(data).decode("ascii")}";'
              "window.__VISER_EMBED_CONFIG__={darkMode:false};</script>")
    if title:
        page = page.replace("<title>Viser</title>", f"<title>Score-PA replay · {html_escape(title)}</title>", 1)
    head_end = page.index("</head>")
    return play_once(page[:head_end] + inline + page[head_end:])


def private_server() -> viser.ViserServer:
    """A viser server on 127.0.0.1 (a free port) for drawing without clients; +y up, as the viewer."""
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints its URL banner even when not verbose
        server = viser.ViserServer(host="127.0.0.1", port=0, label="Score-PA replay", verbose=False)
    server.scene.set_up_direction("+y")
    return server


def export_replay(session: Session, out_dir: str | os.PathLike, every: int = 1, fps: float = 30.0,
                  hold_s: float = 1.5, cancel: Callable[[], bool] = lambda: False,
                  on_progress: Callable[[int, int], None] | None = None) -> Path:
    """Export the session's run (every `every`-th update and the last, at `fps`) as a replay folder.

    The folder holds the single-file `replay.html` too. See `record_replay` for what is recorded.
    Raises ValueError without a recorded run, Cancelled when `cancel()` turns true.
    """
    data, title, n = record_replay(session, every, fps, hold_s, cancel, on_progress)
    return write_replay_dir(data, out_dir, title, n, fps)


def _copy_view(session: Session, player: Session, server: viser.ViserServer) -> None:
    """What `session` shows beyond its run, onto the replay's `player`: forward noising and the camera.

    The replay opens on the whole layout, fitted to a 4:3 window with no panel beside it (a wider
    window only adds room at the sides), not on the tab's view: that one leaves the right of the
    canvas to the GUI panel and, in another window's shape, cut off the ground truth and B-Global.
    With forward noising on, the tab's view is kept (it is aimed at the noising row).
    """
    noising = bool(session.noising.gui_show.value)
    if noising:  # the forward-noising row, with the same noise and σ
        player.noising.seed = session.noising.seed
        player.noising.gui_log_sigma.value = session.noising.gui_log_sigma.value
        player.noising.gui_show.value = True
    fov = FRAME_FOV
    if noising and isinstance(session.target, viser.ClientHandle):
        cam = session.target.camera
        position, look_at, fov = cam.position, cam.look_at, cam.fov
    else:
        position, look_at = video_framing(session, REPLAY_ASPECT, fov)
    server.initial_camera.fov = fov
    server.initial_camera.position = position
    server.initial_camera.look_at = look_at


def record_replay(session: Session, every: int = 1, fps: float = 30.0, hold_s: float = 1.5,
                  cancel: Callable[[], bool] = lambda: False,
                  on_progress: Callable[[int, int], None] | None = None) -> tuple[bytes, str, int]:
    """The session's run as a serialized .viser recording: (its bytes, the run's title, frames recorded).

    The scene is the session's: same shape, samples, references and teaching aids (forward noising
    included); for a client session, its current camera view. The last frame is held `hold_s`
    seconds before the player loops. Raises ValueError without a recorded run, Cancelled when
    `cancel()` turns true.
    """
    if not session.recordings or session.shape is None:
        raise ValueError("nothing to export yet: sample first")
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    recs = list(session.recordings)
    frames = frame_indices(session.frames, every)
    title = run_title(session)
    res = session.res
    # Only this shape: the private session's constructor prepares shape 0, which is then this one.
    one = Resources(res.category, [session.shape.record], res.model, res.model_label, res.bglobal,
                    max_fps=res.max_fps, default_k=res.default_k)
    server = private_server()
    player = None
    try:
        player = Session(server, one)
        player.adopt_run(session)
        equation = bool(session.panels.gui_equation.value)
        player.set_quietly(player.panels.gui_caption, False)  # the narration goes in the replay's caption below
        _copy_view(session, player, server)
        origins = session.stage.layout().samples  # (lanes, K, 3)
        above = (float(origins[..., 0].mean()), session.shape.label_y + 0.8, float(origins[..., 2].min()))  # over the samples
        label = server.scene.add_label("/replay/caption", "", position=above, anchor="bottom-center",
                                       font_screen_scale=1.1)

        def show(f: int) -> None:
            with server.atomic():
                player.show_frame(f)
                cap = caption(recs, f, title, equation)
                label.text = "\n".join((cap.title,) + cap.lines + (wrapped(cap.narration),))

        show(int(frames[0]))
        serializer = server.get_scene_serializer()  # snapshot of the scene at the first frame, then every change
        for n, f in enumerate(frames):
            if cancel():
                raise Cancelled  # the private server, and the serializer with it, stops below
            show(int(f))
            serializer.insert_sleep(1.0 / fps)
            if on_progress is not None:
                on_progress(n + 1, len(frames))
        serializer.insert_sleep(hold_s)
        data = serializer.serialize()
    finally:
        if player is not None:
            player.close()
        server.stop()
    return data, title, len(frames)


# -- serving --------------------------------------------------------------------------------------
class _QuietHandler(SimpleHTTPRequestHandler):
    """Serves only regular files inside its folder: no listings, and no symlink that leads out of it."""

    def log_message(self, format, *args) -> None:  # noqa: A002 (the base class's name)
        pass

    def list_directory(self, path):
        self.send_error(404, "no listing")
        return None

    def send_head(self):
        path = Path(self.translate_path(self.path))
        if path.is_dir():
            path = path / "index.html"
        root = Path(self.directory).resolve()
        real = path.resolve()
        if not real.is_relative_to(root) or not real.is_file():
            self.send_error(404, "not found")
            return None
        return super().send_head()


def serve_replay(path: str | os.PathLike, host: str = "127.0.0.1", port: int = 0
                 ) -> tuple[ThreadingHTTPServer, str]:
    """Serve a replay folder, or a single .viser file (with viser's client), in a background thread.

    Returns (the http server: call .shutdown() to stop it, the URL that plays the recording).
    Raises FileNotFoundError when there is no recording to serve.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if path.is_dir():
        candidates = [path / REPLAY_FILE] if (path / REPLAY_FILE).exists() else sorted(path.glob("*.viser"))
        if not candidates:
            raise FileNotFoundError(f"{path}: no .viser recording in this folder")
        root, name = path, candidates[0].name
        if not (root / "index.html").exists():  # a bare folder of recordings: borrow the client
            root = _with_client(candidates[0])
    else:
        if path.suffix != ".viser":
            raise ValueError(f"{path}: expected a .viser recording or a replay folder")
        root, name = _with_client(path), path.name
    handler = functools.partial(_QuietHandler, directory=str(root))
    httpd = ThreadingHTTPServer((host, port), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True, name="scorepa-replay-http").start()
    return httpd, f"http://{url_host(host)}:{httpd.server_address[1]}/index.html?playbackPath={quote(name)}"


def _with_client(recording: Path) -> Path:
    """A temporary folder with viser's client and a copy of `recording` (removed at exit)."""
    root = Path(tempfile.mkdtemp(prefix="scorepa-replay-"))
    on_exit(shutil.rmtree, root, ignore_errors=True)
    shutil.copytree(client_build(), root, dirs_exist_ok=True)
    (root / "index.html").write_text(play_once((root / "index.html").read_text(encoding="utf-8")), encoding="utf-8")
    shutil.copyfile(recording, root / recording.name)
    return root
