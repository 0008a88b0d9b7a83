import numpy as np
import pytest

from jaxnav.nav import KinematicRobot, Navigator, OccupancyGrid, inflate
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
