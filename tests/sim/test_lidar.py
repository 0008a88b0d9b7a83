import math

import numpy as np
import pytest

from jaxnav.nav import OccupancyGrid
from jaxnav.nav.maps import office_map
from jaxnav.sim import lidar_scan
from jaxnav.sim.lidar import _cast, beam_angles


def brute_force(grid, pose, n_beams, max_range):
    """A fine ray march: 1/20 of a cell per step, first occupied cell wins."""
    out = np.full(n_beams, np.inf)
    for i, a in enumerate(beam_angles(pose[2], n_beams)):
        s = np.arange(0.0, max_range, grid.resolution / 20)
        cells = grid.world_to_cell(np.stack([pose[0] + s * math.cos(a), pose[1] + s * math.sin(a)], -1))
        inside = grid.contains(cells)
        stop = np.flatnonzero(~inside)
        end = stop[0] if len(stop) else len(s)
        occ = np.flatnonzero(grid.occupied[cells[:end, 0], cells[:end, 1]])
        if len(occ):
            out[i] = s[occ[0]]
    return out


@pytest.mark.parametrize("seed", range(4))
def test_ranges_agree_with_a_fine_ray_march(seed):
    grid = office_map(seed)
    rng = np.random.default_rng(seed)
    free = np.argwhere(grid.data == 0)
    total = agree = 0
    for cell in free[rng.choice(len(free), 5, replace=False)]:
        pose = (*grid.cell_to_world(cell), rng.uniform(-math.pi, math.pi))
        ours, ref = lidar_scan(grid, pose, 360, 6.0), brute_force(grid, pose, 360, 6.0)
        both = np.isfinite(ours) & np.isfinite(ref)
        close = np.abs(np.where(both, ours, 0.0) - np.where(both, ref, 0.0)) <= grid.resolution
        agree += int(np.sum(both & close) + np.sum(~np.isfinite(ours) & ~np.isfinite(ref)))
        total += 360
    assert agree / total >= 0.99


def test_beam_geometry_unknown_cells_and_limits():
    data = np.zeros((40, 40), np.int8)
    data[:, 30] = 100  # a wall 1.0 m east of x = 0.5
    data[:, 5] = -1  # unknown cells do not reflect
    grid = OccupancyGrid(data, 0.05)
    ranges = lidar_scan(grid, (0.5, 1.0, 0.0), n_beams=4, max_range=5.0)
    # beams at yaw - pi, yaw - pi/2, yaw, yaw + pi/2: west, south, east, north
    assert ranges[2] == pytest.approx(1.0, abs=1e-6)
    assert np.isinf(ranges[0]) and np.isinf(ranges[1]) and np.isinf(ranges[3])
    assert np.isinf(lidar_scan(grid, (0.5, 1.0, 0.0), 4, max_range=0.9)[2])
    noisy = lidar_scan(grid, (0.5, 1.0, 0.0), 4, 5.0, noise_std=0.01, rng=np.random.default_rng(0))
    assert noisy[2] != ranges[2] and abs(noisy[2] - 1.0) < 0.05
    with pytest.raises(ValueError, match="rng"):
        lidar_scan(grid, (0.5, 1.0, 0.0), 4, 5.0, noise_std=0.01)


def test_uncompiled_kernel_agrees():
    grid = office_map(2)
    occ = grid.occupied
    from jaxnav.sim.lidar import Raycaster

    rc = Raycaster.from_grid(grid)
    a = beam_angles(0.4, 90)
    px, py = np.full(90, 40.0), np.full(90, 20.0)
    args = (occ, rc.safe_cells, px, py, np.cos(a), np.sin(a), 120.0)
    np.testing.assert_allclose(_cast(*args), _cast.py_func(*args))
