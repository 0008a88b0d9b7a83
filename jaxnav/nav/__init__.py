"""The LIDAR navigation stack in NumPy: map_server maps, costmap inflation, A*, distance fields, DWA, PID.

grid = OccupancyGrid.from_yaml("map.yaml")
planner = GlobalPlanner(inflate(grid))
plan = planner.plan(start_xy, goal_xy)            # Plan(status, poses, length, ...)
result = Navigator().navigate(robot, goal_pose)   # NavResult(reached, reason, time, ...)
"""

from jaxnav.nav.astar import SearchGrid, SearchResult, astar, astar_search
from jaxnav.nav.control import PID, DiffDriveConfig, PIDConfig, WheelController, body_velocity, wheel_speeds
from jaxnav.nav.costmap import INSCRIBED, LETHAL, NO_INFORMATION, Costmap, CostmapConfig, inflate, inflation_cost
from jaxnav.nav.dwa import DWAConfig, DWAPlanner, DWAResult
from jaxnav.nav.grid import MapFileError, OccupancyGrid, occupancy_from_pixels
from jaxnav.nav.navigator import Navigator, NavigatorConfig, NavResult
from jaxnav.nav.planner import DistanceField, GlobalPlanner, Plan, PlannerConfig, PlanStatus
from jaxnav.nav.robot import KinematicRobot, KinematicRobotConfig, Robot

__all__ = [
    "INSCRIBED",
    "LETHAL",
    "NO_INFORMATION",
    "PID",
    "Costmap",
    "CostmapConfig",
    "DWAConfig",
    "DWAPlanner",
    "DWAResult",
    "DiffDriveConfig",
    "DistanceField",
    "GlobalPlanner",
    "KinematicRobot",
    "KinematicRobotConfig",
    "MapFileError",
    "NavResult",
    "Navigator",
    "NavigatorConfig",
    "OccupancyGrid",
    "PIDConfig",
    "Plan",
    "PlanStatus",
    "PlannerConfig",
    "Robot",
    "SearchGrid",
    "SearchResult",
    "WheelController",
    "astar",
    "astar_search",
    "body_velocity",
    "inflate",
    "inflation_cost",
    "occupancy_from_pixels",
    "wheel_speeds",
]
