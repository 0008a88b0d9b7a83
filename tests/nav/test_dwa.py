import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from jaxnav.nav import DWAConfig, DWAPlanner, OccupancyGrid, inflate
from jaxnav.nav.control import integrate_pose
from jaxnav.nav.costmap import INSCRIBED, LETHAL, NO_INFORMATION
from jaxnav.nav.dwa import local_goal, rollout, velocity_samples


def open_room():
    data = np.zeros((80, 80), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return OccupancyGrid(data, 0.05)


def test_dynamic_window_respects_acceleration_and_speed_limits():
    cfg = DWAConfig()
    vs, ws = velocity_samples(0.1, 0.5, cfg)
    dt = 1 / cfg.controller_frequency
    assert vs.min() >= max(cfg.min_vel_x, 0.1 - cfg.acc_lim_x * dt) - 1e-12
    assert vs.max() <= min(cfg.max_vel_x, 0.1 + cfg.acc_lim_x * dt) + 1e-12
    assert np.all(np.abs(ws - 0.5) <= cfg.acc_lim_theta * dt + 1e-12)
    assert len(vs) >= cfg.vx_samples * cfg.vth_samples


def test_rollout_follows_the_exact_arcs():
    vs, ws = np.array([0.2, 0.1, 0.0]), np.array([0.0, 1.2, -2.0])
    traj = rollout((1.0, 2.0, 0.4), vs, ws, 1.5, 30)
    for i in range(3):
        for k in (0, 14, 29):
            t = 1.5 * (k + 1) / 30
            expected = integrate_pose((1.0, 2.0, 0.4), vs[i], ws[i], t)
            np.testing.assert_allclose(traj[i, k, :2], expected[:2], atol=1e-9)
            assert (
                math.remainder(traj[i, k, 2] - expected[2], 2 * math.pi) == 0.0
                or abs(math.remainder(traj[i, k, 2] - expected[2], 2 * math.pi)) < 1e-9
            )


def test_dwa_drives_towards_the_path_in_open_space():
    dwa = DWAPlanner(inflate(open_room()))
    result = dwa.compute((1.0, 1.0, 0.0), (0.2, 0.0), np.array([[1.0, 1.0], [3.5, 1.0]]))
    assert result.valid and result.v > 0.15 and abs(result.w) < 0.3


def test_trajectories_into_a_wall_are_rejected():
    grid = open_room()
    grid.data[:, 30] = 100
    dwa = DWAPlanner(inflate(grid))
    # Facing the wall 0.3 m ahead at full speed: every arc that keeps going forward hits it.
    result = dwa.compute((1.2, 2.0, 0.0), (0.22, 0.0), np.array([[1.2, 2.0], [3.0, 2.0]]))
    end = result.trajectory[-1]
    assert result.valid and end[0] < 1.5 - 0.105
    boxed = open_room()
    boxed.data[36:44, 36:44] = 100
    boxed.data[38:42, 38:42] = 0
    inside = DWAPlanner(inflate(boxed)).compute((2.0, 2.0, 0.0), (0.0, 0.0), np.array([[2.0, 2.0], [3.0, 2.0]]))
    assert not inside.valid and inside.v == 0.0 and inside.w == 0.0


def brute_force_costs(costmap, trajectories, padding, allow_unknown=False):
    """trajectory_costs' rule, cell by cell: every cell meeting the box of half-side `padding` round a point."""
    grid, h, w = costmap.grid, *costmap.shape
    pad = padding / grid.resolution

    def cells(xy):
        fr, fc = grid.world_to_cell_float(xy)
        return [(r, c) for r in range(math.floor(fr - pad), math.floor(fr + pad) + 1)
                for c in range(math.floor(fc - pad), math.floor(fc + pad) + 1)]  # fmt: skip

    first = cells(trajectories[0, 0, :2])
    escape = any(0 <= r < h and 0 <= c < w and costmap.costs[r, c] == INSCRIBED for r, c in first)
    out = []
    for traj in trajectories:
        known, nearest, ok = [], [], True
        for point in traj:
            near = cells(point[:2])
            if any(not (0 <= r < h and 0 <= c < w) for r, c in near):
                ok = False
                break
            cost = [int(costmap.costs[r, c]) for r, c in near]
            if LETHAL in cost or (NO_INFORMATION in cost and not allow_unknown) or (INSCRIBED in cost and not escape):
                ok = False
                break
            known.append(max(INSCRIBED - 1 if x == NO_INFORMATION else x for x in cost))
            nearest.append(min(costmap.distance[r, c] for r, c in near))
        if ok and escape:
            ok = min(nearest) >= nearest[0] and nearest[-1] > nearest[0]
        out.append((known[-1] if escape else max(known)) if ok else math.inf)
    return np.array(out)


@pytest.mark.parametrize("padding", [0.0, 0.01, 0.07])
def test_trajectory_costs_match_a_cell_by_cell_check(padding):
    rng = np.random.default_rng(int(padding * 100))
    finite = rejected = 0
    for trial in range(8):
        data = np.where(rng.random((60, 60)) < 0.01, 100, 0).astype(np.int8)
        data[rng.random((60, 60)) < 0.01] = -1
        costmap = inflate(OccupancyGrid(data, 0.05, origin=(-0.3, 0.2, 0.0)))
        # Starts alternate between the inscribed zone (the escape rule) and free cells, inside the map.
        wanted = costmap.costs[10:50, 10:50] == INSCRIBED if trial % 2 else costmap.costs[10:50, 10:50] < INSCRIBED
        cells = np.argwhere(wanted) + 10
        x, y = costmap.grid.cell_to_world(cells[rng.integers(len(cells))])
        vs, ws = velocity_samples(rng.uniform(0, 0.22), rng.uniform(-1, 1), DWAConfig())
        traj = rollout((x, y, rng.uniform(-np.pi, np.pi)), vs, ws, 1.7, 47)
        allow_unknown = trial % 4 >= 2
        dwa = DWAPlanner(costmap, DWAConfig(footprint_padding=padding), allow_unknown=allow_unknown)
        expected = brute_force_costs(costmap, traj, padding, allow_unknown)
        np.testing.assert_array_equal(dwa.trajectory_costs(traj), expected)
        finite, rejected = finite + np.isfinite(expected).sum(), rejected + np.isinf(expected).sum()
    assert finite > 50 and rejected > 50  # both outcomes were checked


def test_an_arc_that_skims_the_inscribed_zone_is_rejected():
    # A wall above row 60; the inscribed zone's lower edge at y = 2.95. Points 1e-5 m below the edge are
    # free cells, but the robot's path between them, or its lag behind the arc, reaches the zone.
    grid = open_room()
    grid.data[61, :] = 100
    costmap = inflate(grid)
    edge = 59 * 0.05
    assert costmap.costs[59, 40] == INSCRIBED and costmap.costs[58, 40] < INSCRIBED
    skim = np.stack([np.linspace(1.0, 1.5, 20), np.full(20, edge - 1e-5), np.zeros(20)], -1)[None]
    clear = skim + np.array([0.0, -0.02, 0.0])
    assert np.isfinite(DWAPlanner(costmap, DWAConfig(footprint_padding=0.0)).trajectory_costs(skim)).all()
    padded = DWAPlanner(costmap)
    assert np.isinf(padded.trajectory_costs(skim)).all() and np.isfinite(padded.trajectory_costs(clear)).all()


def numpy_scores(dwa, pose, traj, vs, ws, sim_time, path, goal, window):
    """_score's critics in vectorized NumPy, the path distances from scipy's KD-tree."""
    cfg, tree = dwa.config, cKDTree(window)
    occ = dwa.trajectory_costs(traj)
    end = traj[:, -1]
    front = end[:, :2] + cfg.forward_point_distance * np.stack([np.cos(end[:, 2]), np.sin(end[:, 2])], -1)
    goal_cost = np.hypot(end[:, 0] - goal[0], end[:, 1] - goal[1])
    if np.linalg.norm(path[-1] - pose[:2]) > cfg.forward_point_distance + cfg.max_vel_x * sim_time:
        path_cost = tree.query(end[:, :2])[0] + tree.query(front)[0]
        goal_cost = goal_cost + np.hypot(front[:, 0] - goal[0], front[:, 1] - goal[1])
    else:
        path_cost = tree.query(end[:, :2])[0]
    total = 0.5 * cfg.path_distance_bias * path_cost + 0.5 * cfg.goal_distance_bias * goal_cost
    total = total + cfg.occdist_scale * occ
    if dwa._forbid_sign:
        total = np.where(np.sign(ws) == dwa._forbid_sign, np.inf, total)
    return np.where(vs == 0.0, total + 1e-6, total)


@pytest.mark.parametrize("yaw", [0.0, 0.4])
def test_compiled_critics_equal_numpy_and_scipys_kd_tree_to_the_bit(yaw, shared_map):
    """On a real map (and the same map with a rotated origin): every arc's score, for poses in free space,
    paths through it and each oscillation flag, equals the NumPy critics bit for bit."""
    real = OccupancyGrid.from_yaml(shared_map("aws_small_house"))
    costmap = inflate(OccupancyGrid(real.data, real.resolution, origin=(*real.origin[:2], yaw)))
    free = np.argwhere(costmap.costs < INSCRIBED)
    rng = np.random.default_rng(7)
    finite = 0
    for trial in range(40):
        pose_cell, *path_cells = free[rng.integers(len(free), size=4)]
        x, y = costmap.grid.cell_to_world(pose_cell)
        pose = np.array([x, y, rng.uniform(-np.pi, np.pi)])
        near = pose[:2] + rng.uniform(-0.3, 0.3, 2)  # the path starts by the robot, as a plan does
        path = np.concatenate([near[None], costmap.grid.cell_to_world(np.array(path_cells))])
        dwa = DWAPlanner(costmap)
        dwa._forbid_sign = trial % 3 - 1
        dense = dwa.densified(path)
        goal, nearest = local_goal(dense, pose[:2], dwa.config.lookahead)
        vs, ws = velocity_samples(rng.uniform(0, 0.22), rng.uniform(-2, 2), dwa.config)
        sim_time = dwa.config.sim_time * (0.25, 1.0)[trial % 2]
        traj = rollout(pose, vs, ws, sim_time, 20 + trial)
        window = dwa._window(dense, nearest)
        got = dwa._score(pose, traj, vs, ws, sim_time, dense, goal, window)
        np.testing.assert_array_equal(got, numpy_scores(dwa, pose, traj, vs, ws, sim_time, dense, goal, window))
        finite += np.isfinite(got).sum()
    assert finite > 500  # most arcs were scored, not only rejected
