import numpy as np
import pytest

from jaxnav.nav import KinematicRobot, Navigator, NavigatorConfig, OccupancyGrid, inflate
from jaxnav.nav.maps import door_centres, office_map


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
