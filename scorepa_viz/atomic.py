"""Outputs that are never half-written: check the destination first, write beside it, verify, rename.

    check_output_path(out)                       # before any work: the folder is there, writable, has room
    with atomic_path(out, verify=count_frames) as tmp:
        write_everything_to(tmp)                 # any exception or signal here: tmp goes, `out` untouched
    # here `out` is the verified new file, put in place by one os.replace

The temporary file is hidden beside its target (`.<stem>.tmp-XXXXXXXX<suffix>`: same folder, so the
rename is atomic and never crosses file systems; the target's suffix kept, because some writers, such
as a video encoder, choose the format by it). It exists, empty, when the body starts; writers overwrite
it. `atomic_paths` does the same for several files that belong together (a checkpoint's weights and
its JSON): each is verified before any is renamed.

Failures to write (a full disk, a read-only file system) become `OutputError`, one line naming the
target. `scorepa_viz.signals` turns SIGINT / SIGTERM into an exception, so the same clean-up runs.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

MIN_FREE_BYTES = 4 << 20  # 4 MiB: refuse a disk fuller than this before starting; a guess above any small output

# errnos that mean "this destination can't take the file", reported as one line, not a traceback
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG, errno.EIO}

_live: set[Path] = set()  # temporary files of writes in progress, for signals.py's last-resort clean-up


class OutputError(ValueError):
    """An output that can't be written where asked; the one-line message names the path and why."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()  # read once: mkstemp makes 0600 files, and an output should get the usual mode


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_path(path: str | os.PathLike, min_free: int = MIN_FREE_BYTES) -> Path:
    """Check that `path` can be written, before any work starts; returns it as a Path.

    Its folder must exist, or be creatable inside an existing writable folder (it is made when the
    file is written); it must be writable and have at least `min_free` bytes free; `path` itself must
    not be a folder. Raises OutputError (one line) otherwise.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give the file to write")
    parent = path.parent
    anchor = _nearest_existing(parent)
    if not anchor.is_dir():
        raise OutputError(f"{path}: can't make its folder, {anchor} is a file")
    if not os.access(anchor, os.W_OK | os.X_OK):
        what = "its folder" if anchor == parent else f"{anchor}, where its folder would be made,"
        raise OutputError(f"{path}: {what} is not writable")
    try:
        usage = shutil.disk_usage(anchor)
    except OSError as e:
        raise OutputError(f"{path}: can't check the free space of {anchor} ({e.strerror})") from None
    free = usage.free
    if usage.total == 0:  # /proc, /sys: file systems that hold no files of ours ("0 bytes free" said nothing)
        raise OutputError(f"{path}: {anchor} is on a virtual file system, where no file can be written")
    probe_error = _write_probe(anchor)
    if probe_error:
        raise OutputError(f"{path}: {anchor} is not writable ({probe_error})")
    if free < min_free:
        raise OutputError(f"{path}: only {_size(free)} free on its disk, at least {_size(min_free)} needed")
    return path


def _write_probe(folder: Path) -> str:
    """Try to make and remove an empty file in `folder`: "" when that works, else why not (root passes
    os.access on folders it still can't write, e.g. on a read-only mount or a full inode table)."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".scorepa-probe-")
    except OSError as e:
        return e.strerror or type(e).__name__
    os.close(fd)
    try:
        os.unlink(name)
    except OSError:
        pass
    return ""


def _size(n: int) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} bytes"  # unreachable


def temp_path_for(path: Path) -> Path:
    """A new, empty, hidden file beside `path` (its folder made if needed)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.tmp-", suffix=path.suffix)
    except OSError as e:
        raise OutputError(f"{path}: can't write there ({e.strerror or e})") from None
    os.close(fd)
    tmp = Path(name)
    os.chmod(tmp, 0o666 & ~_UMASK)
    return tmp


def _fsync(path: Path, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    except OSError:
        if not directory:  # some file systems can't fsync a folder; the rename is still atomic
            raise
    finally:
        os.close(fd)


def _write_failure(target: Path, tmp: Path, e: BaseException) -> OutputError | None:
    """The one-line error for a failed write, or None when the failure is not about the destination.

    Writers report a full disk in their own words (torch.save: "unexpected pos 576 vs 534"), so a
    failure on a disk that has less than MIN_FREE_BYTES left counts as a full disk too.
    """
    if isinstance(e, OSError) and e.errno in _WRITE_ERRNOS:
        return OutputError(f"{target}: can't write it ({os.strerror(e.errno)})")
    if isinstance(e, OSError | RuntimeError) or type(e).__name__ == "SafetensorError":
        if "No space left" in str(e):
            return OutputError(f"{target}: can't write it (No space left on device)")
        try:
            free = shutil.disk_usage(tmp.parent).free
        except OSError:
            return None
        if free < MIN_FREE_BYTES:
            return OutputError(f"{target}: can't write it (the disk is full: {_size(free)} left)")
    return None


@contextmanager
def atomic_paths(*targets: str | os.PathLike,
                 verify: Callable[..., None] | None = None) -> Iterator[tuple[Path, ...]]:
    """Yield one temporary path per target; on a clean exit verify, fsync and rename them all.

    verify(*temporary_paths), when given, runs after the body; it raises (ValueError, say) to refuse
    the result, e.g. a video re-opened and its frames counted. Any exception, KeyboardInterrupt or
    signal (see scorepa_viz.signals) removes every temporary file and leaves every target as it was.
    A write failure from a full or read-only disk is re-raised as OutputError.
    """
    paths = [Path(t) for t in targets]
    temps: list[Path] = []
    try:
        for p in paths:
            temps.append(temp_path_for(p))
            _live.add(temps[-1])
        try:
            yield tuple(temps)
            if verify is not None:
                verify(*temps)
            for t in temps:
                _fsync(t)
        except Exception as e:
            for p, t in zip(paths, temps):
                err = _write_failure(p, t, e)
                if err is not None:
                    raise err from None
            raise
        for p, t in zip(paths, temps):
            os.replace(t, p)
        for folder in {p.parent for p in paths}:
            _fsync(folder, directory=True)
    finally:
        for t in temps:
            t.unlink(missing_ok=True)
            _live.discard(t)


@contextmanager
def atomic_path(target: str | os.PathLike, verify: Callable[[Path], None] | None = None) -> Iterator[Path]:
    """`atomic_paths` for one file: yields its temporary path."""
    with atomic_paths(target, verify=verify) as (tmp,):
        yield tmp


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically (JSON, logs). Returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def remove_live_temporaries() -> None:
    """Delete the temporary files of writes still in progress (a last resort when a process must exit now)."""
    for t in list(_live):
        try:
            t.unlink(missing_ok=True)
        except OSError:
            pass
        _live.discard(t)
