"""Names and limits the whole project shares, each written once (no imports: every layer may use it).

Checkpoint file names live in paths.default_checkpoint; part colours in palette.py.
"""

from __future__ import annotations

from typing import Literal

CATEGORIES: tuple[str, ...] = ("chair", "table", "lamp")
Category = Literal["chair", "table", "lamp"]  # CATEGORIES as a type, for tyro and type checkers

MAX_PARTS = 20  # parts per shape at most (the paper's PartNet filter), so also the instance one-hot's size
INSTANCE_DIM = MAX_PARTS  # one-hot index of a part among its equivalent copies
MAX_SAMPLES = 10  # K, side-by-side samples in the viewer and in videos

# The CPU recipe: a narrower PointNet on 128 points per part (the paper's sizes are ModelConfig()'s).
# Used for training on CPU and for the UNTRAINED network the viewer falls back to.
CPU_NET = {"feat_len": 128, "pointnet_channels": (64, 128, 256), "encoder_points": 128}
