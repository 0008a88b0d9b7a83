"""The navigation stack on real map_server maps with default settings: random far-apart goals.

Sampling (as the review that found the failures): the largest free component of the inflated costmap
(cells a robot centre may occupy), start and goal at least 40% of that component's extent apart, a
random start yaw and goal yaw. Each goal is driven by the Navigator on a KinematicRobot.

python experiments/nav_real_maps.py [goals per map] [maps folder]   # writes experiments/results/nav_real_maps.{md,json}
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from common import save_json, save_table
from scipy import ndimage

from jaxnav.nav import INSCRIBED, GlobalPlanner, KinematicRobot, Navigator, OccupancyGrid, inflate
from jaxnav.nav.maps import gapped_office

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED_MAPS = os.path.join(HERE, "..", "..", "shared", "maps")


def sample_pairs(grid: OccupancyGrid, costmap, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """n (start, goal) poses in the largest free component, at least 40% of its extent apart."""
    free = (costmap.costs < INSCRIBED) & ~grid.unknown
    labels, count = ndimage.label(free, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())[1:]
    cells = np.argwhere(labels == 1 + int(np.argmax(sizes)))
    xy = grid.cell_to_world(cells)
    extent = float(np.linalg.norm(xy.max(0) - xy.min(0)))
    rng = np.random.default_rng(seed)
    pairs = []
    while len(pairs) < n:
        a, b = xy[rng.integers(len(xy))], xy[rng.integers(len(xy))]
        if np.linalg.norm(a - b) >= 0.4 * extent:
            pairs.append((np.array([*a, rng.uniform(-np.pi, np.pi)]), np.array([*b, rng.uniform(-np.pi, np.pi)])))
    return pairs


def run_map(path: str, n: int, seed: int = 0, grid: OccupancyGrid | None = None, name: str = "") -> dict:
    """n far-apart goals on the map at `path` (or on a generated `grid` called `name`)."""
    grid = grid or OccupancyGrid.from_yaml(path)
    costmap = inflate(grid)
    navigator = Navigator()
    planner = GlobalPlanner(costmap)
    rows = []
    for start, goal in sample_pairs(grid, costmap, n, seed):
        t0 = time.perf_counter()
        planner.plan(start, goal)
        plan_ms = 1e3 * (time.perf_counter() - t0)
        robot = KinematicRobot(costmap, start)
        t0 = time.perf_counter()
        result = navigator.navigate(robot, goal)
        rows.append(
            {
                "start": start.round(3).tolist(),
                "goal": goal.round(3).tolist(),
                "reached": result.reached,
                "reason": result.reason,
                "collisions": result.collisions,
                "sim_time": result.time,
                "wall_time": time.perf_counter() - t0,
                "plan_ms": plan_ms,
                "recoveries": result.recoveries,
                "message": result.message,
            }
        )
    return {
        "map": name or os.path.basename(os.path.dirname(os.path.abspath(path))),
        "shape": list(grid.shape),
        "resolution": grid.resolution,
        "goals": n,
        "reached": sum(r["reached"] for r in rows),
        "collisions": sum(r["collisions"] for r in rows),
        "realtime_factor": sum(r["sim_time"] for r in rows) / sum(r["wall_time"] for r in rows),
        "plan_ms_median": float(np.median([r["plan_ms"] for r in rows])),
        "plan_ms_max": float(np.max([r["plan_ms"] for r in rows])),
        "failures": [r for r in rows if not r["reached"]],
        "rows": rows,
    }


def large_window(path: str) -> tuple[OccupancyGrid, tuple[int, int]]:
    """The target's size: a 30 x 51 m window of the SLAM map (the one with the most free cells among a
    few) resampled from 0.1 m to 0.03 m cells (nearest), 1700 x 1000 cells; and the window's corner."""
    big = OccupancyGrid.from_yaml(path)
    h, w = 510, 300  # cells at 0.1 m: 51 x 30 m
    windows = [(r, c) for r in range(0, big.shape[0] - h, 150) for c in range(0, big.shape[1] - w, 150)]
    r, c = max(windows, key=lambda rc: int((big.data[rc[0] : rc[0] + h, rc[1] : rc[1] + w] == 0).sum()))
    data = np.repeat(np.repeat(big.data[r : r + h, c : c + w], 10, axis=0), 10, axis=1)[::3, ::3]
    return OccupancyGrid(data[:1700, :1000], 0.03), (r, c)


def plan_timing(path: str, n: int = 20, seed: int = 0) -> dict:
    """Plans on large_window(path) between n far-apart pairs."""
    grid, (r, c) = large_window(path)
    costmap = inflate(grid)
    planner = GlobalPlanner(costmap)
    planner.plan(*sample_pairs(grid, costmap, 1, seed + 1)[0])  # compiles the searches once
    times = []
    for start, goal in sample_pairs(grid, costmap, n, seed):
        t0 = time.perf_counter()
        plan = planner.plan(start, goal)
        times.append(1e3 * (time.perf_counter() - t0))
        assert plan.ok, plan.message
    return {"map": os.path.basename(os.path.dirname(path)), "shape": list(grid.shape), "window": [r, c], "ms": times}


def table(results: list[dict]) -> str:
    lines = [
        "| map | cells | goals reached | collisions | real-time factor | plan ms (median / max) |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['map']} | {r['shape'][0]}x{r['shape'][1]} at {r['resolution']} m | {r['reached']}/{r['goals']} "
            f"| {r['collisions']} | {r['realtime_factor']:.0f}x | {r['plan_ms_median']:.0f} / {r['plan_ms_max']:.0f} |"
        )
    return "\n".join(lines)


def main(n: int = 20, folder: str = SHARED_MAPS) -> None:
    maps = sorted(
        os.path.join(folder, d, y)
        for d in os.listdir(folder)
        if os.path.isdir(os.path.join(folder, d))
        for y in os.listdir(os.path.join(folder, d))
        if y.endswith(".yaml")
    )
    results = []
    for path in maps:
        results.append(run_map(path, n))
        r = results[-1]
        print(f"{r['map']}: {r['reached']}/{n} reached, {r['collisions']} collisions, "
              f"{[f['reason'] for f in r['failures']]}", flush=True)  # fmt: skip
    # A generated floor at a real office map's resolution: doorways 5-10 cells wide and wall gaps of 2-4
    # cells, some passable to the planner but too tight for the controller.
    results.append(run_map("", n, grid=gapped_office(), name="generated gapped_office()"))
    text = table(results)
    slam = next((p for p in maps if "ucsd" in p), None)
    if slam:
        timing = plan_timing(slam)
        ms = np.array(timing["ms"])
        text += (
            f"\n\nPlans on a {timing['shape'][0]}x{timing['shape'][1]} map at 0.03 m (a 51 x 30 m window of "
            f"{timing['map']} resampled to 0.03 m, {len(ms)} far-apart pairs): "
            f"{ms.min():.0f} / {np.median(ms):.0f} / {ms.max():.0f} ms (min / median / max)"
        )
        results.append({"plan_timing": timing})
    save_json("nav_real_maps", results)
    title = f"# Navigation on real maps ({n} random far-apart goals a map, default settings)"
    save_table("nav_real_maps", [title, "", text])


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20, *sys.argv[2:3])
