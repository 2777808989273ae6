"""Pinhole and orthographic renders of a pybullet scene with the project's pixel conventions.

Perspective: pixel (u, v) (column u, row v) sees the ray through the continuous image point
(u, v) of ``K`` (mira_common.camera); depth is metric z-depth along the optical axis.
Orthographic: the ``OrthographicView`` convention of mira_common.views (ray origin
``t + R [(u - cx) s, (v - cy) s, 0]``, direction ``R[:, 2]``, depth along it from the plane
through ``t``).

pybullet's base/world frame is base_link here (the robot base sits at the origin). Every call
takes the client id explicitly; nothing is global. TinyRenderer's rasteriser samples each pixel
half a pixel off the OpenGL convention (shared/SIM_NOTES.md); the offsets below undo that and
are checked by test_rendering.py.
"""

from __future__ import annotations

import enum
import functools
import pkgutil

import cv2
import numpy as np
import pybullet as p

from mira_common.camera import CameraIntrinsics
from mira_common.frames import invert_transform


class Renderer(enum.Enum):
    TINY = "tiny"  # CPU TinyRenderer (always available)
    EGL = "egl"  # the EGL plugin (Mesa llvmpipe on CPU); see load_egl_renderer


# Where each renderer samples pixel (u, v), relative to the OpenGL window convention
# (pixel centre at window coordinate i + 0.5): measured shifts, in pixels, added to (cx, cy).
_PIXEL_OFFSET = {Renderer.TINY: (-0.5, 0.5), Renderer.EGL: (0.0, 0.0)}

# TinyRenderer orthographic renders are taken this far behind the requested view plane.
_TINY_ORTHO_SHIFT_M = 1.0

# The OpenGL camera looks along -z with y up; the optical frame looks along +z with y down.
_GL_FROM_OPTICAL = np.diag([1.0, -1.0, -1.0, 1.0])


def load_egl_renderer(client_id: int) -> bool:
    """Load the EGL plugin into a client; call it before building the scene (objects created
    earlier do not appear). Returns False when the plugin is unavailable. Once loaded, the plugin
    also answers TinyRenderer requests on that client, so render with ``Renderer.EGL`` from then on."""
    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        return False
    plugin_id = p.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=client_id)
    return plugin_id >= 0


def _gl_matrix(M: np.ndarray) -> list[float]:
    """pybullet takes OpenGL's column-major 16-float lists."""
    return [float(x) for x in np.asarray(M, dtype=float).T.reshape(-1)]


def perspective_projection_matrix(
    intrinsics: CameraIntrinsics, near_m: float, far_m: float, renderer: Renderer = Renderer.TINY
) -> np.ndarray:
    """4x4 OpenGL projection whose rasterised pixel (u, v) is the continuous point (u, v) of K."""
    w, h = intrinsics.width, intrinsics.height
    du, dv = _PIXEL_OFFSET[renderer]
    cx, cy = intrinsics.cx + du, intrinsics.cy + dv
    P = np.zeros((4, 4))
    # Window x of pixel centre u is u + 0.5; rows count downwards while window y counts up.
    P[0, 0] = 2.0 * intrinsics.fx / w
    P[0, 2] = 1.0 - (2.0 * cx + 1.0) / w
    P[1, 1] = 2.0 * intrinsics.fy / h
    P[1, 2] = (2.0 * cy + 1.0) / h - 1.0
    P[2, 2] = -(far_m + near_m) / (far_m - near_m)
    P[2, 3] = -2.0 * far_m * near_m / (far_m - near_m)
    P[3, 2] = -1.0
    return P


