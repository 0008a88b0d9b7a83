"""A*'s open list: the indexed binary heap with decrease-key (jaxnav.nav.search.grid_search) against
the lazy heapq list it replaced (each improvement pushed as a new (f, -g, cell) tuple, stale entries
skipped when popped), which is kept below as the reference. Both expand the same cells in the same
order (checked here: the same g, parents and expansion count).

    python experiments/bench_open_list.py   # writes experiments/results/bench_open_list.md

Two workloads: whole GlobalPlanner.plan calls on the 1700 x 1000 window of the SLAM map at 0.03 m
(the navigation issue's target: under 100 ms), 20 far-apart pairs; and A* alone on random 1000 x 1000
grids (bench_planners' setting). The variants alternate call by call, 5 rounds; min / median / max over
every timed call.
"""

from __future__ import annotations

import heapq
import os
import platform
import time

import numba
import numpy as np
from common import save_table
from nav_real_maps import SHARED_MAPS, large_window, sample_pairs

import jaxnav.nav.astar
from jaxnav.nav import GlobalPlanner, inflate
from jaxnav.nav.astar import astar_search
from jaxnav.nav.maps import random_blocks
from jaxnav.nav.search import DC, DR, EXHAUSTED, FOUND, LIMIT, STEP, _can_step, _distance, grid_search

ROUNDS = 5


@numba.njit(cache=True)
def lazy_heapq_search(passable, cost, source, target, reverse, heuristic_weight, max_expansions, octile=False):
    """grid_search as it was: a heapq list of (f, -g, cell) tuples, duplicates skipped when popped."""
    h, w = passable.shape
    g = np.full(h * w, np.inf)
    parent = np.full(h * w, -1, np.int64)
    closed = np.zeros(h * w, np.bool_)
    s = source[0] * w + source[1]
    t = target[0] * w + target[1] if target[0] >= 0 else -1
    g[s] = 0.0
    heap = [(0.0, 0.0, s)]
    expansions = 0
    while len(heap) > 0:
        _, _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        expansions += 1
        if u == t:
            return g, parent, expansions, FOUND
        if expansions >= max_expansions:
            return g, parent, expansions, LIMIT
        ur, uc = u // w, u % w
        for k in range(8):
            if not _can_step(passable, ur, uc, k):
                continue
            vr, vc = ur + DR[k], uc + DC[k]
            v = vr * w + vc
            if closed[v]:
                continue
            paid = cost[ur, uc] if reverse else cost[vr, vc]
            ng = g[u] + STEP[k] * (1.0 + paid)
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                f = ng
                if t >= 0:
                    f += heuristic_weight * _distance(vr - target[0], vc - target[1], octile)
                heapq.heappush(heap, (f, -ng, v))
    return g, parent, expansions, EXHAUSTED if t >= 0 else FOUND


VARIANTS = {"indexed heap (ours)": grid_search, "lazy heapq (before)": lazy_heapq_search}


def timed_rounds(calls) -> dict[str, list[float]]:
    """ms of each call of each variant; the variants alternate call by call, ROUNDS times over."""
    times = {name: [] for name in VARIANTS}
    for _ in range(ROUNDS):
        for call in calls:
            for name, kernel in VARIANTS.items():
                jaxnav.nav.astar.grid_search = kernel  # what GlobalPlanner.plan -> astar_search calls
                t0 = time.perf_counter()
                call()
                times[name].append(1e3 * (time.perf_counter() - t0))
    jaxnav.nav.astar.grid_search = grid_search
    return times


def check_same_search(passable, cost, source, target) -> None:
    a = grid_search(passable, cost, source, target, False, 1.0, passable.size)
    b = lazy_heapq_search(passable, cost, source, target, False, 1.0, passable.size)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2:] == b[2:]


def main() -> None:
    rows = []
    grid, _ = large_window(os.path.join(SHARED_MAPS, "ucsd_atkinson_1f", "map.yaml"))
    planner = GlobalPlanner(inflate(grid))
    pairs = sample_pairs(grid, planner.costmap, 20, 0)
    for kernel in VARIANTS.values():  # compile both before timing
        jaxnav.nav.astar.grid_search = kernel
        planner.plan(*pairs[0])
    start = planner._cell(pairs[0][0][:2])
    goal = planner._cell(pairs[0][1][:2])
    check_same_search(planner.passable, planner.cell_cost, start, goal)
    calls = [lambda s=s, g=g: planner.plan(s, g) for s, g in pairs]
    rows.append(("GlobalPlanner.plan, SLAM window 1700x1000 at 0.03 m, 20 far-apart pairs", timed_rounds(calls)))

    grids = [random_blocks(1000, 0.2, seed=seed) for seed in range(3)]
    far = ((0, 0), (999, 999))
    check_same_search(~grids[0], np.zeros(grids[0].shape), np.array(far[0]), np.array(far[1]))
    calls = [lambda b=b: astar_search(b, *far) for b in grids]
    rows.append(("astar_search, random blocks 1000x1000 (20%), corner to corner, 3 grids", timed_rounds(calls)))

    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; {ROUNDS} rounds, variants alternating call by call",
        "",
        "| workload | open list | min ms | median ms | max ms |",
        "|---|---|---|---|---|",
    ]
    for label, times in rows:
        for name, ms in times.items():
            lines.append(f"| {label} | {name} | {min(ms):.1f} | {np.median(ms):.1f} | {max(ms):.1f} |")
    save_table("bench_open_list", lines)


if __name__ == "__main__":
    main()
