"""The interactive viewer (viser): pick a test shape, sample K assemblies, watch every update.

One session per browser tab. Each connected client gets its own `Session` with its own scene
(`client.scene`) and GUI (`client.gui`): its own shape, knobs, sampling thread and timeline, so two
tabs never fight over one run, and closing a tab cancels its run. The only shared state is
read-only: the test shapes, the models, and the scene's up direction (+y). The cost: each tab
samples on its own, so N tabs sampling at once share the CPU N ways.

The rooms, each importing only those above it:
    resources.py     shapes and models, loaded once (`load_resources`), and one shape made ready
    trace.py         what a run leaves: every update's poses (`RunTrace`) and its samples' metrics
    runs.py          a sampling run's rows stepped and recorded (no threads, no drawing)
    controls/        the GUI: its folders (layout.py, the Sampler folder generated from SamplerConfig)
                     and what each control does (callbacks.py, a call of the session's API)
    scene/           drawing: node primitives (nodes.py), the rows, references, ground, camera (stage.py)
    teaching/        the ghost, the split update, colours (aids.py), forward noising (forward_noising.py)
    charts.py        the Metrics folder; pacing.py which frame a playback shows when; threads.py slots
    session.py       one tab's state and threads; its public API is `Session.sample(...)` and read-outs
    capture/         videos (plan, captions, encode, video), the Record folder, stills, replays,
                     and `record(...)` / `write_filmstrip(...)` headless through chromium
    server.py        the viewer (a Session and a Recorder per tab); links.py, keys.py per tab
    workarounds.py   glibc's allocator and viser's internals, each workaround with its reason

Entry point: `run_viewer(ViewConfig(Source(category="chair")))` (the CLI `scorepa-viz --category chair`).
"""

from .resources import Resources, load_resources, untrained_model
from .server import Viewer, run_viewer, start_viewer
from .session import Session

__all__ = ["run_viewer", "start_viewer", "Viewer", "Session", "Resources", "load_resources", "untrained_model"]
