"""Generated maps for tests and benchmarks: office floors (rooms, doorways, a corridor, pillars) and random blocks."""

from __future__ import annotations

import numpy as np

from jaxnav.nav.grid import FREE, OCCUPIED, OccupancyGrid


def office_map(seed: int = 0, resolution: float = 0.05, rooms: int = 3, door_width: float = 0.8) -> OccupancyGrid:
    """A corridor along the bottom with `rooms` rooms above it, one doorway each, and a pillar per room.

    The layout (metres): the corridor spans y in [0.3, 1.8]; rooms are 3.5 m wide and 3.5 m deep above
    it; door centres sit at random offsets, so each seed gives another floor.
    """
    rng = np.random.default_rng(seed)
    room_w, room_d, corridor, wall = 3.5, 3.5, 1.5, 0.1
    width_m = rooms * room_w + 2 * wall
    height_m = corridor + room_d + 3 * wall
    h, w = int(round(height_m / resolution)), int(round(width_m / resolution))
    data = np.full((h, w), FREE, np.int8)

    def fill(x0, y0, x1, y1, value=OCCUPIED):
        r0, r1 = int(round(y0 / resolution)), int(round(y1 / resolution))
        c0, c1 = int(round(x0 / resolution)), int(round(x1 / resolution))
        data[max(r0, 0) : max(r1, r0 + 1), max(c0, 0) : max(c1, c0 + 1)] = value

    fill(0, 0, width_m, wall)  # outer walls
    fill(0, height_m - wall, width_m, height_m)
    fill(0, 0, wall, height_m)
    fill(width_m - wall, 0, width_m, height_m)
    y_split = wall + corridor
    fill(0, y_split, width_m, y_split + wall)  # corridor / rooms wall
    for i in range(rooms):
        x0 = wall + i * room_w
        if i > 0:
            fill(x0 - wall / 2, y_split, x0 + wall / 2, height_m)  # walls between rooms
        door = x0 + rng.uniform(0.3 + door_width / 2, room_w - 0.3 - door_width / 2)
        fill(door - door_width / 2, y_split, door + door_width / 2, y_split + wall, FREE)
        px, py = x0 + rng.uniform(1.0, room_w - 1.0), y_split + rng.uniform(1.2, room_d - 1.0)
        fill(px - 0.15, py - 0.15, px + 0.15, py + 0.15)  # a pillar
    return OccupancyGrid(data, resolution, (0.0, 0.0, 0.0))


def gapped_office(
    resolution: float = 0.1, doors: tuple[int, ...] = (5, 6, 7, 8, 9, 10), gaps: tuple[int, ...] = (2, 3, 4)
) -> OccupancyGrid:
    """A 30 x 12 m floor at a real office map's resolution with one-cell walls: a 2 m corridor along the
    middle, rooms above and below it, each entered by a doorway `doors[i]` cells wide, and in every wall
    between two rooms two gaps `gaps[...]` cells wide (a gap of 3 cells is wider than a 0.21 m robot,
    which the planner may take, yet too tight for DWA's padded footprint)."""
    h, w = int(round(12 / resolution)), int(round(30 / resolution))
    data = np.full((h, w), FREE, np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = OCCUPIED
    mid, half = h // 2, int(round(1.0 / resolution))  # the corridor: rows mid - half .. mid + half
    data[mid - half, :] = data[mid + half, :] = OCCUPIED
    rooms = len(doors)
    for i in range(1, rooms):  # walls between rooms, above and below the corridor
        x = i * w // rooms
        data[: mid - half, x] = data[mid + half :, x] = OCCUPIED
        k = gaps[(i - 1) % len(gaps)]
        lo, hi = int(round(2.0 / resolution)), mid + half + int(round(3.0 / resolution))
        data[lo : lo + k, x] = data[hi : hi + k, x] = FREE
    for i, k in enumerate(doors):  # a doorway into each room above and below
        x = int((i + 0.5) * w / rooms)
        data[mid - half, x - k // 2 : x - k // 2 + k] = FREE
        data[mid + half, x - k // 2 + 5 : x - k // 2 + 5 + k] = FREE
    return OccupancyGrid(data, resolution, (0.0, 0.0, 0.0))


def door_centres(grid: OccupancyGrid, rooms: int = 3) -> list[tuple[float, float]]:
    """World (x, y) of each doorway of an office_map, found as the gaps in the corridor wall."""
    res = grid.resolution
    row = int(round((0.1 + 1.5) / res)) + 1
    free = grid.data[row] == FREE
    edges = np.flatnonzero(np.diff(np.r_[0, free.astype(np.int8), 0]))
    return [(((a + b) / 2) * res, (row + 0.5) * res) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def random_blocks(size: int, density: float = 0.2, seed: int = 0, block: int = 1) -> np.ndarray:
    """[size, size] bool: random `block`-cell squares blocked with the given density, corners kept free."""
    rng = np.random.default_rng(seed)
    coarse = rng.random((-(-size // block),) * 2) < density
    blocked = np.kron(coarse, np.ones((block, block), bool))[:size, :size]
    blocked[:3, :3] = blocked[-3:, -3:] = False
    return blocked
