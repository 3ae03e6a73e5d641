"""scorepa-viz: Score-PA (score-based 3D part assembly, BMVC 2023) and an interactive viewer of its sampler.

The public API, what the examples and the notebook use:

    from scorepa_viz import ShapeFile, collate, load_checkpoint, SamplerConfig, assemble_steps
    model = load_checkpoint(default_checkpoint("chair"), category="chair").model
    batch = collate([ShapeFile(test_split("chair"))[12]], shuffle=True)
    for step in assemble_steps(model, batch, SamplerConfig.for_category("chair"), 4): ...

Names resolve on first use (PEP 562), so `import scorepa_viz` stays light: the console script must be
able to take a Ctrl-C before torch and viser have loaded (__main__.py).
"""

from __future__ import annotations

import importlib

# name -> the module that defines it
_API = {
    "ModelConfig": "model", "ScoreNet": "model",                 # the score network
    "SamplerConfig": "samplers", "assemble_steps": "assemble",   # the sampler: knobs, and every step of a run
    "load_checkpoint": "checkpoint",                             # a trained network, validated
    "ShapeFile": "data.h5format", "collate": "data.dataset",     # test shapes, batched
    "pose6_to_pose7": "geometry",                                # the sampler's poses as translation + quaternion
    "assembly_metrics": "metrics", "qds_wqds": "metrics",        # SCD, PA, CA; QDS / WQDS over a set
    "default_checkpoint": "paths", "test_split": "paths",        # the shipped files
    "Source": "configs",                                         # what a command loads: category, checkpoint, data
    "run_viewer": "app.server", "ViewConfig": "app.server",      # the viewer
    "record": "app.capture.headless", "RecordConfig": "app.capture.headless",  # a video or replay, headless
    "serve_replay": "app.capture.replay",
    "show": "notebook",                                          # the viewer or a replay inside Jupyter
}
__all__ = sorted(_API)


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'scorepa_viz' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
