"""A Dynamic Window Approach local planner: arcs rolled out for every (v, w) sample and time step, their
cells checked and their critics scored by compiled loops (numba) that stop each arc at its first blocked
cell. The loops do the float operations of the vectorized NumPy form (and of scipy's KD-tree for the
path distance) in the same order, so a control step equals that form's to the last bit
(tests/nav/test_dwa.py holds it as the reference).

Scoring follows ROS dwa_local_planner: trajectories that touch lethal/inscribed/unknown cells (within
footprint_padding of any sampled point) are rejected; the rest pay occdist_scale x their worst cell
cost, 0.5 x path_distance_bias x the distance of their end (and of a point forward_point_distance
ahead of it: the alignment critic) to the global path, and 0.5 x goal_distance_bias x the distance of
those points to the local goal; oscillation flags forbid flipping the sign of the rotation until the
robot has moved.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from jaxnav.nav.checks import check_fields
from jaxnav.nav.costmap import INSCRIBED, LETHAL, NO_INFORMATION, Costmap


@dataclasses.dataclass(frozen=True)
class DWAConfig:
    """ROS defaults (dwa_local_planner, TurtleBot3 burger limits)."""

    max_vel_x: float = 0.22
    min_vel_x: float = 0.0
    max_vel_theta: float = 2.75
    acc_lim_x: float = 2.5
    acc_lim_theta: float = 3.2
    sim_time: float = 1.7
    sim_granularity: float = 0.025
    angular_sim_granularity: float = 0.1
    vx_samples: int = 3
    vth_samples: int = 20
    controller_frequency: float = 20.0
    path_distance_bias: float = 32.0
    goal_distance_bias: float = 24.0
    occdist_scale: float = 0.01
    forward_point_distance: float = 0.325
    oscillation_reset_dist: float = 0.05
    oscillation_reset_angle: float = 0.2
    lookahead: float = 1.0  # metres along the global path to the local goal
    # Metres: each arc point is checked against every cell within this distance of it (costmap_2d pads
    # footprints by the same 0.01 m). Between two sampled points, and through one control period of
    # wheel lag, the robot strays from the arc by far less: without it, an arc that skims an inscribed
    # cell between its samples is taken, and the robot touches that cell.
    footprint_padding: float = 0.01

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("max_vel_x", "max_vel_theta", "acc_lim_x", "acc_lim_theta", "sim_time", "sim_granularity",
                      "angular_sim_granularity", "controller_frequency"),
            nonnegative=("min_vel_x", "path_distance_bias", "goal_distance_bias", "occdist_scale",
                         "forward_point_distance", "oscillation_reset_dist", "oscillation_reset_angle", "lookahead",
                         "footprint_padding"),
            counts=("vx_samples", "vth_samples"),
        )  # fmt: skip
        if self.min_vel_x > self.max_vel_x:
            raise ValueError(f"DWAConfig.min_vel_x ({self.min_vel_x}) is above max_vel_x ({self.max_vel_x})")

    @property
    def num_steps(self) -> int:
        return max(
            1,
            math.ceil(self.max_vel_x * self.sim_time / self.sim_granularity),
            math.ceil(self.max_vel_theta * self.sim_time / self.angular_sim_granularity),
        )


@dataclasses.dataclass
class DWAResult:
    v: float
    w: float
    valid: bool  # False when every trajectory was rejected (the robot should stop and recover)
    cost: float
    num_valid: int
    trajectory: np.ndarray  # [S, 3] the chosen trajectory's poses


def velocity_samples(v: float, w: float, cfg: DWAConfig) -> tuple[np.ndarray, np.ndarray]:
    """The dynamic window: speeds reachable within one control period, sampled on a grid -> [N], [N]."""
    dt = 1.0 / cfg.controller_frequency
    v_lo, v_hi = max(cfg.min_vel_x, v - cfg.acc_lim_x * dt), min(cfg.max_vel_x, v + cfg.acc_lim_x * dt)
    w_lo = max(-cfg.max_vel_theta, w - cfg.acc_lim_theta * dt)
    w_hi = min(cfg.max_vel_theta, w + cfg.acc_lim_theta * dt)
    vs = _grid(v_lo, v_hi, cfg.vx_samples)
    ws = _grid(w_lo, w_hi, cfg.vth_samples)
    if w_lo <= 0.0 <= w_hi and not np.any(ws == 0.0):
        ws = np.sort(np.append(ws, 0.0))  # always consider driving straight
    return np.repeat(vs, len(ws)), np.tile(ws, len(vs))


def _grid(lo: float, hi: float, n: int) -> np.ndarray:
    """n evenly spaced values from lo to hi (one when the interval is empty)."""
    if hi <= lo or n == 1:
        return np.array([lo])
    return lo + (hi - lo) * (np.arange(n) / (n - 1))


def rollout(pose, vs: np.ndarray, ws: np.ndarray, sim_time: float, num_steps: int) -> np.ndarray:
    """Constant-(v, w) arcs from pose for every sample: [N], [N] -> poses [N, S, 3]."""
    x0, y0, th0 = (float(p) for p in pose)
    vs, ws = np.asarray(vs, np.float64), np.asarray(ws, np.float64)
    return _rollout(x0, y0, th0, vs, ws, float(sim_time), int(num_steps))


def local_goal(
    path: np.ndarray, position: np.ndarray, lookahead: float, nearest: int | None = None
) -> tuple[np.ndarray, int]:
    """The path point `lookahead` metres past the point nearest to position (or past `nearest`, when
    the caller already knows it); path [P, 2]."""
    if nearest is None:
        nearest = int(np.argmin(np.hypot(path[:, 0] - position[0], path[:, 1] - position[1])))
    steps = np.diff(path[nearest:], axis=0)
    seg = np.hypot(steps[:, 0], steps[:, 1])
    ahead = np.searchsorted(np.cumsum(seg), lookahead)
    return path[min(nearest + ahead + 1, len(path) - 1)], nearest


def densify(path: np.ndarray, spacing: float) -> np.ndarray:
    """Points every `spacing` metres along a polyline [P, 2] (its vertices included)."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.concatenate(out)