def orthographic_projection_matrix(
    width: int, height: int, pixel_size_m: float, near_m: float, far_m: float, renderer: Renderer = Renderer.TINY
) -> np.ndarray:
    """4x4 OpenGL orthographic projection for OrthographicView (cx = width / 2, cy = height / 2).

    For TinyRenderer the depth rows take the perspective form: TinyRenderer keeps the eye
    distance per pixel, clips it to and encodes it with the near/far it reads back from those
    rows assuming a perspective matrix (P[2,3] / (P[2,2] -+ 1)). With perspective-form rows it
    clips at exactly near_m/far_m and its depth decodes like a perspective one; x and y (all
    the rasteriser uses them for, with w = 1) are unaffected.
    """
    du, dv = _PIXEL_OFFSET[renderer]
    cx, cy = width / 2.0 + du, height / 2.0 + dv
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 / (pixel_size_m * width)
    P[0, 3] = (2.0 * cx + 1.0) / width - 1.0
    P[1, 1] = 2.0 / (pixel_size_m * height)
    P[1, 3] = 1.0 - (2.0 * cy + 1.0) / height
    if renderer is Renderer.TINY:
        P[2, 2] = -(far_m + near_m) / (far_m - near_m)
        P[2, 3] = -2.0 * far_m * near_m / (far_m - near_m)
    else:
        P[2, 2] = -2.0 / (far_m - near_m)
        P[2, 3] = -(far_m + near_m) / (far_m - near_m)
    P[3, 3] = 1.0
    return P


def _view_matrix(T_base_frame: np.ndarray) -> np.ndarray:
    return _GL_FROM_OPTICAL @ invert_transform(np.asarray(T_base_frame, dtype=float))


def _check_range(near_m: float, far_m: float) -> None:
    if not (np.isfinite(near_m) and np.isfinite(far_m) and far_m > near_m):
        raise ValueError(f"need far_m > near_m, got near_m={near_m} far_m={far_m}")


