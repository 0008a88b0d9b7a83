"""Planner speed, side by side in one run: our A* against pyastar2d (C++), scipy's Dijkstra and a
pure-Python heapq A* (PythonRobotics style); distance-field queries; a DWA control step against a
pure-Python DWA scoring the same samples.

    python experiments/bench_planners.py   # writes experiments/results/bench_planners.md

Maps: random 1-cell blocks at 20% density, start and goal in opposite corners. pyastar2d costs a
diagonal like a straight step (and may cut corners), so its path lengths are reported in metres of
our metric beside ours.
"""

import heapq
import math
import os
import platform
import time

import numpy as np
from common import median_ms, save_table
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from jaxnav.nav import DWAConfig, DWAPlanner, inflate
from jaxnav.nav.astar import astar_search
from jaxnav.nav.costmap import INSCRIBED
from jaxnav.nav.dwa import densify, local_goal, velocity_samples
from jaxnav.nav.maps import office_map, random_blocks
from jaxnav.nav.search import descend, grid_search, path_cost

SIZES = (200, 500, 1000)


def python_astar(blocked, start, goal):
    """A plain heapq A* over Python tuples (the PythonRobotics style), same graph and heuristic as ours."""
    h, w = blocked.shape
    moves = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0)] + [
        (dr, dc, math.sqrt(2)) for dr in (-1, 1) for dc in (-1, 1)
    ]
    g = {start: 0.0}
    parent = {start: None}
    heap = [(0.0, start)]
    closed = set()
    while heap:
        _, u = heapq.heappop(heap)
        if u in closed:
            continue
        closed.add(u)
        if u == goal:
            path = []
            while u is not None:
                path.append(u)
                u = parent[u]
            return path[::-1], g[goal]
        r, c = u
        for dr, dc, step in moves:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w) or blocked[nr, nc]:
                continue
            if dr and dc and (blocked[nr, c] or blocked[r, nc]):
                continue
            ng = g[u] + step
            if ng < g.get((nr, nc), math.inf):
                g[(nr, nc)] = ng
                parent[(nr, nc)] = u
                heapq.heappush(heap, (ng + math.hypot(nr - goal[0], nc - goal[1]), (nr, nc)))
    return None, math.inf


def scipy_graph(blocked):
    """The same 8-connected graph (no corner cutting) as a sparse matrix, built with NumPy."""
    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, weights = [], [], []
    for dr, dc in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]:
        src = free[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
        dst = free[max(0, dr) : h - max(0, -dr) or None, max(0, dc) : w - max(0, -dc) or None]
        ok = src & dst
        if dr and dc:
            ok &= free[max(0, dr) : h - max(0, -dr) or None, max(0, -dc) : w - max(0, dc)]
            ok &= free[max(0, -dr) : h - max(0, dr), max(0, dc) : w - max(0, -dc) or None]
        s = idx[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)][ok]
        rows.append(s)
        cols.append(s + dr * w + dc)
        weights.append(np.full(s.size, math.hypot(dr, dc)))
    return csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w))


def python_dwa(dwa: DWAPlanner, pose, velocity, path):
    """The same samples and critics, one trajectory and one time step at a time in Python."""
    cfg = dwa.config
    grid, costs = dwa.costmap.grid, dwa.costmap.costs
    dense = densify(np.asarray(path), 0.5 * grid.resolution)
    goal, nearest = local_goal(dense, np.asarray(pose[:2]), cfg.lookahead)
    window = dense[nearest : nearest + int(2 * cfg.lookahead / (0.5 * grid.resolution)) + 2].tolist()
    best, best_cost = (0.0, 0.0), math.inf
    n, pad = cfg.num_steps, cfg.footprint_padding
    for v, w in zip(*velocity_samples(*velocity, cfg), strict=True):
        x, y, th = pose
        worst = 0.0
        for k in range(1, n + 1):
            t = cfg.sim_time * k / n
            th_k = pose[2] + w * t
            if abs(w) > 1e-9:
                x = pose[0] + v / w * (math.sin(th_k) - math.sin(pose[2]))
                y = pose[1] - v / w * (math.cos(th_k) - math.cos(pose[2]))
            else:
                x, y = pose[0] + v * t * math.cos(pose[2]), pose[1] + v * t * math.sin(pose[2])
            # The cells at the corners of the footprint_padding box round the point, as DWAPlanner checks.
            r0, r1 = math.floor((y - pad) / grid.resolution), math.floor((y + pad) / grid.resolution)
            c0, c1 = math.floor((x - pad) / grid.resolution), math.floor((x + pad) / grid.resolution)
            cost = max(costs[r0, c0], costs[r0, c1], costs[r1, c0], costs[r1, c1])
            if cost >= INSCRIBED:
                worst = math.inf
                break
            worst = max(worst, float(cost))
        if math.isinf(worst):
            continue
        th = pose[2] + w * cfg.sim_time
        fx, fy = x + cfg.forward_point_distance * math.cos(th), y + cfg.forward_point_distance * math.sin(th)
        d_path = min(math.hypot(x - px, y - py) for px, py in window)
        d_front = min(math.hypot(fx - px, fy - py) for px, py in window)
        d_goal = math.hypot(x - goal[0], y - goal[1]) + math.hypot(fx - goal[0], fy - goal[1])
        total = 0.5 * cfg.path_distance_bias * (d_path + d_front) + 0.5 * cfg.goal_distance_bias * d_goal
        total += cfg.occdist_scale * worst
        if total < best_cost:
            best, best_cost = (v, w), total
    return best


