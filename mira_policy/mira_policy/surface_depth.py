"""Which rendered depth an answer's 3D position is measured from, for training and inference alike.

A pick's tip touches the surface at its pixel: the rendered depth there (median of 3x3 pixels).
A place's tip is released above a goal surface that the NeRF renders poorly: block-insertion's slot
is a 33 mm wide, 18 mm deep cavity, and 20 s fits put its floor anywhere from 16 to 98 mm behind
the demonstrated tip (measured over the first demonstrations). The rim around it is large and
renders well, so a place is measured from the nearest surfaces around its pixel (a low percentile
of the depth within ``PLACE_WINDOW_RADIUS_PX``); training records how far behind that the tip was.
"""

from __future__ import annotations

import numpy as np

PICK_WINDOW_RADIUS_PX = 1
PLACE_WINDOW_RADIUS_PX = 12  # 37 mm at 3.125 mm pixels: reaches the slot's walls
PLACE_PERCENTILE = 10.0


def reference_depth_m(depth_m: np.ndarray, u: int, v: int, kind: str) -> float:
    """Reference depth (m, along the view's rays) near pixel (u, v) of one (H, W) view; NaN if none."""
    if kind == "pick":
        radius, reduce = PICK_WINDOW_RADIUS_PX, np.median
    elif kind == "place":
        radius, reduce = PLACE_WINDOW_RADIUS_PX, lambda x: np.percentile(x, PLACE_PERCENTILE)
    else:
        raise ValueError(f"kind must be 'pick' or 'place', got {kind!r}")
    window = depth_m[max(v - radius, 0) : v + radius + 1, max(u - radius, 0) : u + radius + 1]
    finite = window[np.isfinite(window)]
    return float(reduce(finite)) if finite.size else float("nan")
