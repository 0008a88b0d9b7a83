import math

import numpy as np
import pytest

from jaxnav.nav import INSCRIBED, LETHAL, NO_INFORMATION, CostmapConfig, OccupancyGrid, inflate


def brute_force_costs(data, res, cfg):
    """costmap_2d's inflation written out: nearest obstacle by scanning every obstacle cell."""
    obstacles = np.argwhere(data >= cfg.lethal_threshold)
    out = np.zeros(data.shape, np.int64)
    for r in range(data.shape[0]):
        for c in range(data.shape[1]):
            d = np.sqrt(((obstacles - [r, c]) ** 2).sum(1)).min() * res if len(obstacles) else math.inf
            if d == 0:
                cost = LETHAL
            elif d <= cfg.inscribed_radius:
                cost = INSCRIBED
            elif d <= cfg.inflation_radius:
                cost = int(math.floor(252 * math.exp(-cfg.cost_scaling_factor * (d - cfg.inscribed_radius))))
            else:
                cost = 0
            if data[r, c] < 0 and cost < INSCRIBED:
                cost = NO_INFORMATION
            out[r, c] = cost
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inflation_matches_costmap_2d_rule(seed):
    rng = np.random.default_rng(seed)
    data = rng.choice(np.array([0, 0, 0, 0, 0, 100, -1], np.int8), size=(30, 40))
    cfg = CostmapConfig(
        inscribed_radius=0.12,
        inflation_radius=0.4,
        cost_scaling_factor=rng.uniform(3, 12),
        unknown_speck_area=0.0,
        inflate_unknown=False,
    )
    costmap = inflate(OccupancyGrid(data, 0.05), cfg)
    np.testing.assert_array_equal(costmap.costs, brute_force_costs(data, 0.05, cfg))


def test_unknown_as_lethal_inflates_unknown_space():
    data = np.zeros((9, 9), np.int8)
    data[4, 4] = -1
    costs = inflate(OccupancyGrid(data, 0.05), CostmapConfig(unknown_is_lethal=True, unknown_speck_area=0.0)).costs
    assert costs[4, 4] == LETHAL and costs[4, 5] == INSCRIBED and 0 < costs[4, 8] < INSCRIBED
    kept = inflate(OccupancyGrid(data, 0.05), CostmapConfig(unknown_speck_area=0.0, inflate_unknown=False)).costs
    assert kept[4, 4] == NO_INFORMATION and (kept[data == 0] == 0).all()


def test_unknown_space_settings():
    data = np.zeros((40, 40), np.int8)
    data[:, 0] = 100  # a wall on the left edge
    data[10:12, 10:12] = -1  # a speck in the room: 4 cells, 0.01 m^2
    data[20, 1] = -1  # a gap in the wall's scan, touching the wall
    data[25:40, 25:40] = -1  # a large unmapped region at the map's edge
    grid = OccupancyGrid(data, 0.05)
    default = inflate(grid, CostmapConfig(inflate_unknown=False))
    np.testing.assert_array_equal(default.costs[10:12, 10:12], default.costs[5:7, 10:12])  # read as floor
    assert default.costs[20, 1] == LETHAL  # read as wall
    assert (default.costs[26:, 26:] == NO_INFORMATION).all() and default.costs[24, 30] == 0  # not inflated
    assert default.grid.data[10, 10] == 0 and grid.data[10, 10] == -1  # the input grid is left alone
    inflated = inflate(grid, CostmapConfig(inflate_unknown=True))
    assert inflated.costs[24, 30] == INSCRIBED and (inflated.costs[26:, 26:] == NO_INFORMATION).all()
    assert 0 < inflated.costs[20, 30] < INSCRIBED
    assert inflate(grid).costs[24, 30] == 0  # by default (costmap_2d's) unknown space is not inflated
    untracked = inflate(grid, CostmapConfig(track_unknown_space=False))
    assert (untracked.costs[26:, 26:] == 0).all()
    ros = inflate(grid, CostmapConfig(unknown_speck_area=0.0, inflate_unknown=False))
    assert (ros.costs[10:12, 10:12] == NO_INFORMATION).all()
    bigger = inflate(
        grid, CostmapConfig(unknown_speck_area=0.005, inflate_unknown=False)
    )  # the 0.01 m^2 speck is no longer small
    assert (bigger.costs[10:12, 10:12] == NO_INFORMATION).all()


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="inflation_radius"):
        CostmapConfig(inscribed_radius=0.5, inflation_radius=0.2)
    assert CostmapConfig(inscribed_radius=0.2, inflation_radius=0.2).inflation_radius == 0.2  # no inflation ring


def test_collision_masks_follow_the_cost_codes():
    """lethal(): obstacle cells; in_collision(): those and the inscribed ring (a robot centred there
    touches an obstacle), against the robot's radius measured from the obstacle cell centres."""
    data = np.zeros((21, 21), np.int8)
    data[10, 10] = 100
    cfg = CostmapConfig(inscribed_radius=0.12, inflation_radius=0.5)
    costmap = inflate(OccupancyGrid(data, 0.05), cfg)
    rows, cols = np.indices(data.shape)
    distance = np.hypot(rows - 10, cols - 10) * 0.05
    np.testing.assert_array_equal(costmap.lethal(), data == 100)
    np.testing.assert_array_equal(costmap.in_collision(), distance <= 0.12 + 1e-9)
    assert costmap.in_collision().sum() > costmap.lethal().sum() == 1
