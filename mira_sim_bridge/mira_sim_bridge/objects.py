"""Procedural parts for the tasks: compounds of boxes, tilted stands with lips, pedestals.

A body's frame is its centre of mass for free parts (pybullet reports base poses in the
inertial frame), so every part list given here is already expressed about that point.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from mira_common.atomic_file import atomic_write
from mira_common.frames import make_transform, pos_quat_from_transform, quat_xyzw_from_rotation, transform_from_pos_quat

Colour = tuple[float, float, float, float]

COLOURS: dict[str, Colour] = {
    "red": (0.85, 0.12, 0.1, 1.0),
    "green": (0.15, 0.7, 0.2, 1.0),
    "blue": (0.15, 0.3, 0.85, 1.0),
    "yellow": (0.95, 0.85, 0.15, 1.0),
    "purple": (0.55, 0.2, 0.7, 1.0),
    "orange": (0.95, 0.55, 0.1, 1.0),
    "cyan": (0.1, 0.8, 0.85, 1.0),
    "brown": (0.5, 0.33, 0.18, 1.0),
    "white": (0.92, 0.92, 0.92, 1.0),
    "pink": (0.95, 0.5, 0.7, 1.0),
    "grey": (0.5, 0.5, 0.5, 1.0),
    "wood": (0.72, 0.58, 0.4, 1.0),
    "fixture": (0.35, 0.4, 0.5, 1.0),
}


@dataclass(frozen=True)
class BoxPart:
    """An axis-aligned box of a compound, in the body frame."""

    half_extents_m: tuple[float, float, float]
    center_m: tuple[float, float, float]

    @staticmethod
    def from_bounds(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> BoxPart:
        lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
        return BoxPart(tuple((hi_a - lo_a) / 2.0), tuple((hi_a + lo_a) / 2.0))

    def corners(self) -> np.ndarray:
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return np.asarray(self.center_m) + signs * np.asarray(self.half_extents_m)


def parts_centroid(parts: list[BoxPart]) -> np.ndarray:
    """Volume-weighted centre of a compound (uniform density)."""
    volumes = np.array([np.prod(part.half_extents_m) for part in parts])
    centers = np.array([part.center_m for part in parts])
    return (volumes[:, None] * centers).sum(0) / volumes.sum()


def shift_parts(parts: list[BoxPart], offset_m: np.ndarray) -> list[BoxPart]:
    return [BoxPart(part.half_extents_m, tuple(np.asarray(part.center_m) + offset_m)) for part in parts]


def create_compound(
    client_id: int,
    parts: list[BoxPart],
    T_base_body: np.ndarray,
    rgba: Colour,
    mass_kg: float = 0.0,
    lateral_friction: float = 1.0,
    collide: bool = True,
) -> int:
    """A body made of boxes; ``mass_kg = 0`` makes it fixed. Free bodies get frictionAnchor so
    they do not creep on slopes (shared/SIM_NOTES.md)."""
    n = len(parts)
    half = [list(part.half_extents_m) for part in parts]
    centers = [list(part.center_m) for part in parts]
    identity = [[0.0, 0.0, 0.0, 1.0]] * n
    visual = p.createVisualShapeArray(
        shapeTypes=[p.GEOM_BOX] * n,
        halfExtents=half,
        visualFramePositions=centers,
        visualFrameOrientations=identity,
        rgbaColors=[list(rgba)] * n,
        physicsClientId=client_id,
    )
    collision = -1
    if collide:
        collision = p.createCollisionShapeArray(
            shapeTypes=[p.GEOM_BOX] * n,
            halfExtents=half,
            collisionFramePositions=centers,
            collisionFrameOrientations=identity,
            physicsClientId=client_id,
        )
    position, quat = pos_quat_from_transform(T_base_body)
    body = p.createMultiBody(
        baseMass=mass_kg,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=list(position),
        baseOrientation=list(quat),
        physicsClientId=client_id,
    )
    if collide:
        set_contact_friction(client_id, body, lateral_friction)
    return body


def set_contact_friction(client_id: int, body: int, lateral_friction: float) -> None:
    """The contact settings every part and fixture uses; frictionAnchor stops slow creep on slopes."""
    p.changeDynamics(
        body,
        -1,
        lateralFriction=lateral_friction,
        spinningFriction=0.001,
        rollingFriction=0.0001,
        frictionAnchor=1,
        physicsClientId=client_id,
    )


def body_pose(client_id: int, body: int) -> np.ndarray:
    position, quat = p.getBasePositionAndOrientation(body, physicsClientId=client_id)
    return transform_from_pos_quat(position, quat)


def lowest_point_z(parts: list[BoxPart], R_base_body: np.ndarray) -> float:
    """Lowest z of the parts rotated by ``R_base_body`` about the body origin."""
    corners = np.vstack([part.corners() for part in parts])
    return float((corners @ R_base_body.T)[:, 2].min())


def create_pedestal(client_id: int, top_xyz_m: np.ndarray, rgba: Colour = COLOURS["grey"]) -> int | None:
    """A visual-only post from the table (z = 0) up to ``top_xyz_m`` under a raised fixed part."""
    height = float(top_xyz_m[2])
    if height < 0.004:
        return None
    part = BoxPart((0.012, 0.012, height / 2.0), (0.0, 0.0, 0.0))
    T = make_transform(np.eye(3), (top_xyz_m[0], top_xyz_m[1], height / 2.0))
    return create_compound(client_id, [part], T, rgba, collide=False)


def raised_pose(
    parts: list[BoxPart], R_base_body: np.ndarray, xy_m: np.ndarray, clearance_m: float = 0.008
) -> np.ndarray:
    """Pose with rotation ``R_base_body`` at ``xy_m`` raised until the parts clear the table."""
    z = max(0.0, -lowest_point_z(parts, R_base_body)) + clearance_m
    return make_transform(R_base_body, (xy_m[0], xy_m[1], z))


def create_raised_fixed_part(
    client_id: int, parts: list[BoxPart], R_base_body: np.ndarray, xy_m: np.ndarray, rgba: Colour
) -> tuple[int, np.ndarray, list[int]]:
    """A fixed compound above the table at ``xy_m`` with a post under it.
    Returns (body, T_base_body, every body created)."""
    T = raised_pose(parts, R_base_body, xy_m)
    body = create_compound(client_id, parts, T, rgba)
    created = [body]
    # The post stops below the part's lowest point so it never shows through a tilted top.
    top = np.array([xy_m[0], xy_m[1], T[2, 3] + lowest_point_z(parts, R_base_body) + 0.002])
    post = create_pedestal(client_id, top)
    if post is not None:
        created.append(post)
    return body, T, created


def stand_parts(
    footprint_half_m: tuple[float, float], R_base_stand: np.ndarray, lip_height_m: float = 0.012
) -> tuple[list[BoxPart], np.ndarray]:
    """A plate whose top is the stand frame's z = 0, with lips on its downhill edges only (so a
    part lifted straight up in base z moves away from them). Returns (parts, downhill signs (sx, sy))."""
    ax, ay = footprint_half_m
    thickness, lip_t = 0.008, 0.006
    gravity_stand = R_base_stand.T @ np.array([0.0, 0.0, -1.0])
    signs = np.where(gravity_stand[:2] >= 0.0, 1.0, -1.0)
    parts = [BoxPart.from_bounds((-ax, -ay, -thickness), (ax, ay, 0.0))]
    sx, sy = signs
    x0, x1 = sorted((sx * ax, sx * (ax + lip_t)))
    parts.append(BoxPart.from_bounds((x0, -ay - lip_t, -thickness), (x1, ay + lip_t, lip_height_m)))
    y0, y1 = sorted((sy * ay, sy * (ay + lip_t)))
    parts.append(BoxPart.from_bounds((-ax, y0, -thickness), (ax, y1, lip_height_m)))
    return parts, signs


def quat_of(R: np.ndarray) -> list[float]:
    return [float(v) for v in quat_xyzw_from_rotation(R)]


def texture_file(image_rgb: np.ndarray, prefix: str) -> Path:
    """The image as a PNG in the temp dir, named by its content and written on first use
    (atomically: processes may race), since pybullet loads textures only from files."""
    digest = hashlib.sha1(image_rgb.tobytes()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"{prefix}_{digest}.png"
    if not path.exists():
        bgr = image_rgb[:, :, ::-1] if image_rgb.ndim == 3 else image_rgb
        encoded, png = cv2.imencode(".png", bgr)
        if not encoded:
            raise OSError(f"could not encode the texture for {path}")
        with atomic_write(path) as f:
            f.write(png.tobytes())
    return path


def textured_box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[list, list, list, list]:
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


def create_textured_box(
    client_id: int,
    lo_m: tuple[float, float, float],
    hi_m: tuple[float, float, float],
    texture_rgb: np.ndarray,
    texture_name: str,
    lateral_friction: float = 1.0,
) -> int:
    """A fixed box body from ``lo_m`` to ``hi_m`` (base_link) whose top face shows ``texture_rgb``
    whole, seen from above as an image is seen: its first row along the +y edge, its first column
    along the -x edge. Collision and contact parameters are those create_compound gives a fixed box."""
    lo, hi = np.asarray(lo_m, float), np.asarray(hi_m, float)
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    collision = p.createCollisionShapeArray(
        shapeTypes=[p.GEOM_BOX],
        halfExtents=[list(half)],
        collisionFramePositions=[list(centre)],
        collisionFrameOrientations=[[0.0, 0.0, 0.0, 1.0]],
        physicsClientId=client_id,
    )
    vertices, indices, uvs, normals = textured_box_mesh(lo, hi)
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
    # pybullet maps texture rows bottom-up: store the image upside down.
    texture_path = texture_file(np.ascontiguousarray(texture_rgb[::-1]), texture_name)
    texture = p.loadTexture(str(texture_path), physicsClientId=client_id)
    if texture < 0:
        raise RuntimeError(f"pybullet could not load the texture {texture_path}")
    p.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=(1, 1, 1, 1), physicsClientId=client_id)
    return body
