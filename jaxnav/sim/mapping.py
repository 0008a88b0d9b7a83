"""Occupancy-grid mapping from LIDAR scans with known poses (log-odds), written as map_server files:
how a user makes the map of a new scene, as SLAM does on the real robot.

Each beam lowers the log-odds of the cells it crosses and raises that of the cell it ends in; cells no
beam reached stay unknown.
"""

from __future__ import annotations

import math

import numpy as np

from jaxnav.nav.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from jaxnav.sim.lidar import beam_angles, lidar_scan


class OccupancyMapper:
    """Accumulates scans into a log-odds grid of a given size, resolution and origin."""

    def __init__(
        self,
        shape: tuple[int, int],
        resolution: float,
        origin=(0.0, 0.0, 0.0),
        l_occ: float = 0.85,
        l_free: float = -0.4,
        clamp: float = 5.0,
    ):
        self.template = OccupancyGrid(np.zeros(shape, np.int8), resolution, origin)
        self.log_odds = np.zeros(shape)
        self.l_occ, self.l_free, self.clamp = l_occ, l_free, clamp

    def add_scan(self, pose, ranges: np.ndarray, max_range: float) -> None:
        """One scan [n_beams] from pose (beam i at yaw - pi + i 2 pi / n); inf ranges clear up to max_range."""
        x, y, yaw = (float(v) for v in pose)
        angles = beam_angles(yaw, len(ranges))
        hit = np.isfinite(ranges)
        reach = np.where(hit, ranges, max_range)
        step = 0.5 * self.template.resolution
        # Sample every beam up to just short of its end: those cells are free.
        n = int(math.ceil(max_range / step))
        t = np.arange(n) * step
        along = t[None, :] < (reach[:, None] - step)
        px = x + t[None, :] * np.cos(angles)[:, None]
        py = y + t[None, :] * np.sin(angles)[:, None]
        free_cells = self._cells(np.stack([px[along], py[along]], -1))
        ends = np.stack([x + ranges[hit] * np.cos(angles[hit]), y + ranges[hit] * np.sin(angles[hit])], -1)
        # A hit lies on the boundary of the cell it entered: nudge it inward along the beam.
        ends += 1e-3 * np.stack([np.cos(angles[hit]), np.sin(angles[hit])], -1)
        occ_cells = self._cells(ends)
        self._update(free_cells, self.l_free)
        self._update(occ_cells, self.l_occ)

    def _cells(self, xy: np.ndarray) -> np.ndarray:
        rc = self.template.world_to_cell(xy)
        rc = rc[self.template.contains(rc)]
        return np.unique(rc, axis=0) if len(rc) else rc

    def _update(self, cells: np.ndarray, delta: float) -> None:
        if len(cells):
            lo = self.log_odds[cells[:, 0], cells[:, 1]] + delta
            self.log_odds[cells[:, 0], cells[:, 1]] = np.clip(lo, -self.clamp, self.clamp)

    def grid(self, occupied: float = 0.65, free: float = 0.196) -> OccupancyGrid:
        """Trinary grid: probability above `occupied` -> 100, below `free` -> 0, else (or never seen) -1."""
        p = 1.0 / (1.0 + np.exp(-self.log_odds))
        data = np.full(self.log_odds.shape, UNKNOWN, np.int8)
        seen = self.log_odds != 0
        data[seen & (p < free)] = FREE
        data[seen & (p > occupied)] = OCCUPIED
        t = self.template
        return OccupancyGrid(data, t.resolution, t.origin)


def map_from_route(world_grid: OccupancyGrid, poses, n_beams: int = 360, max_range: float = 8.0) -> OccupancyGrid:
    """Map a world by scanning it from each pose of a driven route (a simulated survey)."""

    mapper = OccupancyMapper(world_grid.shape, world_grid.resolution, world_grid.origin)
    for pose in poses:
        mapper.add_scan(pose, lidar_scan(world_grid, pose, n_beams, max_range), max_range)
    return mapper.grid()
