"""The navigation stack on the four real map_server maps in ../shared/maps, default settings: short runs
of the sampling experiments/nav_real_maps.py uses (far-apart goals in the largest free area)."""

import glob
import os
import sys

import pytest

from jaxnav.nav import GlobalPlanner, KinematicRobot, Navigator, OccupancyGrid, inflate

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "experiments"))
from nav_real_maps import SHARED_MAPS, sample_pairs  # noqa: E402

MAPS = {"aws_bookstore": 3, "aws_small_house": 3, "aws_small_warehouse": 3, "ucsd_atkinson_1f": 1}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MAPS))
def test_far_goals_are_reached_without_contact(name):
    found = glob.glob(os.path.join(SHARED_MAPS, name, "*.yaml"))
    if not found:
        pytest.skip("../shared/maps is not beside this checkout")
    grid = OccupancyGrid.from_yaml(found[0])
    costmap = inflate(grid)
    navigator = Navigator()
    planner = GlobalPlanner(costmap)
    for start, goal in sample_pairs(grid, costmap, MAPS[name], seed=7):
        plan = planner.plan(start, goal)
        assert plan.ok and not plan.snapped
        robot = KinematicRobot(costmap, start)
        result = navigator.navigate(robot, goal)
        assert result.reached, (name, start, goal, result.reason)
        assert result.collisions == 0
        assert result.path_length < 1.5 * plan.length + 1.0  # no wandering: close to the planned length


@pytest.mark.slow
def test_the_benchmarks_one_contact_is_gone():
    """Goal 17 of experiments/nav_real_maps.py on the SLAM map touched a wall: DWA chose an arc whose
    samples stayed 1e-5 m clear of an inscribed cell while the robot's path between them entered it.
    DWAConfig.footprint_padding checks the cells round each sample (test_dwa.py shows the skim)."""
    found = glob.glob(os.path.join(SHARED_MAPS, "ucsd_atkinson_1f", "*.yaml"))
    if not found:
        pytest.skip("../shared/maps is not beside this checkout")
    grid = OccupancyGrid.from_yaml(found[0])
    costmap = inflate(grid)
    start, goal = sample_pairs(grid, costmap, 40, seed=0)[17]
    result = Navigator().navigate(KinematicRobot(costmap, start), goal)
    assert result.reached and result.collisions == 0
