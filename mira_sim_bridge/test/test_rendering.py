"""Pixel and depth conventions of rendering.py, checked against the camera and view models."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from mira_common.camera import CameraIntrinsics
from mira_common.frames import invert_transform, look_at_rotation, make_transform
from mira_common.views import orthographic_view
from mira_sim_bridge import rendering
from mira_sim_bridge.rendering import Renderer

MARKERS_BASE = [(0.5, 0.0, 0.05), (0.6, 0.15, 0.05), (0.42, -0.18, 0.1), (0.55, -0.1, 0.0), (0.45, 0.2, 0.02)]
MARKER_RADIUS_M = 0.01


def _scene(client: int) -> list[int]:
    ids = []
    colours = [(1, 0, 0, 1), (0, 1, 0, 1), (0, 0, 1, 1), (1, 1, 0, 1), (1, 0, 1, 1)]
    for position, colour in zip(MARKERS_BASE, colours):
        shape = p.createVisualShape(p.GEOM_SPHERE, radius=MARKER_RADIUS_M, rgbaColor=colour, physicsClientId=client)
        ids.append(p.createMultiBody(0, -1, shape, basePosition=position, physicsClientId=client))
    return ids


def _plane(client: int, z_top: float) -> int:
    half = [1.5, 1.5, 0.01]
    shape = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=(0.7, 0.7, 0.7, 1), physicsClientId=client)
    return p.createMultiBody(0, -1, shape, basePosition=(0.5, 0.0, z_top - 0.01), physicsClientId=client)


@pytest.fixture()
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    assert rows.size > 20, "marker not visible"
    return np.array([cols.mean(), rows.mean()])


@pytest.mark.parametrize(
    "eye, intrinsics",
    [
        ((0.3, 0.05, 0.6), CameraIntrinsics()),
        ((0.5, -0.3, 0.5), CameraIntrinsics(width=320, height=240, fx=260.0, fy=250.0, cx=151.3, cy=127.8)),
    ],
)
def test_perspective_markers_land_on_projected_pixels(client, eye, intrinsics):
    ids = _scene(client)
    eye = np.asarray(eye)
    T_base_camera = make_transform(look_at_rotation(eye, (0.5, 0.0, 0.03)), eye)
    rgb, depth, seg = rendering.render_perspective_with_segmentation(client, T_base_camera, intrinsics, 0.05, 3.0)
    assert rgb.shape == (intrinsics.height, intrinsics.width, 3) and rgb.dtype == np.uint8
    assert depth.shape == (intrinsics.height, intrinsics.width) and depth.dtype == np.float32
    T_camera_base = invert_transform(T_base_camera)
    for body, position in zip(ids, MARKERS_BASE):
        p_camera = T_camera_base[:3, :3] @ np.asarray(position) + T_camera_base[:3, 3]
        expected = intrinsics.project(p_camera)[0]
        assert np.linalg.norm(_centroid(seg == body) - expected) < 0.5
        # The sphere's nearest point is about one radius in front of its centre (z-depth).
        u, v = np.round(expected).astype(int)
        assert abs(depth[v, u] - (p_camera[2] - MARKER_RADIUS_M)) < 2e-3


def test_orthographic_markers_land_on_view_pixels(client):
    ids = _scene(client)
    view = orthographic_view(0.3, -0.2)  # near 0, far 1, 320 x 160 at 3.125 mm
    rgb, depth, seg = rendering.render_orthographic_with_segmentation(
        client, view.T_base_view, view.width, view.height, view.pixel_size_m, view.near_m, view.far_m
    )
    assert rgb.shape == (view.height, view.width, 3) and depth.shape == (view.height, view.width)
    for body, position in zip(ids, MARKERS_BASE):
        u, v, d = view.point_to_pixel(position)
        assert np.linalg.norm(_centroid(seg == body) - (u, v)) < 0.5
        assert abs(depth[round(v), round(u)] - (d - MARKER_RADIUS_M)) < 2e-3


def test_perspective_depth_of_a_plane_is_metric_z_depth(client):
    _plane(client, z_top=0.0)
    intrinsics = CameraIntrinsics(width=160, height=120, fx=120.0, fy=120.0, cx=80.0, cy=60.0)
    height_m = 0.637
    # Straight down: every pixel's z-depth (not its ray length) is the height.
    R_down = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    _, depth = rendering.render_perspective(client, make_transform(R_down, (0.5, 0.0, height_m)), intrinsics, 0.1, 2.0)
    assert np.max(np.abs(depth - height_m)) < 1e-3
    # Tilted: the plane's z-depth follows the pinhole model per pixel.
    eye = np.array([0.2, -0.1, 0.5])
    T = make_transform(look_at_rotation(eye, (0.55, 0.05, 0.0)), eye)
    _, depth = rendering.render_perspective(client, T, intrinsics, 0.1, 2.0)
    u, v = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    rays = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)], -1)
    rays_base = rays @ T[:3, :3].T
    z_depth = -eye[2] / rays_base[..., 2]  # ray scaled so that its optical z is 1
    assert np.max(np.abs(depth - z_depth)) < 1e-3


def test_orthographic_depth_of_a_plane_and_empty_pixels(client):
    _plane(client, z_top=0.02)
    view = orthographic_view(-0.4, 0.25, width=64, height=32, pixel_size_m=0.01)
    _, depth = rendering.render_orthographic(
        client, view.T_base_view, view.width, view.height, view.pixel_size_m, view.near_m, view.far_m
    )
    R, t = view.T_base_view[:3, :3], view.T_base_view[:3, 3]
    u, v = np.meshgrid(np.arange(view.width), np.arange(view.height))
    origins = t + np.stack([(u - view.cx) * view.pixel_size_m, (v - view.cy) * view.pixel_size_m, 0 * u], -1) @ R.T
    expected = (0.02 - origins[..., 2]) / R[2, 2]
    assert np.max(np.abs(depth - expected)) < 1e-3
    # A far bound before the plane cuts it away: nothing seen reads far_m.
    _, depth = rendering.render_orthographic(client, view.T_base_view, 64, 32, 0.01, 0.0, 0.3)
    assert np.allclose(depth, 0.3, atol=1e-5)


def test_orthographic_cx_shift_moves_the_image_by_whole_pixels(client):
    ids = _scene(client)
    _plane(client, z_top=-0.01)
    view = orthographic_view(0.2, 0.1, width=160, height=80, pixel_size_m=0.00625)
    shift_px = 7
    T_shifted = view.T_base_view.copy()
    T_shifted[:3, 3] += shift_px * view.pixel_size_m * view.T_base_view[:3, 0]  # principal point moves by 7 px
    args = (view.width, view.height, view.pixel_size_m, view.near_m, view.far_m)
    _, depth_a, seg_a = rendering.render_orthographic_with_segmentation(client, view.T_base_view, *args)
    _, depth_b, seg_b = rendering.render_orthographic_with_segmentation(client, T_shifted, *args)
    assert np.mean(seg_b[:, :-shift_px] == seg_a[:, shift_px:]) > 0.999
    assert np.max(np.abs(depth_b[:, :-shift_px] - depth_a[:, shift_px:])) < 1e-4
    assert any(np.any(seg_a == body) for body in ids)


def test_perspective_cx_shift_moves_the_image_by_whole_pixels(client):
    _scene(client)
    eye = np.array([0.3, 0.0, 0.5])
    T = make_transform(look_at_rotation(eye, (0.5, 0.0, 0.0)), eye)
    a = CameraIntrinsics(width=200, height=150, fx=150.0, fy=150.0, cx=100.0, cy=75.0)
    b = CameraIntrinsics(width=200, height=150, fx=150.0, fy=150.0, cx=104.0, cy=72.0)
    _, _, seg_a = rendering.render_perspective_with_segmentation(client, T, a, 0.05, 3.0)
    _, _, seg_b = rendering.render_perspective_with_segmentation(client, T, b, 0.05, 3.0)
    assert np.mean(seg_b[:-3, 4:] == seg_a[3:, :-4]) > 0.999


def test_invalid_ranges_raise(client):
    with pytest.raises(ValueError, match="far_m > near_m"):
        rendering.render_perspective(client, np.eye(4), CameraIntrinsics(width=8, height=8), 1.0, 0.5)
    with pytest.raises(ValueError, match="pixel_size_m"):
        rendering.render_orthographic(client, np.eye(4), 8, 8, 0.0, 0.0, 1.0)


def test_egl_renderer_agrees_with_tiny_renderer():
    cid = p.connect(p.DIRECT)
    try:
        if not rendering.load_egl_renderer(cid):
            pytest.skip("EGL plugin not available")
        ids = _scene(cid)
        eye = np.array([0.3, 0.05, 0.6])
        T = make_transform(look_at_rotation(eye, (0.5, 0.0, 0.03)), eye)
        intrinsics = CameraIntrinsics(width=320, height=240, fx=225.0, fy=225.0, cx=160.0, cy=120.0)
        _, _, seg = rendering.render_perspective_with_segmentation(cid, T, intrinsics, 0.05, 3.0, Renderer.EGL)
        T_camera_base = invert_transform(T)
        for body, position in zip(ids, MARKERS_BASE):
            expected = intrinsics.project(T_camera_base[:3, :3] @ np.asarray(position) + T_camera_base[:3, 3])[0]
            assert np.linalg.norm(_centroid(seg == body) - expected) < 0.5
    finally:
        p.disconnect(physicsClientId=cid)


def test_the_board_scene_seen_through_a_distorting_lens_lands_where_the_lens_model_says():
    from mira_common.charuco_board import detect_board
    from mira_sim_bridge.cell import SimCell, SimCellConfig
    from mira_sim_bridge.tasks.charuco_board import BOARD, T_BASE_BOARD

    lens = CameraIntrinsics(640, 480, 452.0, 449.0, 322.5, 238.0, (-0.12, 0.05, 0.001, -0.0005, 0.0))
    corners = np.column_stack([BOARD.corner_points_m(), np.ones(len(BOARD.corner_points_m()))])
    with SimCell(SimCellConfig(intrinsics=lens)) as cell:
        cell.reset_task("charuco-board", 0, "in-distribution")
        # Oblique views with the board off centre, where the lens moves the corners by pixels.
        for eye, target in (([0.35, 0.12, 0.30], [0.55, -0.05, 0.0]), ([0.62, -0.18, 0.28], [0.45, 0.06, 0.0])):
            T = make_transform(look_at_rotation(eye, target), eye)
            rgb, depth = rendering.render_through_lens(cell.client_id, T, lens, 0.02, 3.0, cell.renderer)
            assert rgb.shape == (480, 640, 3) and depth.shape == (480, 640)
            detection = detect_board(rgb, BOARD)
            assert len(detection) >= 16
            in_camera = (invert_transform(T) @ T_BASE_BOARD @ corners.T).T[:, :3][detection.corner_ids]
            errors = np.linalg.norm(lens.project(in_camera) - detection.corners_px, axis=1)
            pinhole_errors = np.linalg.norm(lens.pinhole().project(in_camera) - detection.corners_px, axis=1)
            assert np.mean(errors) < 0.3 and errors.max() < 0.8, errors
            assert pinhole_errors.max() > 3.0  # the lens is really there
