"""Demonstration labels against the simulator's truth: in the ground-truth render of the view aligned
with each oracle tip pose, the label pixel shows the surface at the tip's depth."""

from __future__ import annotations

import numpy as np
import pytest

from mira_policy.labels import demonstration_labels
from mira_sim_bridge.cell import SimCell


@pytest.mark.parametrize("seed,distribution", [(0, "in-distribution"), (2, "out-of-distribution")])
def test_label_pixels_land_on_the_oracle_tips_in_ground_truth_renders(seed, distribution):
    with SimCell() as cell:
        cell.reset_task("block-insertion", seed, distribution)
        oracle = cell.oracle()
        labels = demonstration_labels(oracle.T_base_tip_pick, oracle.T_base_tip_place)
        assert labels.in_view()
        renders = []
        for view in (labels.pick_view, labels.place_view):
            renders.append(
                cell.render_orthographic(view.T_base_view, view.width, view.height, view.pixel_size_m, 0.0, 1.0)
            )
    for (rgb, depth), label, what in ((renders[0], labels.pick, "pick"), (renders[1], labels.place, "place")):
        u, v = label.pixel()
        # The pick tip touches the block's top face; the place tip is where that face will be once
        # inserted, so the slot's surface there is at or just beyond it (within the slot's depth).
        window = depth[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2]
        error_mm = (np.nanmedian(window) - label.depth_m) * 1e3
        if what == "pick":
            assert abs(error_mm) < 3.0, f"{what}: surface {error_mm:.1f} mm from the tip"
        else:
            assert -3.0 < error_mm < 60.0, f"{what}: surface {error_mm:.1f} mm from the tip"
    # The agent's pick is the oracle's, turned about the tip axis only.
    assert np.allclose(labels.T_base_tip_pick[:3, 2:], oracle.T_base_tip_pick[:3, 2:])
