"""The console script: quiet about Ctrl-C from the first instant, then the real CLI.

Importing the CLI pulls in torch, viser and trimesh, which takes seconds. A SIGINT or SIGTERM in
that window used to print a KeyboardInterrupt traceback from deep inside an import. Here the two
signals end the process with one line and 130 (or 143) until `cli.entrypoint` installs its own
handling (`signals.interruptible`), which cleans up what the command has started.
"""

from __future__ import annotations

import os
import signal
import sys


def _leave_quietly(signum, frame) -> None:
    sys.stderr.write(f"scorepa-viz: interrupted ({signal.Signals(signum).name})\n")
    sys.stderr.flush()
    os._exit(128 + signum)  # nothing has been written yet: there is nothing to clean up


def leave_quietly_on_signals() -> None:
    """SIGINT and SIGTERM end the process at once with one line and 128 + the signal number."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _leave_quietly)


def entrypoint() -> None:
    leave_quietly_on_signals()
    from .cli import entrypoint as run  # the heavy imports, deliberately after the handlers

    run()
