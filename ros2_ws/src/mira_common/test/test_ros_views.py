"""RenderViews requests built from views: what the NeRF node is asked for."""

from __future__ import annotations

import numpy as np
import pytest

from mira_common.ros_conversions import transform_from_msg
from mira_common.ros_views import render_request
from mira_common.views import orthographic_view, perspective_view, view_grid


def test_orthographic_and_perspective_grids_ask_for_their_projection():
    ortho = render_request("scene-1", view_grid(3))
    assert ortho.projection == "orthographic" and ortho.pixel_size_m == pytest.approx(0.003125)
    assert (ortho.width, ortho.height, ortho.fx) == (320, 160, 0.0)
    grid = view_grid(3, projection="perspective")
    persp = render_request("scene-1", grid)
    assert persp.projection == "perspective"
    assert (persp.fx, persp.fy, persp.cx, persp.cy) == pytest.approx((160.0, 160.0, 160.0, 80.0))
    assert len(persp.view_poses) == 9
    assert np.allclose(transform_from_msg(persp.view_poses[4]), grid[4].T_base_view, atol=1e-9)


def test_views_of_one_request_must_share_projection_and_size():
    with pytest.raises(ValueError, match="projection"):
        render_request("s", [orthographic_view(0.0, 0.0), perspective_view(0.0, 0.0)])
    with pytest.raises(ValueError):
        render_request("s", [orthographic_view(0.0, 0.0), orthographic_view(0.1, 0.0, width=64)])
