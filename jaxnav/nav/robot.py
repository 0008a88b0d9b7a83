"""The robot interface the Navigator drives, and a kinematic differential-drive robot that implements it.

The simulator plugs its own robot into the same interface; this one is the plain kinematic model on an
occupancy grid: wheels follow their commands with a first-order lag, and a move that would bring the
robot's disc into an obstacle is refused and counted as a collision.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import numpy as np

from jaxnav.nav.checks import finite_pose
from jaxnav.nav.control import DiffDriveConfig, body_velocity, integrate_pose
from jaxnav.nav.costmap import Costmap


class Robot(Protocol):
    """What the Navigator needs from a robot, simulated or real."""

    def pose(self) -> np.ndarray:
        """(x, y, yaw) in the map frame."""

    def wheel_speeds(self) -> tuple[float, float]:
        """Measured (left, right) wheel speeds, rad/s."""

    def apply_wheel_speeds(self, left: float, right: float) -> None:
        """Command the wheels, rad/s."""

    def advance(self, dt: float) -> None:
        """Let dt seconds pass."""

    def costmap(self) -> Costmap:
        """The costmap to plan on now."""


@dataclasses.dataclass(frozen=True)
class KinematicRobotConfig:
    drive: DiffDriveConfig = DiffDriveConfig()
    radius: float = 0.105  # metres: the disc that must stay clear of obstacles
    wheel_time_constant: float = 0.05  # seconds: first-order lag of the wheels behind their command
    substep: float = 0.025  # seconds: integration step inside advance() (exact arcs, exact wheel lag)


class KinematicRobot:
    """A differential-drive disc on a costmap's grid; collisions stop the move and are counted."""

    def __init__(self, costmap: Costmap, pose, config: KinematicRobotConfig = KinematicRobotConfig()):
        self.config = config
        self._costmap = costmap
        self._pose = finite_pose(pose, "KinematicRobot start pose", (3,)).copy()
        self._wheels = np.zeros(2)
        self._command = np.zeros(2)
        self.collisions = 0
        self.time = 0.0
        self.distance = 0.0

    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def wheel_speeds(self) -> tuple[float, float]:
        return float(self._wheels[0]), float(self._wheels[1])

    def apply_wheel_speeds(self, left: float, right: float) -> None:
        limit = self.config.drive.max_wheel_speed
        self._command = np.clip([left, right], -limit, limit)

    def costmap(self) -> Costmap:
        return self._costmap

    def clearance(self, xy) -> float:
        """Metres from the centre of xy's cell to the nearest obstacle cell's centre: the metric the costmap
        inflates by, so a robot whose radius is the inscribed radius collides exactly where DWA forbids."""
        grid = self._costmap.grid
        x0, y0, yaw = grid.origin
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = float(xy[0]) - x0, float(xy[1]) - y0
        col = math.floor((c * dx + s * dy) / grid.resolution)
        row = math.floor((-s * dx + c * dy) / grid.resolution)
        h, w = grid.shape
        if not (0 <= row < h and 0 <= col < w):
            return -math.inf
        return float(self._costmap.distance[row, col])

    def advance(self, dt: float) -> None:
        c = self.config
        steps = max(1, int(round(dt / c.substep)))
        h = dt / steps
        alpha = 1.0 - np.exp(-h / c.wheel_time_constant)
        for _ in range(steps):
            self._wheels += alpha * (self._command - self._wheels)
            v, w = body_velocity(*self._wheels, c.drive)
            new = integrate_pose(self._pose, v, w, h)
            ahead = self.clearance(new[:2])
            if ahead <= c.radius and ahead < self.clearance(self._pose[:2]):
                self.collisions += 1
                self._wheels[:] = 0.0  # a bump stops the wheels
                new = np.array([self._pose[0], self._pose[1], new[2]])
            self.distance += float(np.linalg.norm(new[:2] - self._pose[:2]))
            self._pose = new
            self.time += h
