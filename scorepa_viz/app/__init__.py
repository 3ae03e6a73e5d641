"""The interactive viewer (viser): pick a test shape, sample K assemblies, watch every update.

One session per browser tab. Each connected client gets its own `Session` with its own scene
(`client.scene`) and GUI (`client.gui`): its own shape, knobs, sampling thread and timeline, so two
tabs never fight over one run, and closing a tab cancels its run. The only shared state is
read-only: the test shapes, the models, and the scene's up direction (+y). The cost: each tab
samples on its own, so N tabs sampling at once share the CPU N ways.

Entry point: `run_viewer(category="chair", ...)` (the CLI `scorepa-viz --category chair`).
"""

from .server import Viewer, run_viewer, start_viewer, untrained_model
from .session import Resources, Session

__all__ = ["run_viewer", "start_viewer", "Viewer", "Session", "Resources", "untrained_model"]
