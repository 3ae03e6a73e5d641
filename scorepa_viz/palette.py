"""Part colours: one palette for the viewer, the dataset previews and the videos."""

from __future__ import annotations

import colorsys

import numpy as np


def part_colors(geo_part_ids: np.ndarray) -> np.ndarray:
    """(P,) geometric-equivalence ids -> (P, 3) uint8 RGB: one hue per group, shades within a group."""
    geo_part_ids = np.asarray(geo_part_ids)
    groups = list(dict.fromkeys(geo_part_ids.tolist()))  # in order of first appearance
    out = np.zeros((len(geo_part_ids), 3), dtype=np.uint8)
    for g_index, gid in enumerate(groups):
        members = np.nonzero(geo_part_ids == gid)[0]
        # Golden-ratio hue steps keep neighbouring groups far apart on the wheel.
        hue = (0.02 + g_index * 0.6180339887) % 1.0
        for m, p in enumerate(members):
            frac = 0.5 if len(members) == 1 else m / (len(members) - 1)
            light = 0.38 + 0.27 * frac  # equivalent copies: same hue, lighter one by one
            r, g, b = colorsys.hls_to_rgb(hue, light, 0.70)
            out[p] = (round(r * 255), round(g * 255), round(b * 255))
    return out
