"""The `scorepa-viz` console script, and `python -m scorepa_viz ...`: quiet about Ctrl-C from the first instant.

Importing the CLI pulls in torch, viser and trimesh, which takes seconds. A SIGINT or SIGTERM in
that window used to print a KeyboardInterrupt traceback from deep inside an import. Here the two
signals end the process with one line and 130 (or 143) until `cli.entrypoint` installs its own
handling (`signals.interruptible`), which cleans up what the command has started.
"""

from scorepa_viz.signals import leave_quietly_on_signals


def entrypoint() -> None:
    leave_quietly_on_signals()
    from scorepa_viz.cli import entrypoint as run  # the heavy imports, deliberately after the handlers

    run()


if __name__ == "__main__":
    entrypoint()
