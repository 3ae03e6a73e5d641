"""SIGINT and SIGTERM handled alike by every long command: clean up, exit 130 or 143, no traceback.

    with interruptible():       # cli.main wraps every command in this
        run(argv)
    ...
    except KeyboardInterrupt as e:
        return exit_status(e)   # 130 for SIGINT (and a plain Ctrl-C), 143 for SIGTERM

Inside, either signal raises `Interrupted` (a KeyboardInterrupt) in the main thread, so every
`finally` and context manager runs on the way out: `atomic.atomic_paths` deletes its temporary files
and leaves the targets as they were, a worker pool is terminated. A second signal while that
clean-up runs deletes what is left of the temporary files and exits at once. A forked child (a
multiprocessing worker) takes the default action instead, so it dies quietly rather than printing
its own traceback; its parent does the reporting.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from .atomic import remove_live_temporaries

HANDLED = (signal.SIGINT, signal.SIGTERM)
_own_exit_handlers: list[tuple] = []


def on_exit(fn, *args, **kw) -> None:
    """Run `fn(*args, **kw)` when the process ends, normally or interrupted (`run_own_exit_handlers`).

    For the project's own clean-ups (a temporary folder, say). The interrupted exit runs only these,
    not every library's atexit handler: see `cli.entrypoint`.
    """
    _own_exit_handlers.append((fn, args, kw))
    atexit.register(fn, *args, **kw)


def run_own_exit_handlers() -> None:
    """Run what `on_exit` registered, newest first, once each; errors in one do not stop the rest."""
    while _own_exit_handlers:
        fn, args, kw = _own_exit_handlers.pop()
        atexit.unregister(fn)
        try:
            fn(*args, **kw)
        except Exception:
            pass


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by SIGINT or SIGTERM; `exit_status` is 128 + the signal number."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_status = 128 + signum


def flush_stdout_or_drop() -> bool:
    """Flush stdout; when its reader has left (`scorepa-viz --help | head`), point it at /dev/null so
    that no later flush fails again, and return False."""
    try:
        sys.stdout.flush()
        return True
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return False


def exit_status(e: BaseException) -> int:
    """The shell's status for a process ended by `e`: 128 + signal (130 for a bare KeyboardInterrupt)."""
    return getattr(e, "exit_status", 128 + signal.SIGINT)


def describe(e: BaseException) -> str:
    """One line for stderr: "interrupted (SIGTERM)"."""
    name = signal.Signals(e.signum).name if isinstance(e, Interrupted) else "SIGINT"
    return f"interrupted ({name})"


@contextmanager
def interruptible() -> Iterator[None]:
    """Turn SIGINT and SIGTERM into `Interrupted` while the block runs (main thread only; a no-op elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    owner = os.getpid()
    seen: list[int] = []

    def handler(signum, frame):
        if os.getpid() != owner:  # a forked worker: die by the signal, quietly
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        if _in_finaliser(frame) or _in_h5py(frame):  # raised there, Interrupted would be lost: send it again shortly
            threading.Timer(0.01, os.kill, (owner, signum)).start()
            return
        if seen:  # the second signal: clean-up is taking too long, or hangs
            remove_live_temporaries()
            os._exit(128 + seen[0])
        seen.append(signum)
        _start_exit_watchdog(signum)
        raise Interrupted(signum)

    previous = {s: signal.signal(s, handler) for s in HANDLED}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


_FINALISER_FILES = ("weakref.py", "_weakrefset.py")  # where the standard library's weakref callbacks live


def _in_finaliser(frame) -> bool:
    """Whether `frame` runs inside a `__del__` or a weakref callback, where Python prints an exception
    ("Exception ignored in ...") and carries on instead of raising it: a signal landing in one, as
    a SIGTERM did once while a cache dropped an entry, would be lost."""
    return _on_stack(frame, lambda code: code.co_name == "__del__"
                     or os.path.basename(code.co_filename) in _FINALISER_FILES)


def _in_h5py(frame) -> bool:
    """Whether `frame` runs inside h5py, whose compiled type conversions report an exception raised
    under them as their own TypeError ("Operation not defined for data type class"): a SIGTERM that
    landed in a file's attribute write ended `data generate` with status 1 and a traceback, not 143."""
    return _on_stack(frame, lambda code: f"{os.sep}h5py{os.sep}" in code.co_filename)


def _on_stack(frame, test) -> bool:
    """Whether `test(code)` holds for the code of `frame` or of any frame that called it."""
    while frame is not None:
        if test(frame.f_code):
            return True
        frame = frame.f_back
    return False


def exit_grace_s() -> float:
    """Seconds an interrupted command may spend cleaning up (SCOREPA_EXIT_GRACE_S, default 20)."""
    try:
        return float(os.environ.get("SCOREPA_EXIT_GRACE_S", "20"))
    except ValueError:
        return 20.0


def _start_exit_watchdog(signum: int) -> None:
    """Leave anyway if the clean-up after `signum` has not ended within `exit_grace_s`.

    A Ctrl-C must end the command. The clean-up after one normally takes well under a second; one
    viewer, interrupted the instant it printed its address, once hung for minutes in a loaded test
    run (issue 23, cause not found). The watchdog removes the temporary files, says so in one line
    and exits with 128 + the signal. With SCOREPA_HANG_DUMP=1 it first writes every thread's stack
    to stderr, to show where the clean-up hung.
    """
    import faulthandler
    import sys
    import time

    def leave() -> None:
        time.sleep(exit_grace_s())
        remove_live_temporaries()
        if os.environ.get("SCOREPA_HANG_DUMP"):
            faulthandler.dump_traceback(all_threads=True)
        sys.stderr.write(f"scorepa-viz: interrupted ({signal.Signals(signum).name}); its clean-up did not end "
                         f"within {exit_grace_s():g} s and was cut short\n")
        sys.stderr.flush()
        os._exit(128 + signum)

    threading.Thread(target=leave, daemon=True, name="scorepa-exit-watchdog").start()


def _leave_quietly(signum, frame) -> None:
    import sys

    sys.stderr.write(f"scorepa-viz: interrupted ({signal.Signals(signum).name})\n")
    sys.stderr.flush()
    os._exit(128 + signum)  # nothing is left to clean up: before a command starts, or after it has


def leave_quietly_on_signals() -> None:
    """SIGINT and SIGTERM end the process at once with one line and 128 + the signal number.

    For the moments outside `interruptible`: while the console script imports the CLI (torch, viser
    and trimesh take seconds), and after a command has finished or cleaned up.
    """
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _leave_quietly)
