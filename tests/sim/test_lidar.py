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


def exact_traversal(occupied, px, py, ux, uy, limit):
    """Amanatides-Woo grid traversal in grid units: the exact distance at which the ray enters its first
    occupied cell. Where it passes exactly through a corner it enters both side cells there, so it
    cannot slip between two occupied cells that touch only at that corner."""
    h, w = occupied.shape
    col, row = math.floor(px), math.floor(py)
    step_c, step_r = (1 if ux > 0 else -1), (1 if uy > 0 else -1)
    t_c = ((col + (ux > 0)) - px) / ux if ux != 0 else math.inf
    t_r = ((row + (uy > 0)) - py) / uy if uy != 0 else math.inf
    dt_c, dt_r = (abs(1 / ux) if ux else math.inf), (abs(1 / uy) if uy else math.inf)
    t = 0.0
    while t <= limit:
        if not (0 <= row < h and 0 <= col < w):
            return math.inf
        if occupied[row, col]:
            return t
        if abs(t_c - t_r) < 1e-12:  # through a corner: the two side cells are entered too
            t = t_c
            for r, c in ((row, col + step_c), (row + step_r, col)):
                if 0 <= r < h and 0 <= c < w and occupied[r, c]:
                    return t if t <= limit else math.inf
            col, row, t_c, t_r = col + step_c, row + step_r, t_c + dt_c, t_r + dt_r
        elif t_c < t_r:
            t, col, t_c = t_c, col + step_c, t_c + dt_c
        else:
            t, row, t_r = t_r, row + step_r, t_r + dt_r
    return math.inf


@pytest.mark.parametrize("seed", range(2))
def test_ranges_are_exact_against_a_grid_traversal(seed):
    """Within a thousandth of a cell of the exact entry point, not one cell: overshoot would show."""
    grid = office_map(seed)
    rng = np.random.default_rng(seed)
    free = np.argwhere(grid.data == 0)
    for cell in free[rng.choice(len(free), 8, replace=False)]:
        pose = (*grid.cell_to_world(cell) + rng.uniform(-0.02, 0.02, 2), rng.uniform(-math.pi, math.pi))
        ours = lidar_scan(grid, pose, 360, 6.0) / grid.resolution
        px, py = (np.asarray(pose[:2]) - np.asarray(grid.origin[:2])) / grid.resolution
        ref = np.array(
            [
                exact_traversal(grid.occupied, px, py, math.cos(a), math.sin(a), 6.0 / grid.resolution)
                for a in beam_angles(pose[2], 360)
            ]
        )
        np.testing.assert_array_equal(np.isfinite(ours), np.isfinite(ref))
        finite = np.isfinite(ref)
        np.testing.assert_allclose(ours[finite], ref[finite], atol=1e-3, rtol=0)


def test_a_beam_through_a_corner_does_not_leak_between_diagonal_cells():
    data = np.zeros((20, 20), np.int8)
    for i in range(20):
        data[i, 19 - i] = 100  # a diagonal wall of cells touching only at their corners
    grid = OccupancyGrid(data, 1.0)
    # From cell (2, 2)'s centre at 45 degrees the beam runs exactly through the wall's cell corners.
    r = lidar_scan(grid, (2.5, 2.5, math.pi / 4), n_beams=4, max_range=30.0)[2]
    ref = exact_traversal(grid.occupied, 2.5, 2.5, math.cos(math.pi / 4), math.sin(math.pi / 4), 30.0)
    assert np.isfinite(r) and r == pytest.approx(ref, abs=1e-6)


def test_beams_that_leave_the_map_through_an_open_edge_hit_nothing():
    """Each edge open in turn, the opposite edge walled, and a ledge beside the beam's lane near the open
    edge (so the tracing steps cell by cell up to it): a read one cell past the last column lands in the
    next row's first cell (row-major) and one before the first wraps round to the walled edge, so an
    off-by-one bound would report a hit there."""
    lane, n = 5, 12
    for yaw, vertical, open_high in (
        (0.0, False, True),
        (math.pi, False, False),
        (math.pi / 2, True, True),
        (-math.pi / 2, True, False),
    ):
        data = np.zeros((n, n), np.int8)
        walled, ledge = (0, slice(n - 4, n)) if open_high else (n - 1, slice(0, 4))
        if vertical:  # the beam runs along column `lane`
            data[walled, :] = 100
            data[ledge, lane + 1] = 100
        else:  # along row `lane`
            data[:, walled] = 100
            data[lane + 1, ledge] = 100
        start = 6.5
        pose = (lane + 0.5, start) if vertical else (start, lane + 0.5)
        r = lidar_scan(OccupancyGrid(data, 1.0), (*pose, yaw), n_beams=4, max_range=30.0)[2]
        assert np.isinf(r), (yaw, r)


def test_diagonal_beams_through_cell_corners_agree_with_the_exact_traversal_on_random_grids():
    """Beams at 45 degrees from cell centres pass exactly through cell corners at every cell: there the
    side cells count, one side occupied or the other, at the map's edges too (corners of cluttered grids)."""
    rng = np.random.default_rng(11)
    for _ in range(30):
        data = np.where(rng.random((9, 9)) < 0.3, 100, 0).astype(np.int8)
        grid = OccupancyGrid(data, 1.0)
        for r, c in np.argwhere(data == 0):
            for k in range(4):
                yaw = math.pi / 4 + k * math.pi / 2
                ours = lidar_scan(grid, (c + 0.5, r + 0.5, yaw), n_beams=4, max_range=20.0)[2]
                ref = exact_traversal(grid.occupied, c + 0.5, r + 0.5, math.cos(yaw), math.sin(yaw), 20.0)
                assert (ours == ref) if math.isinf(ref) else ours == pytest.approx(ref, abs=1e-5), (r, c, k)
