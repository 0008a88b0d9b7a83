import numpy as np
import pytest

from jaxnav.nav import GlobalPlanner, KinematicRobot, Navigator, NavigatorConfig, OccupancyGrid, inflate
from jaxnav.nav.maps import door_centres, office_map


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3, 5])
def test_reaches_goals_through_corridor_and_doorways_without_collision(seed):
    grid = office_map(seed)
    rng = np.random.default_rng(seed)
    nav = Navigator()
    for room in range(3):
        robot = KinematicRobot(inflate(grid), (rng.uniform(0.6, 10.0), 0.9, rng.uniform(-3, 3)))
        goal = (0.3 + room * 3.5 + rng.uniform(0.8, 2.7), rng.uniform(2.6, 4.5), 1.57)
        result = nav.navigate(robot, goal)
        assert result.reached, result.reason
        assert result.collisions == 0
        assert np.linalg.norm(robot.pose()[:2] - result.plan.goal) <= 0.1
        assert abs(np.angle(np.exp(1j * (robot.pose()[2] - 1.57)))) <= 0.1
        assert result.path_length >= np.linalg.norm(np.subtract(goal[:2], result.trajectory[0][:2])) - 0.1


def test_drives_around_a_pillar():
    data = np.zeros((60, 120), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[22:38, 55:65] = 100  # a pillar on the straight line
    grid = OccupancyGrid(data, 0.05)
    robot = KinematicRobot(inflate(grid), (0.5, 1.5, 0.0))
    result = Navigator().navigate(robot, (5.5, 1.5))
    assert result.reached and result.collisions == 0
    ys = result.trajectory[:, 1]
    assert np.abs(ys - 1.5).max() > 0.5  # it went around


def test_blocked_doorway_fails_with_a_reason_not_a_hang():
    grid = office_map(1)
    door_x, door_y = door_centres(grid)[0]
    cell = grid.world_to_cell((door_x, door_y))
    grid.data[cell[0] - 2 : cell[0] + 3, cell[1] - 10 : cell[1] + 11] = 100  # a closed door
    robot = KinematicRobot(inflate(grid), (door_x, 0.9, 0.0))
    result = Navigator().navigate(robot, (door_x, 3.5))
    assert not result.reached and result.reason == "unreachable"
    assert result.time == 0.0 and result.collisions == 0


def open_box():
    data = np.zeros((60, 120), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return OccupancyGrid(data, 0.05)


def test_a_start_inside_the_inscribed_zone_drives_out_and_on():
    grid = open_box()
    costmap = inflate(grid)
    start = (1.0, 0.13, 0.0)  # 0.105 m radius: 0.08 m from the wall's cell centres, inside the inscribed zone
    cell = grid.world_to_cell(start[:2])
    assert costmap.costs[cell[0], cell[1]] == 253
    robot = KinematicRobot(costmap, start)
    result = Navigator().navigate(robot, (4.0, 1.5, 0.0))
    assert result.reached and result.collisions == 0


def test_a_detour_at_full_speed_is_progress_not_stuck():
    # A long wall between start and goal: the robot first drives away from the goal to get round it.
    data = np.zeros((100, 100), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[50, 1:85] = 100
    grid = OccupancyGrid(data, 0.05)
    robot = KinematicRobot(inflate(grid), (0.5, 2.0, 0.0))
    result = Navigator().navigate(robot, (0.5, 3.0, 0.0))
    assert result.reached and result.recoveries == 0 and result.path_length > 7.0


def test_the_planner_is_built_once_per_costmap_and_the_timeout_follows_the_plan():
    costmap = inflate(open_box())
    nav = Navigator(NavigatorConfig(timeout=1.0))  # far too short for 5 m, but the plan's length extends it
    assert nav.planner(costmap) is nav.planner(costmap)
    result = nav.navigate(KinematicRobot(costmap, (0.5, 1.5, 0.0)), (5.5, 1.5))
    assert result.reached and result.time > 1.0
    assert nav.planner(costmap) is nav.planner(costmap) and nav.planner(inflate(open_box())) is not nav.planner(costmap)


def _two_rooms(gap_cells: int, doorway: bool) -> OccupancyGrid:
    """Two 4 x 4 m rooms at 0.1 m a cell, side by side: a gap `gap_cells` wide in the wall between them
    on the straight line, and (doorway) a 1 m doorway 2 m away from it."""
    data = np.zeros((40, 81), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = data[:, 40] = 100
    data[20 - gap_cells // 2 : 20 - gap_cells // 2 + gap_cells, 40] = 0
    if doorway:
        data[30:38, 40] = 0
    return OccupancyGrid(data, 0.1)


@pytest.mark.slow
def test_a_gap_too_tight_for_the_controller_is_closed_and_the_robot_goes_round():
    """The planner takes a 3-cell gap (wider than the 0.21 m robot); DWA's padded footprint cannot pass
    it. Stuck twice, recovery closes the path's tightest point to the planner and takes the doorway."""
    grid = _two_rooms(3, doorway=True)
    costmap = inflate(grid)
    start, goal = (3.0, 0.8, 1.0), (6.5, 2.05, 0.0)
    planned = GlobalPlanner(costmap).plan(start, goal).poses
    assert abs(planned[np.argmin(np.abs(planned[:, 0] - 4.05)), 1] - 2.05) < 0.2  # the plan takes the gap
    result = Navigator().navigate(KinematicRobot(costmap, start), goal)
    assert result.reached and result.collisions == 0 and result.recoveries >= 2, (result.reason, result.message)
    crossing = result.trajectory[np.argmin(np.abs(result.trajectory[:, 0] - 4.05))]
    assert crossing[1] > 2.9  # it crossed the wall through the doorway (y 3.0-3.8), not the gap


def test_a_gap_that_is_the_only_way_fails_naming_it():
    grid = _two_rooms(3, doorway=False)
    result = Navigator().navigate(KinematicRobot(inflate(grid), (3.0, 0.8, 1.0)), (6.5, 2.05, 0.0))
    assert not result.reached and result.reason == "stuck" and result.collisions == 0
    assert "gap too narrow for the controller" in result.message and "no other path" in result.message
    x, y = (float(v) for v in result.message.split(" at (")[1].split(")")[0].split(", "))
    assert abs(x - 4.05) < 0.3 and abs(y - 2.05) < 0.3  # where the gap is


@pytest.mark.slow
def test_an_office_at_a_tenth_of_a_metre_with_doorways_and_gaps_a_few_cells_wide():
    """Far-apart goals across gapped_office's rooms (doorways 5-10 cells, wall gaps 2-4 cells)."""
    import os
    import sys

    from jaxnav.nav.maps import gapped_office

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "experiments"))
    from nav_real_maps import sample_pairs

    grid = gapped_office()
    costmap = inflate(grid)
    navigator = Navigator()
    results = [navigator.navigate(KinematicRobot(costmap, s), g) for s, g in sample_pairs(grid, costmap, 8, seed=3)]
    assert [r.reason for r in results] == ["reached"] * 8
    assert sum(r.collisions for r in results) == 0