class DWAPlanner:
    """Keeps the oscillation flags between calls; `compute` is one control step."""

    def __init__(self, costmap: Costmap, config: DWAConfig = DWAConfig(), allow_unknown: bool = False):
        self.costmap = costmap
        self.config = config
        self.allow_unknown = allow_unknown
        self._path_key: bytes | None = None
        self._path = np.zeros((0, 2))
        self._arc = np.zeros(0)  # [P] metres along the densified path
        self._nearest = 0  # where the robot was last found along it
        # Offsets in cells [C, 2] from an arc point to the points whose cells it is checked against: the
        # corners of the footprint_padding box, or a lattice once the box spans more than a cell.
        pad = config.footprint_padding / costmap.resolution
        offsets = np.linspace(-pad, pad, math.ceil(2 * pad) + 1) if pad > 0 else np.zeros(1)
        self._padding_box = np.stack(np.meshgrid(offsets, offsets, indexing="ij"), -1).reshape(-1, 2)
        self.reset()

    def reset(self) -> None:
        self._forbid_sign = 0  # +1 forbids w > 0, -1 forbids w < 0
        self._flag_pose: np.ndarray | None = None
        self._last_w = 0.0

    def densified(self, path: np.ndarray) -> np.ndarray:
        """The global path [P, 2+] densified to half a cell, cached: one plan is followed for many steps."""
        path = np.asarray(path, np.float64)[:, :2]
        key = path.tobytes()
        if self._path_key != key:
            self._path_key, self._path = key, densify(path, 0.5 * self.costmap.resolution)
            self._arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self._path, axis=0).T))])
            self._nearest = 0
        return self._path

    def track(self, pose, path: np.ndarray) -> tuple[int, float]:
        """(index of the densified path point nearest the robot, metres of path left from there).

        The search looks a few metres back and ahead of where the robot was last found, so a path that
        passes near itself (a corridor out and back) cannot make the robot jump along it; far from the
        whole window it searches the whole path."""
        path = self.densified(path)
        span = int(3.0 / (0.5 * self.costmap.resolution))
        lo, hi = max(self._nearest - span, 0), min(self._nearest + span, len(path))
        d = np.hypot(path[lo:hi, 0] - pose[0], path[lo:hi, 1] - pose[1])
        i = lo + int(np.argmin(d))
        if d[i - lo] > 1.0:
            i = int(np.argmin(np.hypot(path[:, 0] - pose[0], path[:, 1] - pose[1])))
        self._nearest = i
        left = self._arc[-1] - self._arc[i] + float(np.hypot(path[i, 0] - pose[0], path[i, 1] - pose[1]))
        return i, left

    def _window(self, path: np.ndarray, nearest: int) -> np.ndarray:
        """The path [K, 2] from its point nearest the robot to 2 lookaheads on: the path critics' points."""
        end = nearest + int(2 * self.config.lookahead / (0.5 * self.costmap.resolution)) + 2
        return np.ascontiguousarray(path[nearest:end])

    def trajectory_costs(self, trajectories: np.ndarray) -> np.ndarray:
        """Worst cell cost along each trajectory [N, S, 3] -> [N]; inf when it hits something or leaves the map.

        Each point is checked against every cell within footprint_padding of it. A robot that starts
        inside the inscribed zone (placed there, pushed by wheel lag, or near inflated unknown space)
        may move through it, but only along arcs that never come nearer an obstacle than where they
        start and end farther from it: those are the ways out."""
        frac = self.costmap.grid.world_to_cell_float(np.asarray(trajectories, np.float64)[..., :2])  # [N, S, 2]
        return _arc_costs(self.costmap.costs, self.costmap.distance, frac, self._padding_box, self.allow_unknown)

    def compute(self, pose, velocity: tuple[float, float], path: np.ndarray) -> DWAResult:
        """Best (v, w) for pose (x, y, yaw) with measured velocity (v, w), following path [P, 2] (world).

        Arcs are simulated for sim_time; when no forward arc is free (close to a wall every long one
        touches it) the horizon is halved, then halved again, so the robot can still creep on instead of
        standing still where only turning on the spot is allowed. (A creep that grazes a wall through the
        wheels' lag is answered by the Navigator's back-off.)"""
        cfg = self.config
        pose = np.asarray(pose, np.float64)
        nearest, _ = self.track(pose, path)
        path = self.densified(path)
        goal, nearest = local_goal(path, pose[:2], cfg.lookahead, nearest)
        window = self._window(path, nearest)
        self._update_oscillation(pose)
        vs, ws = velocity_samples(*velocity, cfg)
        first = None
        for fraction in (1.0, 0.5, 0.25):
            sim_time, steps = cfg.sim_time * fraction, max(2, math.ceil(cfg.num_steps * fraction))
            traj = rollout(pose, vs, ws, sim_time, steps)
            total = self._score(pose, traj, vs, ws, sim_time, path, goal, window)
            first = first or (traj, total)
            if np.isfinite(total[vs > 0]).any():  # a way forward: standing or turning would not progress
                break
        else:
            traj, total = first  # no forward arc at any horizon: the full horizon's turns, if any
        valid = np.isfinite(total)
        if not valid.any():
            return DWAResult(0.0, 0.0, False, math.inf, 0, np.repeat(pose[None], cfg.num_steps, 0))
        best = int(np.argmin(total))
        v, w = float(vs[best]), float(ws[best])
        self._note_choice(pose, w)
        return DWAResult(v, w, True, float(total[best]), int(valid.sum()), traj[best])

    def _score(self, pose, traj, vs, ws, sim_time: float, path, goal, window) -> np.ndarray:
        """ROS's critics for each trajectory [N, S, 3] -> [N] (inf: not allowed)."""
        cfg = self.config
        # The alignment and goal-front critics are dropped once a trajectory can reach the goal: there
        # they only pull the robot past it (ROS drops them within forward_point_distance, and stalls).
        front = bool(np.linalg.norm(path[-1] - pose[:2]) > cfg.forward_point_distance + cfg.max_vel_x * sim_time)
        critics = np.array([cfg.forward_point_distance, cfg.path_distance_bias, cfg.goal_distance_bias,
                            cfg.occdist_scale])  # fmt: skip
        total = _critics(traj, vs, self.trajectory_costs(traj), window, np.asarray(goal, np.float64), front, critics)
        if self._forbid_sign:
            total = np.where(np.sign(ws) == self._forbid_sign, np.inf, total)
        return total

    def _note_choice(self, pose: np.ndarray, w: float) -> None:
        if self._last_w * w < 0 and not self._forbid_sign:  # the rotation flipped: forbid flipping back
            self._forbid_sign = int(np.sign(self._last_w))
            self._flag_pose = pose.copy()
        if abs(w) > 1e-3:
            self._last_w = w

    def _update_oscillation(self, pose: np.ndarray) -> None:
        if self._flag_pose is None:
            return
        moved = np.linalg.norm(pose[:2] - self._flag_pose[:2]) > self.config.oscillation_reset_dist
        turned = abs(math.remainder(pose[2] - self._flag_pose[2], 2 * math.pi)) > self.config.oscillation_reset_angle
        if moved or turned:
            self._forbid_sign = 0
            self._flag_pose = None


