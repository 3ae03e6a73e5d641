"""The interactive viewer (viser): pick a test shape, sample K assemblies, watch every update.

One session per browser tab. Each connected client gets its own `Session` with its own scene
(`client.scene`) and GUI (`client.gui`): its own shape, knobs, sampling thread and timeline, so two
tabs never fight over one run, and closing a tab cancels its run. The only shared state is
read-only: the test shapes, the models, and the scene's up direction (+y). The cost: each tab
samples on its own, so N tabs sampling at once share the CPU N ways.

The rooms, each importing only those above it:
    resources.py  shapes and models, loaded once (`load_resources`), and one shape made ready
    panels.py     the GUI controls (the Sampler folder generated from SamplerConfig)
    stage.py      scene drawing (on scene.py's node primitives); charts.py the Metrics folder
    runs.py       a sampling run's rows stepped and recorded (no threads, no drawing)
    controls.py   what each control does: a call of the session's API; threads.py its thread slots
    session.py    one tab's state and threads; its public API is `Session.sample(...)` and read-outs
    video.py      framing, captions, encoding; replay.py export and serving; recorder.py the Record folder
    server.py     the viewer (a Session and a Recorder per tab); headless.py `record(...)` via chromium

Entry point: `run_viewer(category="chair", ...)` (the CLI `scorepa-viz --category chair`).
"""

from .resources import Resources, load_resources, untrained_model
from .server import Viewer, run_viewer, start_viewer
from .session import Session

__all__ = ["run_viewer", "start_viewer", "Viewer", "Session", "Resources", "load_resources", "untrained_model"]