def bench_grids(lines):
    import pyastar2d

    lines += [
        "| grid | ours A* (Euclidean) | ours A* (octile) | pyastar2d (C++) | scipy Dijkstra (+ graph build) "
        "| pure-Python A* | distance field: build / plan query | path length ours / pyastar2d (cells) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for size in SIZES:
        blocked = random_blocks(size, 0.2, seed=size)
        start, goal = (0, 0), (size - 1, size - 1)
        reps = 10 if size < 1000 else 5
        astar_search(blocked, start, goal)  # compile once (numba caches to disk too)
        ours = astar_search(blocked, start, goal)
        t_ours = median_ms(lambda b=blocked, s=start, g=goal: astar_search(b, s, g), reps)
        t_oct = median_ms(lambda b=blocked, s=start, g=goal: astar_search(b, s, g, heuristic="octile"), reps)
        weights = np.where(blocked, np.inf, 1.0).astype(np.float32)
        py2d = pyastar2d.astar_path(weights, start, goal, allow_diagonal=True)
        t_py2d = median_ms(
            lambda wt=weights, s=start, g=goal: pyastar2d.astar_path(wt, s, g, allow_diagonal=True), reps
        )
        t0 = time.perf_counter()
        graph = scipy_graph(blocked)
        t_build = 1e3 * (time.perf_counter() - t0)
        ref = dijkstra(graph, indices=0)[size * size - 1]
        t_dij = median_ms(lambda gr=graph: dijkstra(gr, indices=0), 3)
        t0 = time.perf_counter()
        _, py_len = python_astar(blocked, start, goal)
        t_python = 1e3 * (time.perf_counter() - t0)
        assert abs(py_len - ours.cost) < 1e-6 * ours.cost and abs(ref - ours.cost) < 1e-6 * ours.cost
        passable, zero = ~blocked, np.zeros(blocked.shape)
        field_args = (passable, zero, np.array(goal), np.array([-1, -1]), True, 0.0, blocked.size)
        grid_search(*field_args)  # compiled for a field search once
        t0 = time.perf_counter()
        field = grid_search(*field_args)[0]
        t_field = 1e3 * (time.perf_counter() - t0)
        field = field.reshape(blocked.shape)
        cells = descend(field, passable, zero, np.array(start))
        assert abs(path_cost(cells) - ours.cost) < 1e-6 * ours.cost
        start_cell = np.array(start)
        t_query = median_ms(lambda f=field, p=passable, z=zero, s=start_cell: descend(f, p, z, s), 20)
        lines.append(
            f"| {size}x{size} | {t_ours:.1f} ms | {t_oct:.1f} ms | {t_py2d:.1f} ms "
            f"| {t_dij:.1f} ms (+{t_build:.0f} ms) | {t_python:.0f} ms | {t_field:.0f} ms / {t_query:.2f} ms "
            f"| {ours.cost:.1f} / {path_cost(py2d):.1f} |"
        )


def bench_dwa(lines):
    grid = office_map(0)
    path = np.array([[1.0, 1.0], [4.0, 1.0], [4.3, 2.2], [4.3, 4.0]])
    pose, vel = (1.5, 1.0, 0.2), (0.15, 0.1)
    lines += [
        "",
        f"| DWA step on the office map {grid.shape[1]}x{grid.shape[0]} | samples x steps | ours (NumPy + numba) "
        "| pure Python | speed-up |",
        "|---|---|---|---|---|",
    ]
    for label, cfg in (
        ("ROS defaults (vx 3, vth 20)", DWAConfig()),
        ("PythonRobotics size (vx 10, vth 40)", DWAConfig(vx_samples=10, vth_samples=40)),
    ):
        dwa = DWAPlanner(inflate(grid), cfg)
        n = len(velocity_samples(*vel, cfg)[0])
        dwa.compute(pose, vel, path)
        t_np = median_ms(lambda d=dwa: d.compute(pose, vel, path), 50)
        t_py = median_ms(lambda d=dwa: python_dwa(d, pose, vel, path), 5)
        lines.append(f"| {label} | {n} x {cfg.num_steps} | {t_np:.2f} ms | {t_py:.1f} ms | {t_py / t_np:.0f}x |")


def main():
    lines = [f"CPU: {platform.machine()}, {os.cpu_count()} cores; medians", ""]
    bench_grids(lines)
    bench_dwa(lines)
    save_table("bench_planners", lines)


if __name__ == "__main__":
    main()