@numba.njit(cache=True)
def _arc_costs(costs, distance, frac, box, allow_unknown):
    """trajectory_costs' kernel: costs, distance [H, W]; frac [N, S, 2] fractional cells; box [C, 2]
    offsets in cells -> [N] worst known cost (inf: rejected). A trajectory stops at its first blocked cell."""
    h, w = costs.shape
    n, steps = frac.shape[0], frac.shape[1]
    out = np.full(n, np.inf)
    escape = False  # the first point starts inside the inscribed zone: only ways out are allowed
    for k in range(box.shape[0]):
        r, c = math.floor(frac[0, 0, 0] + box[k, 0]), math.floor(frac[0, 0, 1] + box[k, 1])
        escape |= 0 <= r < h and 0 <= c < w and costs[r, c] == INSCRIBED
    for i in range(n):
        worst, start, here, ok = 0.0, 0.0, 0.0, True
        for s in range(steps):
            known, nearest = 0.0, np.inf
            for k in range(box.shape[0]):
                r, c = math.floor(frac[i, s, 0] + box[k, 0]), math.floor(frac[i, s, 1] + box[k, 1])
                if r < 0 or r >= h or c < 0 or c >= w:
                    ok = False
                    break
                cost = costs[r, c]
                unknown = cost == NO_INFORMATION and not allow_unknown
                if cost == LETHAL or unknown or (cost == INSCRIBED and not escape):
                    ok = False
                    break
                known = max(known, INSCRIBED - 1 if cost == NO_INFORMATION else cost)
                nearest = min(nearest, distance[r, c])
            if not ok:
                break
            if escape:
                if s == 0:
                    start = nearest
                elif nearest < start:  # never nearer an obstacle than where it starts
                    ok = False
                    break
                here, worst = nearest, known
            else:
                worst = max(worst, known)
        if ok and (not escape or here > start):
            out[i] = worst
    return out


