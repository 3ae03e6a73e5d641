"""A grid of assembled shapes with coloured parts, rendered with matplotlib (no display needed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..palette import part_colors as palette_colors
from .process import ShapeRecord, assembled_points


def part_colors(geo_part_ids: np.ndarray) -> np.ndarray:
    """(P,) ids -> (P, 3) RGB in [0, 1] (matplotlib's form) of the shared palette."""
    return palette_colors(geo_part_ids).astype(np.float64) / 255.0


def render_grid(records: list[ShapeRecord], out: str | Path, cols: int = 4, size: float = 3.0,
                titles: bool = True) -> Path:
    """Render records (assembled by their ground-truth poses) into a PNG grid; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ..geometry import apply_pose7
    import torch

    rows = math.ceil(len(records) / cols)
    fig = plt.figure(figsize=(cols * size, rows * size))
    for n, rec in enumerate(records):
        ax = fig.add_subplot(rows, cols, n + 1, projection="3d")
        colors = part_colors(rec.geo_part_ids)
        if rec.meshes is not None:
            for (v, f), pose, c in zip(rec.meshes, rec.part_poses, colors):
                w = apply_pose7(torch.from_numpy(pose).double(), torch.from_numpy(v).double()).numpy()
                tris = w[f][..., [0, 2, 1]]  # matplotlib's z is up; ours is y
                ax.add_collection3d(Poly3DCollection(tris, facecolor=c, edgecolor=(0, 0, 0, 0.15), linewidths=0.2))
        else:
            pts = assembled_points(rec.part_pcs, rec.part_poses)
            for p, c in zip(pts, colors):
                ax.scatter(p[:, 0], p[:, 2], p[:, 1], s=0.5, color=c)
        world = assembled_points(rec.part_pcs, rec.part_poses).reshape(-1, 3)
        centre, half = (world.max(0) + world.min(0)) / 2, (world.max(0) - world.min(0)).max() / 2 * 1.05
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[2] - half, centre[2] + half)
        ax.set_zlim(centre[1] - half, centre[1] + half)
        ax.view_init(elev=18, azim=-60)
        ax.set_box_aspect((1, 1, 1))
        ax.set_axis_off()
        if titles:
            ax.set_title(f"{rec.shape_id} ({rec.num_parts} parts)", fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return out
