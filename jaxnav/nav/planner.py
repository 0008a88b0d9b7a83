"""The global planner: A* (or a precomputed distance field) on the inflated costmap, in world coordinates.

Every plan says why it failed when it fails (start blocked, goal blocked, unreachable, outside the map,
search limit). A goal in lethal or inflated space, or cut off from the start, snaps to the nearest
reachable cell within `goal_tolerance` (the navfn behaviour users ask ROS for), and a start inside the
inscribed zone (a robot that has just brushed a wall) begins from the nearest free cell.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numba
import numpy as np
from scipy import ndimage

from jaxnav.nav.astar import SearchGrid
from jaxnav.nav.checks import finite_pose
from jaxnav.nav.costmap import INSCRIBED, LETHAL, NO_INFORMATION, Costmap
from jaxnav.nav.search import descend, grid_search, path_cost

# 4-connectivity: with no corner cutting, two cells are 8-reachable exactly when they are 4-connected.
_FOUR = ndimage.generate_binary_structure(2, 1)


class PlanStatus(enum.StrEnum):
    OK = "ok"
    START_BLOCKED = "start blocked"
    GOAL_BLOCKED = "goal blocked"
    UNREACHABLE = "unreachable"
    OUTSIDE_MAP = "outside the map"
    LIMIT = "search limit reached"


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    cost_weight: float = 10.0  # step cost = length x (1 + cost_weight * costmap / 252) (Smac 2D uses 2)
    allow_unknown: bool = False  # plan through unknown cells (at the cost of a cell next to an obstacle)
    goal_tolerance: float = 0.25  # metres
    start_escape: float = 0.3  # metres
    smooth: bool = True
    max_expansions: int | None = None  # default: the number of cells (A* then always terminates)
    heuristic: str = "euclidean"


@dataclasses.dataclass
class Plan:
    status: PlanStatus
    poses: np.ndarray  # [N, 3] (x, y, yaw), from the start to the goal
    cells: np.ndarray  # [M, 2] (row, col) of the grid path
    length: float  # metres along poses
    cost: float  # the grid path's search cost (cells x (1 + cost))
    goal: tuple[float, float]  # where the plan ends (the snapped goal when snapped)
    snapped: bool = False
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status == PlanStatus.OK

    @classmethod
    def failed(cls, status: PlanStatus, message: str) -> Plan:
        return cls(
            status,
            np.zeros((0, 3)),
            np.zeros((0, 2), np.int64),
            math.inf,
            math.inf,
            (math.nan, math.nan),
            message=message,
        )


@dataclasses.dataclass
class DistanceField:
    """Cost-to-go [H, W] to one goal cell (inf where it cannot be reached)."""

    field: np.ndarray
    goal_cell: tuple[int, int]
    goal: tuple[float, float]
    snapped: bool


class GlobalPlanner:
    """Plans on one costmap; build it once per map and reuse it (fields are cached per goal cell)."""

    def __init__(self, costmap: Costmap, config: PlannerConfig = PlannerConfig()):
        if config.allow_unknown and costmap.config.inflate_unknown:
            raise ValueError(
                "PlannerConfig(allow_unknown=True) on a costmap with inflate_unknown=True: the inflated edge "
                "of unknown space is impassable, so nothing could enter it; build the costmap without it"
            )
        self.costmap = costmap
        self.config = config
        costs = costmap.costs
        unknown = costs == NO_INFORMATION
        self.passable = (costs < INSCRIBED) | (unknown & config.allow_unknown)
        self.cell_cost = config.cost_weight * np.where(unknown, INSCRIBED - 1, costs).astype(np.float64) / 252.0
        self.labels, _ = ndimage.label(self.passable, structure=_FOUR)
        self.search_grid = SearchGrid(~self.passable, self.cell_cost)  # plans run one at a time on a planner
        self._fields: dict[tuple[int, int], DistanceField] = {}

    @property
    def grid(self):
        return self.costmap.grid

    # -- endpoints -----------------------------------------------------------------------------------------
    def _nearest(self, cell: np.ndarray, radius_m: float, allowed: np.ndarray | None = None) -> np.ndarray | None:
        """The passable cell (in `allowed`, if given) nearest to cell within radius_m, or None."""
        r = int(math.ceil(radius_m / self.grid.resolution))
        h, w = self.passable.shape
        r0, r1 = max(cell[0] - r, 0), min(cell[0] + r + 1, h)
        c0, c1 = max(cell[1] - r, 0), min(cell[1] + r + 1, w)
        ok = self.passable[r0:r1, c0:c1] if allowed is None else allowed[r0:r1, c0:c1]
        rows, cols = np.nonzero(ok)
        if rows.size == 0:
            return None
        d2 = (rows + r0 - cell[0]) ** 2 + (cols + c0 - cell[1]) ** 2
        i = int(np.argmin(d2))
        if d2[i] * self.grid.resolution**2 > radius_m**2 + 1e-12:
            return None
        return np.array([rows[i] + r0, cols[i] + c0], np.int64)

    def _cell(self, xy) -> np.ndarray | None:
        cell = self.grid.world_to_cell(np.asarray(xy[:2], np.float64))
        return cell if bool(self.grid.contains(cell)) else None

    def _resolve_start(self, start) -> tuple[np.ndarray | None, Plan | None]:
        cell = self._cell(start)
        if cell is None:
            return None, Plan.failed(PlanStatus.OUTSIDE_MAP, f"start {tuple(start[:2])} is outside the map")
        if self.passable[cell[0], cell[1]]:
            return cell, None
        if self.costmap.costs[cell[0], cell[1]] != LETHAL:
            escape = self._nearest(cell, self.config.start_escape)
            if escape is not None:
                return escape, None
        return None, Plan.failed(PlanStatus.START_BLOCKED, f"start {tuple(start[:2])} is in an obstacle")

    def _resolve_goal(self, goal, component: int | None) -> tuple[np.ndarray | None, bool, Plan | None]:
        """The goal cell (snapped within tolerance when needed), whether it snapped, or a failure."""
        cell = self._cell(goal)
        if cell is None:
            return (
                None,
                False,
                Plan.failed(PlanStatus.OUTSIDE_MAP, f"goal {tuple(goal[:2])} is outside the map"),
            )
        label = self.labels[cell[0], cell[1]]
        if self.passable[cell[0], cell[1]] and (component is None or label == component):
            return cell, False, None
        allowed = self.passable if component is None else self.labels == component
        snapped = self._nearest(cell, self.config.goal_tolerance, allowed)
        if snapped is not None:
            return snapped, True, None
        if not self.passable[cell[0], cell[1]]:
            msg = f"goal {tuple(goal[:2])} is blocked and no reachable cell lies within {self.config.goal_tolerance} m"
            return None, False, Plan.failed(PlanStatus.GOAL_BLOCKED, msg)
        msg = f"goal {tuple(goal[:2])} cannot be reached from the start"
        return None, False, Plan.failed(PlanStatus.UNREACHABLE, msg)

    # -- planning ----------------------------------------------------------------------------------------------
    def plan(self, start, goal) -> Plan:
        """start, goal: (x, y) or (x, y, yaw) in metres/radians; the goal's yaw, if given, ends the poses."""
        start, goal = finite_pose(start, "plan start"), finite_pose(goal, "plan goal")
        start_cell, failure = self._resolve_start(start)
        if failure:
            return failure
        component = int(self.labels[start_cell[0], start_cell[1]])
        goal_cell, snapped, failure = self._resolve_goal(goal, component)
        if failure:
            return failure
        result = self.search_grid.search(
            tuple(start_cell), tuple(goal_cell), self.config.max_expansions, self.config.heuristic
        )
        if result.path is None:
            status = PlanStatus.LIMIT if result.status == "limit" else PlanStatus.UNREACHABLE
            return Plan.failed(status, f"A* ended with '{result.status}' after {result.expansions} expansions")
        return self._finish(result.path, result.cost, start, goal, snapped)

    def distance_field(self, goal) -> DistanceField:
        """The cost-to-go field towards goal (x, y), computed once per goal cell and cached."""
        goal_cell, snapped, failure = self._resolve_goal(goal, None)
        if failure:
            raise ValueError(f"no distance field: {failure.message}")
        key = (int(goal_cell[0]), int(goal_cell[1]))
        if key not in self._fields:
            g, *_ = grid_search(
                self.passable, self.cell_cost, goal_cell, np.array([-1, -1]), True, 0.0, self.passable.size,
                False, self.search_grid.moves,
            )  # fmt: skip
            goal_xy = tuple(goal[:2]) if not snapped else tuple(self.grid.cell_to_world(goal_cell))
            self._fields[key] = DistanceField(g.reshape(self.passable.shape), key, goal_xy, snapped)
        return self._fields[key]

    def plan_with_field(self, field: DistanceField, start, goal_yaw: float | None = None) -> Plan:
        """A plan read off a distance field by descent: A*'s optimal cost without a search."""
        start_cell, failure = self._resolve_start(start)
        if failure:
            return failure
        if not np.isfinite(field.field[start_cell[0], start_cell[1]]):
            return Plan.failed(PlanStatus.UNREACHABLE, f"goal {field.goal} cannot be reached from the start")
        cells = descend(field.field, self.passable, self.cell_cost, start_cell)
        if len(cells) == 0:
            return Plan.failed(PlanStatus.UNREACHABLE, "descent on the distance field got stuck")
        goal = field.goal if goal_yaw is None else (*field.goal, goal_yaw)
        return self._finish(cells, path_cost(cells, self.cell_cost), start, goal, field.snapped)

    def _finish(self, cells: np.ndarray, cost: float, start, goal, snapped: bool) -> Plan:
        """World poses from the cell path: exact start, exact (or snapped) goal, optional smoothing."""
        centres = self.grid.cell_to_world(cells)
        end = centres[-1] if snapped else np.asarray(goal[:2], np.float64)
        points = np.vstack([np.asarray(start[:2], np.float64), centres[1:-1], end])
        if self.config.smooth:
            points = self.smooth(points)
        points = points[np.r_[True, np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9]]
        seg = np.diff(points, axis=0)
        yaw = np.arctan2(seg[:, 1], seg[:, 0]) if len(seg) else np.zeros(0)
        if len(goal) > 2:
            final_yaw = float(goal[2])
        else:
            final_yaw = float(yaw[-1]) if len(yaw) else float(start[2] if len(start) > 2 else 0.0)
        poses = np.column_stack([points, np.append(yaw, final_yaw)])
        length = float(np.linalg.norm(seg, axis=1).sum())
        return Plan(PlanStatus.OK, poses, cells, length, cost, tuple(end), snapped)

    def smooth(self, points: np.ndarray) -> np.ndarray:
        """String pulling: skip waypoints while the straight segment stays on passable cells whose cost is
        no higher than the worst cost of the stretch it replaces, so smoothing never hugs walls more.
        points [P, 2] world -> [Q, 2], a subset of them; compiled (`_string_pull`)."""
        rc = self.grid.world_to_cell_float(np.asarray(points, np.float64)[:, :2])
        keep = _string_pull(rc, self.passable, self.cell_cost)
        return np.asarray(points)[keep]


