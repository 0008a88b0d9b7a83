import math

import numpy as np

from jaxnav.nav import DWAConfig, DWAPlanner, OccupancyGrid, inflate
from jaxnav.nav.control import integrate_pose
from jaxnav.nav.dwa import rollout, velocity_samples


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
