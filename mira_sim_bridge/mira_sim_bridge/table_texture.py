"""A deterministic mat texture for the cell's table, so that its surface has something to match.

A uniform table gives multi-view stereo (and a radiance field) nothing to lock onto: its depth
is unconstrained by the images. A real kitting table has a mat or wood grain; this one gets a
warm-grey mottled mat: smooth noise at several scales (features from ~1 cm to ~10 cm on the
1.3 m table) plus darker and lighter flecks. Colours stay close to neutral and mid-dark, away
from every task colour (objects.COLOURS: saturated parts, white/pink/yellow distractors, the
light wood stands, the blue-grey fixture) and far from pure red/green/blue (the calibration
markers are segmented by channel ratio). The image is generated from a fixed seed, written once
to a cache file (pybullet loads textures from files) and identical in every process.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from mira_common.atomic_file import atomic_write
from mira_sim_bridge.objects import set_contact_friction

TEXTURE_SIZE_PX = 1024  # ~1.3 mm per texel on the 1.3 m x 1.4 m table
TEXTURE_SEED = 2024
# Mean colour (RGB, 0..1) and the spread of the mottling around it; blue is damped a little (warm grey).
BASE_RGB = np.array([0.44, 0.42, 0.38])
CONTRAST = np.array([0.32, 0.31, 0.28])
# (noise grid cells across the texture, weight): blotches of ~8 cm down to grain of ~6 mm.
OCTAVES = ((16, 0.3), (40, 0.3), (100, 0.25), (220, 0.15))
FLECKS = 6000  # small discs, half darker and half lighter
FLECK_RADIUS_PX = (2, 6)  # 3-8 mm across


def table_texture_image(size_px: int = TEXTURE_SIZE_PX, seed: int = TEXTURE_SEED) -> np.ndarray:
    """(size, size, 3) uint8 RGB mat pattern, a pure function of its arguments."""
    rng = np.random.default_rng(seed)
    v = np.zeros((size_px, size_px), np.float64)
    for cells, weight in OCTAVES:
        grid = rng.uniform(-1.0, 1.0, (cells, cells))
        v += weight * cv2.resize(grid, (size_px, size_px), interpolation=cv2.INTER_CUBIC)
    v /= np.abs(v).max()
    flecks = np.zeros_like(v)
    for x, y, r, s in zip(
        rng.integers(0, size_px, FLECKS),
        rng.integers(0, size_px, FLECKS),
        rng.integers(FLECK_RADIUS_PX[0], FLECK_RADIUS_PX[1] + 1, FLECKS),
        rng.choice((-1.0, 1.0), FLECKS),
    ):
        cv2.circle(flecks, (int(x), int(y)), int(r), float(s), thickness=-1)
    v = np.clip(0.75 * v + 0.6 * flecks, -1.0, 1.0)
    rgb = BASE_RGB + 0.5 * CONTRAST * v[..., None]
    return np.round(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)


def table_texture_path(size_px: int = TEXTURE_SIZE_PX, seed: int = TEXTURE_SEED) -> Path:
    """The texture as a PNG in the temp dir, written on first use (atomically: processes may race)."""
    image = table_texture_image(size_px, seed)
    digest = hashlib.sha1(image.tobytes()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"mira_table_texture_{digest}.png"
    if not path.exists():
        encoded, png = cv2.imencode(".png", image[:, :, ::-1])
        if not encoded:
            raise OSError(f"could not encode the table texture for {path}")
        with atomic_write(path) as f:
            f.write(png.tobytes())
    return path


def _box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[list, list, list, list]:
    """(vertices, indices, uvs, normals) of a box, 4 vertices per face (flat normals). The top face
    carries the whole texture; the other faces show a strip of it.
    (A GEOM_BOX visual maps only about a quarter of the texture's width onto its top face.)"""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    faces = (  # corners clockwise seen from outside, normal
        (((x0, y1, z1), (x1, y1, z1), (x1, y0, z1), (x0, y0, z1)), (0, 0, 1)),
        (((x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0)), (0, 0, -1)),
        (((x0, y0, z0), (x0, y0, z1), (x1, y0, z1), (x1, y0, z0)), (0, -1, 0)),
        (((x1, y1, z0), (x1, y1, z1), (x0, y1, z1), (x0, y1, z0)), (0, 1, 0)),
        (((x0, y1, z0), (x0, y1, z1), (x0, y0, z1), (x0, y0, z0)), (-1, 0, 0)),
        (((x1, y0, z0), (x1, y0, z1), (x1, y1, z1), (x1, y1, z0)), (1, 0, 0)),
    )
    top_uv = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
    side_uv = ((0.0, 0.0), (0.0, 0.05), (1.0, 0.05), (1.0, 0.0))
    vertices, indices, uvs, normals = [], [], [], []
    for i, (corners, normal) in enumerate(faces):
        base = len(vertices)
        vertices += [[float(c) for c in corner] for corner in corners]
        uvs += [list(uv) for uv in (top_uv if i == 0 else side_uv)]
        normals += [[float(c) for c in normal]] * 4
        # TinyRenderer culls triangles that are clockwise seen from outside: emit them counter-clockwise.
        indices += [base, base + 2, base + 1, base, base + 3, base + 2]
    return vertices, indices, uvs, normals


def create_table(
    client_id: int,
    lo_m: tuple[float, float, float],
    hi_m: tuple[float, float, float],
    lateral_friction: float = 1.0,
) -> int:
    """A fixed box body from ``lo_m`` to ``hi_m`` (base_link) showing the mat texture. Collision
    and contact parameters are those objects.create_compound gives a fixed box."""
    lo, hi = np.asarray(lo_m, float), np.asarray(hi_m, float)
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    collision = p.createCollisionShapeArray(
        shapeTypes=[p.GEOM_BOX],
        halfExtents=[list(half)],
        collisionFramePositions=[list(centre)],
        collisionFrameOrientations=[[0.0, 0.0, 0.0, 1.0]],
        physicsClientId=client_id,
    )
    vertices, indices, uvs, normals = _box_mesh(lo, hi)
    visual = p.createVisualShape(
        p.GEOM_MESH,
        vertices=vertices,
        indices=indices,
        uvs=uvs,
        normals=normals,
        rgbaColor=[1.0, 1.0, 1.0, 1.0],  # the texture shows as it is
        physicsClientId=client_id,
    )
    body = p.createMultiBody(
        baseMass=0.0, baseCollisionShapeIndex=collision, baseVisualShapeIndex=visual, physicsClientId=client_id
    )
    set_contact_friction(client_id, body, lateral_friction)
    texture = p.loadTexture(str(table_texture_path()), physicsClientId=client_id)
    if texture < 0:
        raise RuntimeError("pybullet could not load the table texture")
    p.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=(1, 1, 1, 1), physicsClientId=client_id)
    return body
