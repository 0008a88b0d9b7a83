"""A first-person camera: one ray per image column through the 2D world, drawn as walls and objects of
their height, scaled by distance, over a floor and a ceiling.

Walls come from the occupancy grid; objects (cones, boxes, the door) are intersected analytically, so
a low object in front of a wall shows the wall above it. Colours come from the materials; the 'real'
office adds wall texture, a per-episode brightness and pixel noise.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxnav.sim.lidar import Raycaster
from jaxnav.sim.scene import SceneObject, Visuals

WALL = np.array([200, 200, 190], np.float64)
FLOOR = np.array([110, 110, 105], np.float64)
CEILING = np.array([235, 235, 230], np.float64)


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    width: int = 224
    height: int = 112
    fov: float = math.radians(90)  # horizontal
    camera_height: float = 0.3  # metres above the floor
    max_range: float = 15.0


def column_angles(yaw: float, cfg: CameraConfig) -> np.ndarray:
    """World angle of each column's ray, left to right: [W]."""
    focal = (cfg.width / 2) / math.tan(cfg.fov / 2)
    offsets = np.arctan((cfg.width / 2 - (np.arange(cfg.width) + 0.5)) / focal)
    return yaw + offsets


def render(
    walls: Raycaster,
    objects: list[SceneObject],
    pose,
    cfg: CameraConfig = CameraConfig(),
    visuals: Visuals = Visuals(),
    wall_height: float = 2.5,
    brightness: float = 1.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """uint8 [H, W, 3] view from pose (x, y, yaw). Objects are those present in this episode."""
    x, y, yaw = (float(v) for v in pose)
    angles = column_angles(yaw, cfg)
    offsets = angles - yaw
    focal = (cfg.width / 2) / math.tan(cfg.fov / 2)
    origin = np.array([x, y])
    wall_dist = walls.cast(np.tile(origin, (cfg.width, 1)), angles, cfg.max_range)

    rows = np.arange(cfg.height)[:, None] + 0.5  # [H, 1]
    horizon = cfg.height / 2
    image = (
        np.where(rows < horizon, 1.0, 0.0)[..., None] * CEILING + np.where(rows >= horizon, 1.0, 0.0)[..., None] * FLOOR
    )
    image = np.broadcast_to(image, (cfg.height, cfg.width, 3)).copy()
    if visuals.textured:  # floor tiles: darker bands that recede with distance
        depth = cfg.camera_height * focal / np.maximum(rows - horizon, 1e-3)
        image *= np.where((rows >= horizon) & (np.floor(depth / 0.5) % 2 == 0), 0.9, 1.0)[..., None]

    def draw(dist, top_z, color, mask_cols, texture=None):
        perp = np.maximum(dist * np.cos(offsets), 1e-3)
        top = horizon - focal * (top_z - cfg.camera_height) / perp
        bottom = horizon + focal * cfg.camera_height / perp
        cover = (rows >= top[None]) & (rows < bottom[None]) & mask_cols[None]
        shade = 1.0 / (1.0 + 0.08 * dist)
        col = color[None, :] * shade[:, None] if color.ndim == 1 else color * shade[:, None]
        if texture is not None:
            col = col * texture[:, None]
        image[cover] = np.broadcast_to(col[None], (cfg.height, cfg.width, 3))[cover]

    seen = np.isfinite(wall_dist)
    texture = None
    if visuals.textured:
        hit = origin[None] + wall_dist[:, None] * np.stack([np.cos(angles), np.sin(angles)], -1)
        along = np.where(seen, hit[:, 0] + hit[:, 1], 0.0)
        texture = 0.85 + 0.15 * (np.floor(along / 0.4) % 2)
    draw(np.where(seen, wall_dist, cfg.max_range), wall_height, WALL, seen, texture)

    hits = [(o, o.ray_hits(origin, angles)) for o in objects]
    for o, d in sorted(hits, key=lambda od: -float(np.min(od[1]))):  # far to near
        visible = np.isfinite(d) & (d < np.where(seen, wall_dist, np.inf))
        if visible.any():
            draw(np.where(visible, d, 1.0), o.height, np.array(o.color, np.float64), visible)
    image *= brightness
    if visuals.camera_noise > 0:
        if rng is None:
            raise ValueError("camera noise needs an rng")
        image += rng.normal(0.0, visuals.camera_noise, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)
