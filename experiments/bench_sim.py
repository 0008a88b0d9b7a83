"""Simulator speed: LIDAR scans against a per-beam Python ray march and ir-sim's lidar2d (when
`pip install ir-sim` has been run), camera frames, state images, and simulated seconds per wall
second over whole expert episodes.

    python experiments/bench_sim.py   # writes experiments/results/bench_sim.md and two pictures
"""

import math
import os
import platform
import tempfile
import time

import numpy as np
from common import RESULTS, median_ms, save_table
from PIL import Image

from jaxnav.nav import OccupancyGrid
from jaxnav.nav.maps import random_blocks
from jaxnav.sim import lidar_scan, load_scene, make_env
from jaxnav.sim.lidar import Raycaster, beam_angles
from jaxnav.sim.world import World, sample_hidden
from jaxnav.viz.pictures import trajectory_image


def python_scan(grid, pose, n_beams=360, max_range=8.0):
    """One beam at a time, half a cell per step, in plain Python."""
    out = []
    occ, res = grid.occupied, grid.resolution
    h, w = occ.shape
    for a in beam_angles(pose[2], n_beams):
        c, s = math.cos(a), math.sin(a)
        r, hit = 0.0, math.inf
        while r < max_range:
            col, row = int((pose[0] + r * c) / res), int((pose[1] + r * s) / res)
            if not (0 <= row < h and 0 <= col < w):
                break
            if occ[row, col]:
                hit = r
                break
            r += res / 2
        out.append(hit)
    return np.array(out)


def irsim_scan(grid, pose, n_beams=360, max_range=8.0):
    """ir-sim's lidar2d on the same map (an obstacle image), timed per scan; None without ir-sim.

    ir-sim spaces its beams by angle_range / (number - 1); ours are compared on those same angles."""
    try:
        import irsim
    except ImportError:
        return None
    from PIL import Image

    folder = tempfile.mkdtemp()
    Image.fromarray(np.where(np.flipud(grid.occupied), 0, 255).astype(np.uint8)).save(os.path.join(folder, "map.png"))
    h, w = grid.shape
    world = f"""world: {{height: {h * grid.resolution}, width: {w * grid.resolution}, step_time: 0.1, offset: [0, 0],
  obstacle_map: '{os.path.join(folder, "map.png")}'}}
robot:
  - kinematics: {{name: 'diff'}}
    shape: {{name: 'circle', radius: 0.1}}
    state: [{pose[0]}, {pose[1]}, {pose[2]}]
    goal: [{pose[0]}, {pose[1]}, 0]
    sensors: [{{type: 'lidar2d', range_min: 0, range_max: {max_range}, angle_range: {2 * math.pi}, number: {n_beams}}}]
"""
    with open(os.path.join(folder, "world.yaml"), "w") as f:
        f.write(world)
    env = irsim.make(os.path.join(folder, "world.yaml"), display=False)
    lidar, state = env.robot.sensors[0], env.robot.state
    lidar.step(state)
    ms = median_ms(lambda: lidar.step(state), 10)
    scan = lidar.get_scan()
    ranges = np.where(np.asarray(scan["ranges"]) >= max_range, np.inf, np.asarray(scan["ranges"]))
    angles = pose[2] + scan["angle_min"] + np.arange(n_beams) * scan["angle_increment"]
    ours = Raycaster.from_grid(grid).cast(np.tile(pose[:2], (n_beams, 1)), angles, max_range)
    both = np.isfinite(ranges) & np.isfinite(ours)
    agree = np.mean(np.abs(np.where(both, ranges - ours, 0.0)) <= grid.resolution) if both.any() else float("nan")
    return ms, agree


def main():
    scene = load_scene("office-real")
    world = World(scene, sample_hidden(scene, np.random.default_rng(0), True, True))
    big = OccupancyGrid(np.where(random_blocks(1000, 0.02, seed=1, block=5), 100, 0).astype(np.int8), 0.05)
    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; medians",
        "",
        "| what | ours | reference | speed-up |",
        "|---|---|---|---|",
    ]
    for label, grid, pose in (
        ("office-real 160x160", world.grid, (3.0, 3.5, 0.3)),
        ("random 1000x1000", big, (25.0, 25.0, 0.3)),
    ):
        lidar_scan(grid, pose)
        ours = median_ms(lambda g=grid, p=pose: lidar_scan(g, p, 360, 8.0), 200)
        ref = median_ms(lambda g=grid, p=pose: python_scan(g, p), 5)
        lines.append(
            f"| 360-beam scan, {label} | {ours:.3f} ms | {ref:.1f} ms (Python ray march) | {ref / ours:.0f}x |"
        )
        if grid is world.grid:
            ir = irsim_scan(grid, np.asarray(pose))
            if ir is None:
                lines.append("| 360-beam scan, ir-sim | (pip install ir-sim to compare) | | |")
            else:
                lines.append(
                    f"| 360-beam scan, {label} | {ours:.3f} ms | {ir[0]:.1f} ms (ir-sim lidar2d; ranges agree within "
                    f"a cell on {ir[1]:.0%} of beams) | {ir[0] / ours:.0f}x |"
                )
    pose = scene.waypoints[1].pose
    rng = np.random.default_rng(0)
    cam = median_ms(lambda: world.camera_image(pose, rng), 50)
    state = median_ms(lambda: world.state_image(pose, rng), 50)
    lines.append(f"| camera frame 112x224 | {cam:.2f} ms ({1e3 / cam:.0f} frames/s) | | |")
    lines.append(f"| state image 224x224 (camera + scan + panel) | {state:.2f} ms | | |")

    env = make_env("office-real")
    sim_time = wall = 0.0
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        t0 = time.perf_counter()
        trajectory = [info["pose"]]
        while True:
            obs, _, terminated, truncated, info = env.step(info["expert_action"])
            if "nav" in info:
                sim_time += info["nav"]["time"]
                trajectory.extend(info["nav"]["trajectory"])
            if terminated or truncated:
                break
        wall += time.perf_counter() - t0
        if seed == 2:  # a conditional episode: fridge, outside, then a hall
            Image.fromarray(trajectory_image(env.scene, env.world.grid, np.asarray(trajectory))).save(
                os.path.join(RESULTS, "trajectory.png")
            )
            Image.fromarray(obs["image"]).save(os.path.join(RESULTS, "state_image.png"))
    lines.append(f"| whole expert episodes (10, office-real) | {sim_time / wall:.0f}x real time | | |")
    save_table("bench_sim", lines)


if __name__ == "__main__":
    main()