@numba.njit(cache=True)
def _segment_cost(a: np.ndarray, b: np.ndarray, passable: np.ndarray, cost: np.ndarray) -> float:
    """The highest cell cost along segment a-b in fractional (row, col), sampled every quarter cell
    (inf if it crosses an impassable cell or leaves the grid)."""
    h, w = passable.shape
    length = math.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2)
    n = max(2, int(math.ceil(length / 0.25)) + 1)
    worst = 0.0
    for k in range(n):
        t = k / (n - 1)
        r = min(max(int(math.floor(a[0] + t * (b[0] - a[0]))), 0), h - 1)
        c = min(max(int(math.floor(a[1] + t * (b[1] - a[1]))), 0), w - 1)
        if not passable[r, c]:
            return math.inf
        worst = max(worst, cost[r, c])
    return worst


@numba.njit(cache=True)
def _string_pull(points: np.ndarray, passable: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Indices of the points [P, 2] (fractional row, col) that string pulling keeps."""
    keep = [0]
    i = 0
    while i < len(points) - 1:
        j = i + 1
        worst = _segment_cost(points[i], points[j], passable, cost)
        while j + 1 < len(points):
            worst = max(worst, _segment_cost(points[j], points[j + 1], passable, cost))
            shortcut = _segment_cost(points[i], points[j + 1], passable, cost)
            if math.isinf(shortcut) or shortcut > worst:
                break
            j += 1
        keep.append(j)
        i = j
    return np.array(keep, np.int64)
