"""Pictures for people: an episode's trajectory drawn on the map."""

from __future__ import annotations

import numpy as np

from jaxnav.nav.grid import OccupancyGrid
from jaxnav.sim.scene import Scene


def trajectory_image(scene: Scene, grid: OccupancyGrid, trajectory: np.ndarray, scale: int = 3) -> np.ndarray:
    """uint8 [H*scale, W*scale, 3]: the episode's occupancy (walls black, objects grey), waypoints (blue),
    the driven path (red, darker early, brighter late), north up."""
    img = np.full((*grid.shape, 3), 255, np.uint8)
    img[grid.occupied] = (150, 150, 150)
    img[scene.grid.occupied] = (0, 0, 0)

    def cells(xy):
        rc = grid.world_to_cell(np.asarray(xy)[..., :2])
        ok = grid.contains(rc)
        return rc[ok]

    for w in scene.waypoints:
        r, c = grid.world_to_cell(w.pose[:2])
        img[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = (40, 90, 230)
    path = cells(trajectory)
    shade = np.linspace(120, 255, max(len(path), 1)).astype(np.uint8)
    img[path[:, 0], path[:, 1]] = np.stack([shade, np.zeros_like(shade), np.zeros_like(shade)], -1)
    return np.kron(np.flipud(img), np.ones((scale, scale, 1), np.uint8))
