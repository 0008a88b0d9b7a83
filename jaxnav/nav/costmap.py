"""Costmap inflation as ROS costmap_2d computes it.

Costs are uint8: 254 lethal (an obstacle), 253 inscribed (the robot's centre there means collision),
252 * exp(-cost_scaling_factor * (d - inscribed_radius)) out to the inflation radius, 0 free, and 255
for unknown space that inflation leaves alone.

Unknown space, explicitly: `track_unknown_space` (costmap_2d's static layer; default on) keeps unknown
cells as NO_INFORMATION, off reads them as free; `inflate_unknown` (Nav2's inflation-layer option;
default off, as there) inflates around them as around obstacles, so plans keep the robot's radius from
space it may not enter; `unknown_is_lethal` makes them obstacles. Whether a robot may enter unknown
cells is `PlannerConfig.allow_unknown` (off), which the Navigator passes to the planner and to DWA
alike; it cannot be combined with `inflate_unknown`. SLAM maps carry specks of unknown inside mapped
rooms (cells the laser never hit), which a plan would graze at zero cost while DWA rejects every arc
that touches them: an unknown patch smaller than `unknown_speck_area` that does not touch the map's
edge is read as the floor around it (free) when only free cells border it, and as wall (occupied) when
it touches an occupied cell (a gap in a scanned wall is wall). `unknown_speck_area=0` reads a map as
costmap_2d does. The costmap's `distance` is to obstacles only: unknown space raises costs, it is not
something to touch.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from jaxnav.nav.checks import check_fields
from jaxnav.nav.grid import OccupancyGrid

FREE_SPACE, INSCRIBED, LETHAL, NO_INFORMATION = 0, 253, 254, 255


@dataclasses.dataclass(frozen=True)
class CostmapConfig:
    inscribed_radius: float = 0.105  # TurtleBot3 burger's radius, metres
    inflation_radius: float = 0.55  # costmap_2d default
    cost_scaling_factor: float = 10.0  # costmap_2d default
    lethal_threshold: int = 100  # occupancy at or above which a cell is an obstacle (static layer)
    unknown_is_lethal: bool = False  # treat unknown cells as obstacles that inflate
    track_unknown_space: bool = True  # keep unknown as unknown (costmap_2d); False reads it as free
    inflate_unknown: bool = False  # inflate around unknown cells (Nav2's inflation-layer option)
    unknown_speck_area: float = 0.1  # m^2: smaller enclosed unknown patches read as their surroundings

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("cost_scaling_factor",),
            nonnegative=("inscribed_radius", "inflation_radius", "unknown_speck_area"),
        )
        if not isinstance(self.lethal_threshold, int) or not 1 <= self.lethal_threshold <= 100:
            raise ValueError(
                f"CostmapConfig.lethal_threshold must be an occupancy in 1..100, got {self.lethal_threshold!r}"
            )
        if self.inflation_radius < self.inscribed_radius:
            raise ValueError(
                f"need 0 <= inscribed_radius <= inflation_radius, got {self.inscribed_radius}, {self.inflation_radius}"
            )
        if self.cost_scaling_factor <= 0:
            raise ValueError(f"cost_scaling_factor must be positive, got {self.cost_scaling_factor}")


@dataclasses.dataclass
class Costmap:
    """An inflated costmap on the grid it came from: costs [H, W] uint8, plus the obstacle distance [H, W] m."""

    costs: np.ndarray
    distance: np.ndarray  # metres from each cell centre to the nearest obstacle centre
    grid: OccupancyGrid
    config: CostmapConfig

    @property
    def resolution(self) -> float:
        return self.grid.resolution

    @property
    def shape(self) -> tuple[int, int]:
        return self.costs.shape

    def lethal(self) -> np.ndarray:
        return self.costs == LETHAL

    def in_collision(self) -> np.ndarray:
        """[H, W] bool: a robot centred here touches an obstacle."""
        return (self.costs == LETHAL) | (self.costs == INSCRIBED)


def inflation_cost(distance: np.ndarray, config: CostmapConfig) -> np.ndarray:
    """costmap_2d's cost of a cell at `distance` metres from the nearest obstacle, uint8."""
    d = np.asarray(distance, np.float64)
    decay = np.floor((INSCRIBED - 1) * np.exp(-config.cost_scaling_factor * (d - config.inscribed_radius)))
    cost = np.where(d <= config.inflation_radius, decay, FREE_SPACE)
    cost = np.where(d <= config.inscribed_radius, INSCRIBED, cost)
    return np.where(d == 0, LETHAL, cost).astype(np.uint8)


def _distance(sources: np.ndarray, resolution: float) -> np.ndarray:
    """Metres from each cell centre to the nearest source cell's centre (inf without sources)."""
    if not sources.any():
        return np.full(sources.shape, np.inf)
    return ndimage.distance_transform_edt(~sources) * resolution


def fill_unknown_specks(grid: OccupancyGrid, max_area: float) -> OccupancyGrid:
    """The grid with each unknown patch (8-connected) smaller than max_area m^2 that does not touch the
    map's edge read as free, or as occupied where it touches an occupied cell."""
    unknown = grid.data < 0
    if max_area <= 0 or not unknown.any():
        return grid
    labels, n = ndimage.label(unknown, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel(), minlength=n + 1) * grid.resolution**2
    small = sizes < max_area
    small[0] = False
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small[edge] = False
    near_wall = np.zeros(n + 1, bool)
    near_wall[np.unique(labels[ndimage.binary_dilation(grid.data >= 50, np.ones((3, 3))) & unknown])] = True
    data = grid.data.copy()
    speck = small[labels]
    data[speck & near_wall[labels]] = 100
    data[speck & ~near_wall[labels]] = 0
    return OccupancyGrid(data, grid.resolution, grid.origin)


def inflate(grid: OccupancyGrid, config: CostmapConfig = CostmapConfig()) -> Costmap:
    """The static layer plus inflation: obstacles from the grid, costs by Euclidean distance transform.
    The costmap's grid is the one it was built from, with unknown specks read as described above."""
    grid = fill_unknown_specks(grid, config.unknown_speck_area)
    if not config.track_unknown_space:
        grid = OccupancyGrid(np.where(grid.data < 0, 0, grid.data), grid.resolution, grid.origin)
    obstacles = grid.data >= config.lethal_threshold
    unknown = grid.data < 0
    if config.unknown_is_lethal:
        obstacles = obstacles | unknown
    distance = _distance(obstacles, grid.resolution)  # to what the robot can touch
    # Costs inflate from the obstacles, and from unknown space too when asked to.
    spread = _distance(obstacles | unknown, grid.resolution) if config.inflate_unknown else distance
    costs = inflation_cost(spread, config)
    if not config.unknown_is_lethal:
        # costmap_2d keeps NO_INFORMATION unless inflation makes the cell inscribed or lethal.
        costs = np.where(unknown & ((costs < INSCRIBED) | config.inflate_unknown), NO_INFORMATION, costs)
    return Costmap(costs.astype(np.uint8), distance, grid, config)