@numba.njit(cache=True)
def _rollout(x0, y0, th0, vs, ws, sim_time, num_steps):
    """rollout's kernel: [N], [N] -> [N, S, 3]. An arc for w != 0, a straight line for w = 0 (the arc
    formula divides by w)."""
    out = np.empty((vs.shape[0], num_steps, 3))
    dt, s0, c0 = sim_time / num_steps, math.sin(th0), math.cos(th0)
    for i in range(vs.shape[0]):
        v, w = vs[i], ws[i]
        turning = abs(w) > 1e-9
        radius = v / w if turning else 0.0
        for k in range(num_steps):
            t = (k + 1) * dt
            th = th0 + w * t
            if turning:
                out[i, k, 0] = x0 + radius * (math.sin(th) - s0)
                out[i, k, 1] = y0 - radius * (math.cos(th) - c0)
            else:
                out[i, k, 0] = x0 + v * t * c0
                out[i, k, 1] = y0 + v * t * s0
            out[i, k, 2] = th
    return out


@numba.njit(cache=True)
def _nearest_distance(x, y, points):
    """Euclidean distance from (x, y) to the nearest of points [K, 2] (a KD-tree's answer, to the bit)."""
    best = np.inf
    for j in range(points.shape[0]):
        dx, dy = x - points[j, 0], y - points[j, 1]
        best = min(best, dx * dx + dy * dy)
    return math.sqrt(best)


@numba.njit(cache=True)
def _critics(traj, vs, occ, window, goal, front, critics):
    """_score's kernel: trajectories [N, S, 3], their worst cell costs occ [N], the path's window [K, 2],
    the local goal [2]; critics = (forward_point_distance, path, goal and occupancy weights) -> [N]."""
    forward, path_bias, goal_bias, occ_scale = critics[0], critics[1], critics[2], critics[3]
    out = np.empty(traj.shape[0])
    last = traj.shape[1] - 1
    for i in range(traj.shape[0]):
        ex, ey, eth = traj[i, last, 0], traj[i, last, 1], traj[i, last, 2]
        path_cost = _nearest_distance(ex, ey, window)
        goal_cost = math.hypot(ex - goal[0], ey - goal[1])
        if front:  # a point forward_point_distance ahead of the end: the alignment critic
            fx, fy = ex + forward * math.cos(eth), ey + forward * math.sin(eth)
            path_cost = path_cost + _nearest_distance(fx, fy, window)
            goal_cost = goal_cost + math.hypot(fx - goal[0], fy - goal[1])
        total = 0.5 * path_bias * path_cost + 0.5 * goal_bias * goal_cost
        total = total + occ_scale * occ[i]
        out[i] = total + 1e-6 if vs[i] == 0.0 else total  # between equals, prefer moving
    return out
