"""The Record folder of a viewer tab: "Record video" and "Export replay" over the session's finished run.

Attached by the viewer (server.py) to each client's session; a session works without one.
"""

from __future__ import annotations

import io
import traceback
import zipfile
from pathlib import Path

import viser

from ..controls.callbacks import clamped
from ..controls.layout import RECORD_SIZES
from ..trace import Cancelled
from .replay import export_replay
from ..session import Session
from .plan import GIF_FPS, parse_size
from .video import capture_video
from .captions import run_stem


def recordings_dir() -> Path:
    """Where the viewer saves videos and replays: recordings/ under the working directory."""
    return Path.cwd() / "recordings"


class Recorder:
    """Wires `session`'s Record folder (and shows it); `last_path` is the last file or folder written."""

    def __init__(self, session: Session):
        self.session = session
        self.last_path: Path | None = None  # (for scripts and tests)
        p = session.panels
        p.record_folder.visible = True
        p.gui_record.on_click(lambda _: self.record_video())
        p.gui_export_replay.on_click(lambda _: self.export_replay())

    def record_video(self) -> bool:
        """Start recording the run in the background; False (and a notification) when it can't.

        Video length > 0: that many seconds (a title card, the run evenly in log σ(t), a hold on the
        result); 0: one frame per n-th update. Written atomically under recordings/: the file
        appears only once it is finished and reads back whole.
        """
        s = self.session
        if not isinstance(s.target, viser.ClientHandle):
            s.notify("Can't record", "a video is rendered by a browser tab; open the viewer and press Record there.")
            return False
        every, fps = self._every_fps()
        length = float(clamped(self.session, "record_length", s.panels.gui_record_length))
        fmt = s.panels.gui_record_format.value
        size = self._size()
        if fmt == "gif":  # a GIF frame is a whole palette image: fewer of them keep a 10 s clip under 5 MB
            fps = min(fps, int(GIF_FPS))
        plan = dict(every=every) if length <= 0 else dict(duration=length)
        path = recordings_dir() / f"{run_stem(s)}.{fmt}" if s.recordings else None

        def work(cancel) -> None:
            self._status("rendering…", 0.0)
            capture_video(s, path, fps=fps, size=size, fmt=fmt, cancel=cancel.is_set, on_progress=self._progress,
                          **plan)
            data = path.read_bytes()
            s.target.send_file_download(path.name, data, save_immediately=True)
            self.last_path = path
            self._status(f"saved `{_shown(path)}` ({len(data) / 1e6:.1f} MB, {size[0]}×{size[1]}) "
                         f"and sent it to your browser", 100.0)

        return self._start(self._guarded(work, "recording", "Recording"), "record")

    def export_replay(self) -> bool:
        """Start exporting the run as a standalone replay folder (zipped to the browser); False when it can't."""
        s = self.session
        every, fps = self._every_fps()
        out = recordings_dir() / f"{run_stem(s)}_replay" if s.recordings else None

        def work(cancel) -> None:
            self._status("exporting the replay…", 0.0)
            export_replay(s, out, every=every, fps=fps, cancel=cancel.is_set, on_progress=self._progress)
            data = zip_folder(out)
            s.target.send_file_download(f"{out.name}.zip", data, save_immediately=True)
            self.last_path = out
            self._status(f"saved `{_shown(out)}/` and sent it to your browser as a zip ({len(data) / 1e6:.1f} MB); "
                         f"serve it with `scorepa-viz replay {_shown(out)}`", 100.0)

        return self._start(self._guarded(work, "export", "Export"), "export")

    # -- helpers -----------------------------------------------------------------------------------
    def _guarded(self, work, what: str, title: str):
        """A background task that reports cancellation and failure in the Record folder, never dies silently."""

        def task(cancel) -> None:
            try:
                work(cancel)
            except Cancelled:
                self._status(f"{what} cancelled", 0.0)
            except Exception as e:
                traceback.print_exc()
                self._status(f"{what} failed: {e}", 0.0)
                self.session.notify(f"{title} failed", f"{type(e).__name__}: {e}", error=True)

        return task

    def _start(self, task, name: str) -> bool:
        s = self.session
        if s.sampling:
            s.notify("Still sampling", "wait for the run to finish, then record it.")
        elif not s.recordings:
            s.notify("Nothing to record", "press Sample first; Record captures the run on the timeline.")
        elif s.busy:
            s.notify("Already recording", "one recording at a time.")
        elif s.run_task(task, name):
            return True
        return False

    def _every_fps(self) -> tuple[int, int]:
        p = self.session.panels
        return int(clamped(self.session, "record_every", p.gui_record_every)), \
            int(clamped(self.session, "record_fps", p.gui_record_fps))

    def _size(self) -> tuple[int, int]:
        """The chosen size; "browser window" is the 3D view's size in device pixels as the tab reports it
        (viser's client lowers its pixel ratio, to 75 % at worst, on a slow GPU: pick a fixed size for an
        exact one)."""
        choice = self.session.panels.gui_record_size.value
        if choice == RECORD_SIZES[0]:
            cam = self.session.target.camera
            w, h = int(cam.image_width), int(cam.image_height)
            return (w - w % 2, h - h % 2) if w >= 16 and h >= 16 else (1280, 720)
        return parse_size(choice)

    def _progress(self, done: int, total: int) -> None:
        self._status(f"render {done} of {total}…", 100.0 * done / max(total, 1))

    def _status(self, text: str, progress: float) -> None:
        p = self.session.panels
        p.gui_record_status.content = text
        p.gui_record_progress.value = progress


def _shown(path: Path) -> str:
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def zip_folder(folder: Path) -> bytes:
    """The folder's files as a zip (one top-level directory named like the folder)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, Path(folder.name) / f.relative_to(folder))
    return buf.getvalue()