def _get_image(
    client_id: int, width: int, height: int, view: np.ndarray, projection: np.ndarray, renderer: Renderer
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    flag = p.ER_BULLET_HARDWARE_OPENGL if renderer is Renderer.EGL else p.ER_TINY_RENDERER
    _, _, rgba, zbuf, seg = p.getCameraImage(
        width,
        height,
        viewMatrix=_gl_matrix(view),
        projectionMatrix=_gl_matrix(projection),
        shadow=0,
        renderer=flag,
        physicsClientId=client_id,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
    zbuf = np.asarray(zbuf, dtype=np.float64).reshape(height, width)
    seg = np.asarray(seg, dtype=np.int64).reshape(height, width)
    return rgb, zbuf, seg


def render_perspective_with_segmentation(
    client_id: int,
    T_base_camera: np.ndarray,
    intrinsics: CameraIntrinsics,
    near_m: float,
    far_m: float,
    renderer: Renderer = Renderer.TINY,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb uint8 HxWx3, depth_m float32 HxW, body id per pixel int64 HxW (-1 = nothing))."""
    _check_range(near_m, far_m)
    projection = perspective_projection_matrix(intrinsics, near_m, far_m, renderer)
    rgb, zbuf, seg = _get_image(
        client_id, intrinsics.width, intrinsics.height, _view_matrix(T_base_camera), projection, renderer
    )
    # Window depth -> metric z-depth along the optical axis (not the ray length).
    depth = far_m * near_m / (far_m - (far_m - near_m) * zbuf)
    return rgb, depth.astype(np.float32), _body_ids(seg)


def render_perspective(
    client_id: int,
    T_base_camera: np.ndarray,
    intrinsics: CameraIntrinsics,
    near_m: float,
    far_m: float,
    renderer: Renderer = Renderer.TINY,
) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole render from ``T_base_camera`` (optical frame): (rgb uint8 HxWx3, depth_m float32 HxW).
    Pixels that see nothing have depth ``far_m``."""
    rgb, depth, _ = render_perspective_with_segmentation(client_id, T_base_camera, intrinsics, near_m, far_m, renderer)
    return rgb, depth


@functools.lru_cache(maxsize=4)
def _lens_maps(intrinsics: CameraIntrinsics) -> tuple[CameraIntrinsics, np.ndarray, np.ndarray]:
    """(pinhole canvas intrinsics, map_u, map_v): where each pixel of the distorted image lies in a
    pinhole render of the canvas, which has the same focal lengths and is enlarged to cover them all."""
    u, v = np.meshgrid(np.arange(intrinsics.width, dtype=np.float64), np.arange(intrinsics.height, dtype=np.float64))
    pixels = np.stack([u, v], axis=-1).reshape(-1, 1, 2)
    pinhole = cv2.undistortPoints(pixels, intrinsics.K, np.asarray(intrinsics.distortion), P=intrinsics.K)
    pinhole = pinhole.reshape(intrinsics.height, intrinsics.width, 2)
    left = int(np.ceil(max(0.0, -pinhole[..., 0].min()))) + 2
    top = int(np.ceil(max(0.0, -pinhole[..., 1].min()))) + 2
    right = int(np.ceil(max(0.0, pinhole[..., 0].max() - (intrinsics.width - 1)))) + 2
    bottom = int(np.ceil(max(0.0, pinhole[..., 1].max() - (intrinsics.height - 1)))) + 2
    canvas = CameraIntrinsics(
        intrinsics.width + left + right,
        intrinsics.height + top + bottom,
        intrinsics.fx,
        intrinsics.fy,
        intrinsics.cx + left,
        intrinsics.cy + top,
    )
    return canvas, (pinhole[..., 0] + left).astype(np.float32), (pinhole[..., 1] + top).astype(np.float32)


def render_through_lens(
    client_id: int,
    T_base_camera: np.ndarray,
    intrinsics: CameraIntrinsics,
    near_m: float,
    far_m: float,
    renderer: Renderer = Renderer.TINY,
) -> tuple[np.ndarray, np.ndarray]:
    """``render_perspective`` through ``intrinsics``' lens distortion: a pinhole render of an
    enlarged canvas, resampled (bilinear; depth nearest) where the distortion model puts each pixel."""
    if not intrinsics.is_distorted:
        return render_perspective(client_id, T_base_camera, intrinsics, near_m, far_m, renderer)
    canvas, map_u, map_v = _lens_maps(intrinsics)
    rgb, depth = render_perspective(client_id, T_base_camera, canvas, near_m, far_m, renderer)
    return (
        cv2.remap(rgb, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
        cv2.remap(depth, map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE),
    )


def render_orthographic_with_segmentation(
    client_id: int,
    T_base_view: np.ndarray,
    width: int,
    height: int,
    pixel_size_m: float,
    near_m: float,
    far_m: float,
    renderer: Renderer = Renderer.TINY,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, depth_m, body id per pixel) of an orthographic view."""
    _check_range(near_m, far_m)
    if pixel_size_m <= 0:
        raise ValueError(f"pixel_size_m must be positive, got {pixel_size_m}")
    T_base_view = np.asarray(T_base_view, dtype=float)
    if renderer is Renderer.TINY:
        # Move the view plane back so TinyRenderer's perspective-style depth decoding sees
        # near > 0 (an orthographic image does not change when its plane slides along d).
        shift_m = _TINY_ORTHO_SHIFT_M
        T_render = T_base_view.copy()
        T_render[:3, 3] -= shift_m * T_base_view[:3, 2]
        near_r, far_r = near_m + shift_m, far_m + shift_m
        projection = orthographic_projection_matrix(width, height, pixel_size_m, near_r, far_r, renderer)
        rgb, zbuf, seg = _get_image(client_id, width, height, _view_matrix(T_render), projection, renderer)
        depth = far_r * near_r / (far_r - (far_r - near_r) * zbuf) - shift_m
    else:
        projection = orthographic_projection_matrix(width, height, pixel_size_m, near_m, far_m, renderer)
        rgb, zbuf, seg = _get_image(client_id, width, height, _view_matrix(T_base_view), projection, renderer)
        depth = near_m + (far_m - near_m) * zbuf  # an orthographic window depth is linear
    return rgb, depth.astype(np.float32), _body_ids(seg)


def render_orthographic(
    client_id: int,
    T_base_view: np.ndarray,
    width: int,
    height: int,
    pixel_size_m: float,
    near_m: float,
    far_m: float,
    renderer: Renderer = Renderer.TINY,
) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic render (mira_common.views.OrthographicView convention): (rgb uint8, depth_m float32).
    Depth is along the view direction from the plane through the view origin; empty pixels read ``far_m``."""
    rgb, depth, _ = render_orthographic_with_segmentation(
        client_id, T_base_view, width, height, pixel_size_m, near_m, far_m, renderer
    )
    return rgb, depth


def _body_ids(seg: np.ndarray) -> np.ndarray:
    """pybullet packs (link + 1) << 24 into the mask when link indices are requested; keep the body."""
    ids = seg.copy()
    positive = ids >= 0
    ids[positive] = ids[positive] & ((1 << 24) - 1)
    return ids
