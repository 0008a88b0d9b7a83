"""A 2D LIDAR: sphere tracing on a distance transform, with an exact grid traversal at the end.

Far from obstacles a beam jumps by the distance to the nearest occupied cell (minus a cell's diagonal:
half for where the beam is inside its cell, half for the extent of the occupied one, so it never jumps
into one); close to them it steps cell boundary by cell boundary, so the range it returns is where the
beam enters the first occupied cell. A beam through a cell corner enters both side cells there, so it
cannot slip between two occupied cells that touch only at that corner. Occupied cells reflect; free and
unknown cells do not. The per-beam loop is compiled with numba (`_cast.py_func` is the same code
uncompiled).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import ndimage

from jaxnav.nav.checks import finite_pose
from jaxnav.nav.grid import OccupancyGrid


class Raycaster:
    """Casts many rays on one occupancy grid; build once per grid (it holds the distance transform)."""

    def __init__(self, occupied: np.ndarray, resolution: float, origin=(0.0, 0.0, 0.0)):
        self.occupied = np.asarray(occupied, bool)
        self.resolution = float(resolution)
        self.origin = tuple(float(v) for v in origin)
        free = ~self.occupied
        self.clearance = (
            ndimage.distance_transform_edt(free) * self.resolution if self.occupied.any() else np.full(free.shape, 1e9)
        )
        # From any point of a cell, the nearest occupied cell's boundary is at least the centre distance
        # minus a whole diagonal (half for the point, half for the other cell); kept in cells, the unit
        # the kernel steps in, so no scan rescales the whole grid.
        self.safe_cells = np.maximum(self.clearance / self.resolution - math.sqrt(2), 0.0)

    @classmethod
    def from_grid(cls, grid: OccupancyGrid) -> Raycaster:
        return cls(grid.occupied, grid.resolution, grid.origin)

    def cast(self, origins: np.ndarray, angles: np.ndarray, max_range: float) -> np.ndarray:
        """origins [N, 2] world xy, angles [N] world radians -> ranges [N] (inf: nothing within max_range)."""
        x0, y0, yaw0 = self.origin
        c0, s0 = math.cos(yaw0), math.sin(yaw0)
        # Work in grid units: cell (r, c) covers [c, c+1) x [r, r+1).
        dx, dy = origins[:, 0] - x0, origins[:, 1] - y0
        px = (c0 * dx + s0 * dy) / self.resolution
        py = (-s0 * dx + c0 * dy) / self.resolution
        ux, uy = np.cos(angles - yaw0), np.sin(angles - yaw0)
        hit = _cast(self.occupied, self.safe_cells, px, py, ux, uy, max_range / self.resolution)
        hit = hit * self.resolution
        hit[hit > max_range] = np.inf
        return hit


@numba.njit(cache=True)
def _cast(occupied, safe, px, py, ux, uy, limit):
    """Ranges in cells for rays from (px, py) along (ux, uy), all in grid units; inf when nothing is hit."""
    h, w = occupied.shape
    out = np.full(px.shape[0], np.inf)
    for i in range(px.shape[0]):
        t = 0.0
        while t <= limit:
            x, y = px[i] + t * ux[i], py[i] + t * uy[i]
            col, row = int(math.floor(x)), int(math.floor(y))
            if row < 0 or row >= h or col < 0 or col >= w:
                break
            if occupied[row, col]:
                out[i] = t
                break
            if safe[row, col] > 1.0:
                t += safe[row, col]
                continue
            bx = ((col + 1 - x) / ux[i] if ux[i] > 0 else (col - x) / ux[i]) if abs(ux[i]) > 1e-12 else np.inf
            by = ((row + 1 - y) / uy[i] if uy[i] > 0 else (row - y) / uy[i]) if abs(uy[i]) > 1e-12 else np.inf
            if abs(bx - by) < 2e-7:  # through a corner (within the step's nudge): the side cells count
                c2, r2 = col + (1 if ux[i] > 0 else -1), row + (1 if uy[i] > 0 else -1)
                side = (0 <= c2 < w and occupied[row, c2]) or (0 <= r2 < h and occupied[r2, col])
                if side and t + min(bx, by) <= limit:
                    out[i] = t + min(bx, by)
                    break
            t += min(bx, by) + 1e-7
    return out


def beam_angles(yaw: float, n_beams: int) -> np.ndarray:
    """Beam i points at yaw - pi + i * 2 pi / n_beams."""
    return yaw - math.pi + np.arange(n_beams) * (2 * math.pi / n_beams)


_CASTERS: dict[tuple[int, int], tuple[OccupancyGrid, Raycaster]] = {}


def raycaster_for(grid: OccupancyGrid) -> Raycaster:
    """A Raycaster cached per grid and data array: a grid is taken as fixed once scanned (assign a new
    `data` array, or build a new grid, after editing one)."""
    key = (id(grid), id(grid.data))
    cached = _CASTERS.get(key)
    if cached is None or cached[0] is not grid:
        if len(_CASTERS) > 64:
            _CASTERS.clear()
        cached = _CASTERS[key] = (grid, Raycaster.from_grid(grid))
    return cached[1]


def lidar_scan(
    grid: OccupancyGrid,
    pose,
    n_beams: int = 360,
    max_range: float = 8.0,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Ranges [n_beams] in metres from pose (x, y, yaw); beam i points at yaw - pi + i * 2 pi / n_beams;
    np.inf where nothing is hit within max_range. Gaussian range noise needs an rng."""
    if isinstance(n_beams, bool) or not isinstance(n_beams, int | np.integer) or n_beams <= 0:
        raise ValueError(f"n_beams must be a positive integer, got {n_beams!r}")
    if not (isinstance(max_range, int | float) and math.isfinite(max_range) and max_range > 0):
        raise ValueError(f"max_range must be a positive number of metres, got {max_range!r}")
    x, y, yaw = finite_pose(pose, "lidar_scan pose", (3,))
    angles = beam_angles(yaw, n_beams)
    ranges = raycaster_for(grid).cast(np.tile([x, y], (n_beams, 1)), angles, max_range)
    if noise_std > 0:
        if rng is None:
            raise ValueError("range noise needs an rng (np.random.default_rng(seed))")
        finite = np.isfinite(ranges)
        ranges[finite] = np.clip(ranges[finite] + rng.normal(0.0, noise_std, finite.sum()), 0.0, max_range)
    return ranges
