"""A small pybullet tabletop for the NeRF tests and bench (not a test module).

A textured table (box, top at z = 0) with a few coloured boxes and an L-shape; a ring of
training cameras (centre (0.5, 0, 0), radius 0.25 m, height 0.4 m, looking at the centre),
held-out cameras between them, and ground-truth renders from mira_sim_bridge.rendering.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from mira_common.camera import CameraIntrinsics
from mira_common.capture_set import CaptureSet
from mira_common.frames import look_at_rotation, make_transform
from mira_sim_bridge.rendering import (
    render_orthographic_with_segmentation,
    render_perspective,
)

RING_CENTER = np.array([0.5, 0.0, 0.0])
# (half extents m, centre m, rgba): boxes lying on the table; two of them form an L.
OBJECTS = (
    ((0.02, 0.02, 0.02), (0.45, 0.06, 0.02), (0.85, 0.15, 0.1, 1)),
    ((0.04, 0.015, 0.025), (0.56, -0.08, 0.025), (0.1, 0.3, 0.85, 1)),
    ((0.05, 0.012, 0.015), (0.52, 0.16, 0.015), (0.1, 0.7, 0.2, 1)),  # L, long leg
    ((0.012, 0.035, 0.015), (0.482, 0.123, 0.015), (0.1, 0.7, 0.2, 1)),  # L, short leg
    ((0.015, 0.015, 0.04), (0.4, -0.1, 0.04), (0.9, 0.8, 0.15, 1)),
)


def _table_texture(path: Path) -> None:
    # Low-contrast wood-like noise: texture lets the views agree on the table's depth.
    rng = np.random.default_rng(7)
    noise = cv2.resize(rng.uniform(0, 1, (32, 32)), (256, 256), interpolation=cv2.INTER_CUBIC)
    fine = cv2.resize(rng.uniform(0, 1, (128, 128)), (256, 256), interpolation=cv2.INTER_LINEAR)
    v = np.clip(0.6 * noise + 0.4 * fine, 0, 1)
    img = np.stack([150 + 70 * v, 120 + 60 * v, 80 + 50 * v], axis=-1).astype(np.uint8)
    cv2.imwrite(str(path), img[:, :, ::-1])


def build_scene() -> int:
    """Connect a DIRECT client and build the scene; returns the client id."""
    cid = p.connect(p.DIRECT)
    table = p.createMultiBody(
        baseMass=0,
        baseVisualShapeIndex=p.createVisualShape(p.GEOM_BOX, halfExtents=(0.45, 0.65, 0.02), physicsClientId=cid),
        basePosition=(0.5, 0.0, -0.02),
        physicsClientId=cid,
    )
    with tempfile.TemporaryDirectory() as tmp:
        tex_path = Path(tmp) / "table.png"
        _table_texture(tex_path)
        tex = p.loadTexture(str(tex_path), physicsClientId=cid)
    p.changeVisualShape(table, -1, textureUniqueId=tex, rgbaColor=(1, 1, 1, 1), physicsClientId=cid)
    for half, centre, rgba in OBJECTS:
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=cid)
        p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=centre, physicsClientId=cid)
    return cid


def ring_poses(n: int, phase: float = 0.0, radius_m: float = 0.25, height_m: float = 0.4) -> np.ndarray:
    poses = []
    for a in (np.arange(n) + phase) * 2 * np.pi / n:
        eye = RING_CENTER + np.array([radius_m * np.cos(a), radius_m * np.sin(a), height_m])
        poses.append(make_transform(look_at_rotation(eye, RING_CENTER), eye))
    return np.array(poses)


def capture(cid: int, poses: np.ndarray, intrinsics: CameraIntrinsics) -> CaptureSet:
    images, depths = [], []
    for T in poses:
        rgb, depth = render_perspective(cid, T, intrinsics, 0.05, 3.0)
        images.append(rgb)
        depths.append(depth)
    cs = CaptureSet(images=images, T_base_camera=poses, intrinsics=intrinsics)
    cs.depths = np.array(depths)  # ground truth for evaluation only
    return cs


def render_views(cid: int, views) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground-truth (rgb (V,H,W,3) uint8, depth (V,H,W) m, body id (V,H,W)) of orthographic views."""
    out = [
        render_orthographic_with_segmentation(cid, v.T_base_view, v.width, v.height, v.pixel_size_m, v.near_m, v.far_m)
        for v in views
    ]
    return tuple(np.array(x) for x in zip(*out))
