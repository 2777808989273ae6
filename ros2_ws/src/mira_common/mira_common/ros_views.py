"""ROS side of rendered views: a RenderViews request for views (orthographic or perspective) and its answer as arrays.

Shared by the policy node, the demonstration collector and the console (rclpy clients of /mira/render_views).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mira_common.ros_conversions import image_from_msg, pose_to_msg
from mira_common.views import View
from mira_interfaces.srv import RenderViews


def _shared(view: View) -> tuple:
    return (view.projection, view.width, view.height, view.pixel_size_m, view.fx, view.near_m, view.far_m)


def render_request(scene_id: str, views: Sequence[View]) -> RenderViews.Request:
    """One request for views that share projection, size, pixel size (or focal length) and depth range."""
    first = views[0]
    if any(_shared(view) != _shared(first) for view in views):
        raise ValueError("views of one render request must share projection, size, pixel size and depth range")
    request = RenderViews.Request(
        scene_id=scene_id,
        view_poses=[pose_to_msg(view.T_base_view) for view in views],
        projection=first.projection,
        width=first.width,
        height=first.height,
        pixel_size_m=first.pixel_size_m,
        near_m=first.near_m,
        far_m=first.far_m,
    )
    if first.projection == "perspective":
        request.fx = request.fy = float(first.fx)
        request.cx, request.cy = float(first.cx), float(first.cy)
    return request


def render_arrays(response: RenderViews.Response, n_views: int) -> tuple[np.ndarray, np.ndarray]:
    """(V, H, W, 3) uint8 RGB and (V, H, W) float32 depth of a successful response."""
    if len(response.rgb) != n_views or len(response.depth) != n_views:
        raise ValueError(
            f"render answered {len(response.rgb)} RGB and {len(response.depth)} depth images for {n_views}"
        )
    rgb = np.stack([image_from_msg(m) for m in response.rgb]).astype(np.uint8)
    depth = np.stack([image_from_msg(m) for m in response.depth]).astype(np.float32)
    return rgb, depth
