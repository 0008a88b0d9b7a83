"""Costmap inflation as ROS costmap_2d computes it.

Costs are uint8: 254 lethal (an obstacle), 253 inscribed (the robot's centre there means collision),
252 * exp(-cost_scaling_factor * (d - inscribed_radius)) out to the inflation radius, 0 free, and 255
for unknown space that inflation leaves alone.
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

    def __post_init__(self) -> None:
        check_fields(self, positive=("cost_scaling_factor",), nonnegative=("inscribed_radius", "inflation_radius"))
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


def inflate(grid: OccupancyGrid, config: CostmapConfig = CostmapConfig()) -> Costmap:
    """The static layer plus inflation: obstacles from the grid, costs by Euclidean distance transform."""
    obstacles = grid.data >= config.lethal_threshold
    unknown = grid.data < 0
    if config.unknown_is_lethal:
        obstacles = obstacles | unknown
    if obstacles.any():
        distance = ndimage.distance_transform_edt(~obstacles) * grid.resolution
    else:
        distance = np.full(grid.shape, np.inf)
    costs = inflation_cost(distance, config)
    if not config.unknown_is_lethal:
        # costmap_2d keeps NO_INFORMATION unless inflation makes the cell inscribed or lethal.
        costs = np.where(unknown & (costs < INSCRIBED), NO_INFORMATION, costs).astype(np.uint8)
    return Costmap(costs, distance, grid, config)
