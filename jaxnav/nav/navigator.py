"""plan -> DWA -> PID -> robot at the control rate, with recovery when stuck, ending in a result.

The loop is bounded by a timeout in simulated seconds that grows with the plan's length, so an
unreachable or blocked goal ends in a failure result with a reason, never a hang. Progress is the
length of path left to drive (a detour at full speed is progress; straight-line distance would call it
stuck). Recovery, after move_base's: back off, replan, turn on the spot to face the new path; after
`max_recoveries` rounds without progress the goal fails as "stuck". A contact is answered by a short
back-off.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxnav.nav.checks import finite_pose
from jaxnav.nav.control import DiffDriveConfig, WheelController, body_velocity, wrap_angle
from jaxnav.nav.costmap import INSCRIBED
from jaxnav.nav.dwa import DWAConfig, DWAPlanner, local_goal
from jaxnav.nav.planner import GlobalPlanner, Plan, PlannerConfig
from jaxnav.nav.robot import Robot


@dataclasses.dataclass(frozen=True)
class NavigatorConfig:
    planner: PlannerConfig = PlannerConfig()
    dwa: DWAConfig = DWAConfig()
    drive: DiffDriveConfig = DiffDriveConfig()  # must match the robot's wheels
    xy_goal_tolerance: float = 0.1  # metres (ROS default)
    yaw_goal_tolerance: float = 0.1  # radians
    rotate_to_heading: float = 1.0  # radians: turn on the spot first when the path turns more than this
    rotate_to_heading_near_goal: float = 0.4  # radians, within near_goal metres of path from the goal
    near_goal: float = 0.5
    heading_lookahead: float = 0.3  # metres along the path that define its heading
    rotate_gain: float = 2.0  # rad/s per rad of heading error when turning on the spot
    min_rotate_speed: float = 0.3  # rad/s: below this the wheels barely move
    settled_wheel_speed: float = 0.05  # rad/s: wheels slower than this count as stopped
    replan_period: float = 10.0  # seconds of simulated time between global replans (ROS: 0, never)
    stuck_time: float = 6.0  # seconds without 0.05 m less path to drive
    progress_distance: float = 0.05
    max_recoveries: int = 3
    backoff_distance: float = 0.1  # metres
    backoff_speed: float = 0.05  # m/s
    bump_backoff: float = 0.03  # metres backed off after a contact
    timeout: float = 120.0  # simulated seconds, plus timeout_factor x the plan's length at full speed
    timeout_factor: float = 3.0


@dataclasses.dataclass
class NavResult:
    reached: bool
    reason: str  # "reached", or why it failed: a PlanStatus value, "stuck", "timeout"
    time: float  # simulated seconds
    path_length: float  # metres driven
    collisions: int
    recoveries: int
    plan: Plan | None  # the last global plan
    trajectory: np.ndarray  # [N, 3] poses at the control rate
    message: str = ""  # what went wrong, in words, when the reason alone does not say


class Navigator:
    """Drives a Robot to goal poses on its costmap."""

    def __init__(self, config: NavigatorConfig = NavigatorConfig()):
        self.config = config
        self._planner: GlobalPlanner | None = None

    def planner(self, costmap) -> GlobalPlanner:
        """The global planner of this costmap, kept while the costmap stays the same object, so its
        per-goal distance fields and component labels are built once for many navigations."""
        if self._planner is None or self._planner.costmap is not costmap:
            self._planner = GlobalPlanner(costmap, self.config.planner)
        return self._planner

    def navigate(self, robot: Robot, goal) -> NavResult:
        """goal: (x, y) or (x, y, yaw)."""
        goal = finite_pose(goal, "navigation goal")
        return _Run(self.config, robot, goal, self.planner(robot.costmap())).run()


class _Run:
    """The state of one navigate() call."""

    def __init__(self, config: NavigatorConfig, robot: Robot, goal: np.ndarray, planner: GlobalPlanner):
        self.cfg = config
        self.robot = robot
        self.goal = goal
        self.dt = 1.0 / config.dwa.controller_frequency
        self.planner = planner
        self.dwa = DWAPlanner(planner.costmap, config.dwa, config.planner.allow_unknown)
        self.wheels = WheelController(config.drive)
        self.time = 0.0
        self.driven = 0.0
        self.command = (0.0, 0.0)
        self.trajectory = [robot.pose()]
        self.recoveries = 0
        self.plan: Plan | None = None
        self.collisions_at_start = getattr(robot, "collisions", 0)
        self.closed: list[np.ndarray] = []  # the tight points recovery closed to the planner, (x, y)
        self.message = ""

    # -- the loop -------------------------------------------------------------------------------------------
    def run(self) -> NavResult:
        cfg = self.cfg
        self.plan = self.planner.plan(self.robot.pose(), self.goal)
        if not self.plan.ok:
            return self._result(False, self.plan.status.value)
        timeout = cfg.timeout + cfg.timeout_factor * self.plan.length / cfg.dwa.max_vel_x
        last_plan, best, best_time = 0.0, math.inf, 0.0
        while self.time < timeout:
            pose = self.robot.pose()
            target = np.asarray(self.plan.goal)  # the snapped goal when the requested one was blocked
            _, left = self.dwa.track(pose, self.plan.poses)
            if left < best - cfg.progress_distance:
                best, best_time = left, self.time
            if np.linalg.norm(pose[:2] - target) <= cfg.xy_goal_tolerance:
                settled = self._turn_to_goal_yaw(pose)
                # Turning on the spot can drift a little: only a robot still within tolerance has arrived.
                if settled and np.linalg.norm(self.robot.pose()[:2] - target) <= cfg.xy_goal_tolerance:
                    return self._result(True, "reached")
                continue
            if self.time - last_plan >= cfg.replan_period:
                replan = self.planner.plan(pose, self.goal)
                if replan.ok:
                    self.plan = replan
                    best = math.inf  # progress is measured along the new path from here
                last_plan = self.time
            heading_error = self._path_heading_error(pose)
            # Close to the goal no arc of DWA's window bends enough: turn on the spot at a smaller angle.
            limit = cfg.rotate_to_heading if left > cfg.near_goal else cfg.rotate_to_heading_near_goal
            if abs(heading_error) > limit:
                # A rotation shim (as Nav2's): DWA's small window stalls when the path turns sharply.
                self._rotate_towards(heading_error)
                continue
            # The window is centred on the measured velocity: with wheel lag the last command is not it.
            measured = body_velocity(*self.robot.wheel_speeds(), cfg.drive)
            result = self.dwa.compute(pose, measured, self.plan.poses[:, :2])
            if result.valid and self.time - best_time < cfg.stuck_time:
                contacts = getattr(self.robot, "collisions", 0)
                self._step(result.v, result.w)
                if getattr(self.robot, "collisions", 0) > contacts:
                    self._bumped()
                continue
            if self.recoveries >= cfg.max_recoveries:
                if self.closed and not self.message:
                    self.message = self._narrow_message("even around the closed points")
                return self._result(False, "stuck")
            self._recover()
            if not self.plan.ok:
                if self.closed:  # no way round the narrow point: that is why it is stuck
                    self.message = self._narrow_message(f"no other path reaches the goal ({self.plan.message})")
                    return self._result(False, "stuck")
                return self._result(False, self.plan.status.value)
            best, best_time, last_plan = math.inf, self.time, self.time
        return self._result(False, "timeout")

    def _turn_to_goal_yaw(self, pose: np.ndarray) -> bool:
        """One control step of turning on the spot; True once the heading is within tolerance (or free)
        and the wheels have stopped, so coasting cannot carry the robot out of tolerance afterwards."""

        def yaw_error(pose: np.ndarray) -> float:
            return 0.0 if len(self.goal) < 3 else wrap_angle(float(self.goal[2] - pose[2]))

        err = yaw_error(pose)
        if abs(err) <= self.cfg.yaw_goal_tolerance:
            self._step(0.0, 0.0)
            stopped = max(abs(s) for s in self.robot.wheel_speeds()) < self.cfg.settled_wheel_speed
            return stopped and abs(yaw_error(self.robot.pose())) <= self.cfg.yaw_goal_tolerance  # after coasting
        self._rotate_towards(err)
        return False

    def _rotate_towards(self, err: float) -> None:
        w = float(np.clip(self.cfg.rotate_gain * err, -self.cfg.dwa.max_vel_theta, self.cfg.dwa.max_vel_theta))
        self._step(0.0, math.copysign(max(abs(w), self.cfg.min_rotate_speed), err))
        self.dwa.reset()

    def _path_heading_error(self, pose: np.ndarray) -> float:
        """Angle from the robot's heading to the path point heading_lookahead metres ahead."""
        nearest, _ = self.dwa.track(pose, self.plan.poses)
        ahead, _ = local_goal(self.dwa.densified(self.plan.poses), pose[:2], self.cfg.heading_lookahead, nearest)
        if np.linalg.norm(ahead - pose[:2]) < 1e-6:
            return 0.0
        return wrap_angle(math.atan2(ahead[1] - pose[1], ahead[0] - pose[0]) - float(pose[2]))

    def _bumped(self) -> None:
        """A bumper's answer to a contact (the arc DWA chose grazed a wall through the wheels' lag): back
        straight off a little, so the next arcs start clear instead of grazing the same edge again."""
        self.dwa.reset()
        for _ in range(int(math.ceil(self.cfg.bump_backoff / self.cfg.backoff_speed / self.dt))):
            self._step(-self.cfg.backoff_speed, 0.0)
        self._step(0.0, 0.0)

    def _recover(self) -> None:
        """Back off if the way back is free, replan from there, then turn on the spot to face the new
        path (a disc robot can always turn): a full circle would end where it began, facing the wall."""
        self.recoveries += 1
        self.dwa.reset()
        pose = self.robot.pose()
        behind = pose[:2] - self.cfg.backoff_distance * np.array([math.cos(pose[2]), math.sin(pose[2])])
        cell = self.planner.grid.world_to_cell(behind)
        if self.planner.grid.contains(cell) and self.planner.passable[cell[0], cell[1]]:
            for _ in range(int(math.ceil(self.cfg.backoff_distance / self.cfg.backoff_speed / self.dt))):
                self._step(-self.cfg.backoff_speed, 0.0)
        if self.recoveries >= 2:  # stuck twice: the path's tightest point is one the controller cannot pass
            self._close_tightest_point()
        self.plan = self.planner.plan(self.robot.pose(), self.goal)
        if not self.plan.ok:
            return  # the run ends with the plan's status
        turn_limit = int(math.ceil(2 * math.pi / self.cfg.min_rotate_speed / self.dt))
        for _ in range(turn_limit):
            err = self._path_heading_error(self.robot.pose())
            if abs(err) <= self.cfg.yaw_goal_tolerance:
                break
            self._rotate_towards(err)
        self._step(0.0, 0.0)

    def _close_tightest_point(self, ahead: float = 1.0) -> None:
        """Replan around the narrowest point of the path's next `ahead` metres (a gap the planner finds
        passable, wider than the robot, but too tight for DWA's padded footprint): the cells there
        nearer a wall than that point's clearance become impassable to this navigation's planner."""
        costmap = self.planner.costmap
        poses = self.dwa.densified(self.plan.poses)
        nearest, _ = self.dwa.track(self.robot.pose(), self.plan.poses)
        steps = np.linalg.norm(np.diff(poses[nearest:, :2], axis=0), axis=1)
        window = poses[nearest : nearest + 1 + int(np.searchsorted(np.cumsum(steps), ahead)), :2]
        cells = costmap.grid.world_to_cell(window)  # [N, 2]
        clearance = costmap.distance[cells[:, 0], cells[:, 1]]
        tight = int(np.argmin(clearance))
        point, radius = window[tight], float(clearance[tight]) + 0.5 * costmap.resolution
        self.closed.append(point)
        reach = int(math.ceil(radius / costmap.resolution)) + 1
        (r, c), (h, w) = cells[tight], costmap.shape
        rows, cols = np.mgrid[max(r - reach, 0) : min(r + reach + 1, h), max(c - reach, 0) : min(c + reach + 1, w)]
        near = np.linalg.norm(costmap.grid.cell_to_world(np.stack([rows, cols], -1)) - point, axis=-1) < radius
        costs = costmap.costs.copy()
        block = near & (costs[rows, cols] < INSCRIBED)
        costs[rows[block], cols[block]] = INSCRIBED
        self.planner = GlobalPlanner(dataclasses.replace(costmap, costs=costs), self.planner.config)

    def _narrow_message(self, why: str) -> str:
        points = ", ".join(f"({x:.2f}, {y:.2f})" for x, y in self.closed)
        return (
            f"the path passes a gap too narrow for the controller (DWA's footprint with "
            f"{self.cfg.dwa.footprint_padding} m padding) at {points}; {why}"
        )

    # -- plumbing ------------------------------------------------------------------------------------------
    def _step(self, v: float, w: float) -> None:
        before = self.robot.pose()
        wheels = self.wheels.update(v, w, self.robot.wheel_speeds(), self.dt)
        self.robot.apply_wheel_speeds(*wheels)
        self.robot.advance(self.dt)
        self.command = (v, w)
        after = self.robot.pose()
        self.driven += float(np.linalg.norm(after[:2] - before[:2]))
        self.time += self.dt
        self.trajectory.append(after)

    def _result(self, reached: bool, reason: str) -> NavResult:
        collisions = getattr(self.robot, "collisions", 0) - self.collisions_at_start
        return NavResult(
            reached, reason, self.time, self.driven, collisions, self.recoveries, self.plan,
            np.asarray(self.trajectory), self.message,
        )  # fmt: skip
