"""A*'s inner loop, three ways, in one process: ours (jaxnav.nav.search.grid_search: the open list a
binary heap in three flat arrays (f, -g, cell) with stale entries skipped; each cell's legal moves a
bit mask built once per grid; buffers reused from search to search with a stamp per cell); the kernel
before it (the same, with the open list a heapq list of (f, -g, cell) tuples); and a kernel tried
earlier and not kept (an indexed binary heap with decrease-key, bounds and corner tests at every
relaxation, fresh buffers). All three settle the same cells in the same order (checked here: the
same g, parents and expansion count).

    python experiments/bench_astar_kernel.py   # writes experiments/results/bench_astar_kernel.md

On the 1700 x 1000 window of the SLAM map at 0.03 m (the navigation issue's target: a plan under
100 ms), 20 far-apart pairs: the kernel alone, and whole GlobalPlanner.plan calls. The variants
alternate call by call, 5 rounds; min / median / max over every timed call, and the slowest pair's
best round (the maximum alone moves by tens of ms between reruns on this machine).
"""

from __future__ import annotations

import heapq
import importlib
import os
import platform
import time

import numba
import numpy as np
from common import save_table
from nav_real_maps import SHARED_MAPS, large_window, sample_pairs

from jaxnav.nav import GlobalPlanner, inflate
from jaxnav.nav.search import (
    DC,
    DR,
    EXHAUSTED,
    FOUND,
    LIMIT,
    STEP,
    _can_step,
    _distance,
    grid_search,
    legal_moves,
    new_scratch,
)

ROUNDS = 5
# The module, not jaxnav.nav.astar: the package exports a function of that name, which shadows it.
ASTAR_MODULE = importlib.import_module("jaxnav.nav.astar")


@numba.njit(cache=True)
def heapq_search(
    passable, cost, source, target, reverse, heuristic_weight, max_expansions, octile=False, moves=None, scratch=None
):
    """grid_search before the flat-array heap: the open list a heapq list of (f, -g, cell) tuples."""
    if moves is None:
        moves = legal_moves(passable)
    h, w = passable.shape
    own = scratch is None
    if scratch is None:  # not `if own`: numba types the Optional argument only under an `is None` test
        scratch = new_scratch(h * w)
    g, parent, stamp, searches = scratch
    searches[0] += 1
    seen, closed = 2 * searches[0], 2 * searches[0] + 1  # this search's stamps: g and parent set; settled
    flat_cost = cost.ravel()
    offset = DR * w + DC
    s = source[0] * w + source[1]
    t = target[0] * w + target[1] if target[0] >= 0 else -1
    g[s], parent[s], stamp[s] = 0.0, -1, seen
    heap = [(0.0, 0.0, s)]
    expansions = 0
    outcome = EXHAUSTED if t >= 0 else FOUND
    while len(heap) > 0:
        _, _, u = heapq.heappop(heap)
        if stamp[u] == closed:
            continue
        stamp[u] = closed
        expansions += 1
        if u == t:
            outcome = FOUND
            break
        if expansions >= max_expansions:
            outcome = LIMIT
            break
        ur, uc = u // w, u % w
        allowed = moves[u]
        for k in range(8):
            if not (allowed >> k) & 1:
                continue
            v = u + offset[k]
            if stamp[v] == closed:
                continue
            paid = flat_cost[u] if reverse else flat_cost[v]
            ng = g[u] + STEP[k] * (1.0 + paid)
            if stamp[v] != seen or ng < g[v]:
                g[v], parent[v], stamp[v] = ng, u, seen
                f = ng
                if t >= 0:
                    f += heuristic_weight * _distance(ur + DR[k] - target[0], uc + DC[k] - target[1], octile)
                heapq.heappush(heap, (f, -ng, v))  # ties go to the deeper node
    if own:
        for i in range(h * w):
            if stamp[i] < seen:
                g[i], parent[i] = np.inf, -1
    return g, parent, expansions, outcome


@numba.njit(cache=True)
def _before(f, tie, a, b):
    """Whether cell a leaves the open list before cell b: lower f, then the deeper (tie = -g), then the
    lower index."""
    if f[a] != f[b]:
        return f[a] < f[b]
    if tie[a] != tie[b]:
        return tie[a] < tie[b]
    return a < b


@numba.njit(cache=True)
def _sift_up(heap, pos, f, tie, i):
    v = heap[i]
    while i > 0:
        parent = (i - 1) // 2
        u = heap[parent]
        if not _before(f, tie, v, u):
            break
        heap[i] = u
        pos[u] = i
        i = parent
    heap[i] = v
    pos[v] = i


@numba.njit(cache=True)
def _sift_down(heap, pos, f, tie, n, i):
    v = heap[i]
    while True:
        child = 2 * i + 1
        if child >= n:
            break
        if child + 1 < n and _before(f, tie, heap[child + 1], heap[child]):
            child += 1
        u = heap[child]
        if not _before(f, tie, u, v):
            break
        heap[i] = u
        pos[u] = i
        i = child
    heap[i] = v
    pos[v] = i


@numba.njit(cache=True)
def indexed_heap_search(
    passable, cost, source, target, reverse, heuristic_weight, max_expansions, octile=False, moves=None, scratch=None
):
    """An indexed binary heap (decrease-key) for the open list, the moves tested at every relaxation: tried."""
    h, w = passable.shape
    g = np.full(h * w, np.inf)
    parent = np.full(h * w, -1, np.int64)
    closed = np.zeros(h * w, np.bool_)
    # The open list: a binary heap of cells keyed by (f, -g, cell) with decrease-key (pos: each open
    # cell's slot, -1 when not open), so a cell is in it at most once.
    heap = np.empty(h * w, np.int64)
    pos = np.full(h * w, -1, np.int64)
    f = np.empty(h * w)
    tie = np.empty(h * w)
    s = source[0] * w + source[1]
    t = target[0] * w + target[1] if target[0] >= 0 else -1
    g[s] = 0.0
    f[s] = tie[s] = 0.0
    heap[0] = s
    pos[s] = 0
    n = 1
    expansions = 0
    while n > 0:
        u = heap[0]
        pos[u] = -1
        n -= 1
        if n > 0:
            heap[0] = heap[n]
            _sift_down(heap, pos, f, tie, n, 0)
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
                f[v] = ng
                if t >= 0:
                    f[v] += heuristic_weight * _distance(vr - target[0], vc - target[1], octile)
                tie[v] = -ng  # ties go to the deeper node
                if pos[v] < 0:
                    heap[n] = v
                    pos[v] = n
                    n += 1
                i = pos[v]
                _sift_up(heap, pos, f, tie, i)
                if pos[v] == i:  # f can round to its old value while -g grew: then v may sink
                    _sift_down(heap, pos, f, tie, n, i)
    return g, parent, expansions, EXHAUSTED if t >= 0 else FOUND


VARIANTS = {
    "flat-array heap (ours)": grid_search,
    "heapq list of tuples (before)": heapq_search,
    "indexed heap (tried)": indexed_heap_search,
}


def timed_rounds(calls) -> dict[str, list[float]]:
    """ms of each call(kernel) for each variant; the variants alternate call by call, ROUNDS times over."""
    times = {name: [] for name in VARIANTS}
    for _ in range(ROUNDS):
        for call in calls:
            for name, kernel in VARIANTS.items():
                t0 = time.perf_counter()
                call(kernel)
                times[name].append(1e3 * (time.perf_counter() - t0))
    return times


def planned_with(kernel, planner, start, goal):
    """planner.plan with `kernel` as the search behind its SearchGrid."""
    ASTAR_MODULE.grid_search = kernel
    try:
        return planner.plan(start, goal)
    finally:
        ASTAR_MODULE.grid_search = grid_search


def main() -> None:
    grid, _ = large_window(os.path.join(SHARED_MAPS, "ucsd_atkinson_1f", "ucsd_atkinson_1f_full_tuned.yaml"))
    planner = GlobalPlanner(inflate(grid))
    passable, cost, moves = planner.passable, planner.cell_cost, planner.search_grid.moves
    pairs = sample_pairs(grid, planner.costmap, 20, 0)
    cells = [(planner._cell(s[:2]), planner._cell(g[:2])) for s, g in pairs]
    scratch = new_scratch(passable.size)
    reference = grid_search(passable, cost, *cells[0], False, 1.0, passable.size, False, moves)
    for kernel in VARIANTS.values():  # compiles each, and checks it searches exactly as ours
        kernel(passable, cost, *cells[0], False, 1.0, passable.size, False, moves, scratch)
        out = kernel(passable, cost, *cells[0], False, 1.0, passable.size, False, moves)
        assert np.array_equal(out[0], reference[0]) and np.array_equal(out[1], reference[1])
        assert out[2:] == reference[2:]
        planned_with(kernel, planner, *pairs[0])
    searches = [
        lambda kernel, s=s, g=g: kernel(passable, cost, s, g, False, 1.0, passable.size, False, moves, scratch)
        for s, g in cells
    ]
    plans = [lambda kernel, s=s, g=g: planned_with(kernel, planner, s, g) for s, g in pairs]
    rows = [
        ("the search kernel alone", timed_rounds(searches)),
        ("GlobalPlanner.plan (search, endpoints, smoothing)", timed_rounds(plans)),
    ]
    lines = [
        f"CPU: {platform.machine()}, {os.cpu_count()} cores; the 1700x1000 SLAM window at 0.03 m, 20 far-apart "
        f"pairs; {ROUNDS} rounds, the variants alternating call by call",
        "",
        "| workload | kernel | min ms | median ms | max ms | slowest pair, its best of the rounds |",
        "|---|---|---|---|---|---|",
    ]
    for label, times in rows:
        for name, ms in times.items():
            per_pair = np.array(ms).reshape(ROUNDS, len(pairs))
            lines.append(
                f"| {label} | {name} | {min(ms):.1f} | {np.median(ms):.1f} | {max(ms):.1f} "
                f"| {per_pair.min(axis=0).max():.1f} |"
            )
    save_table("bench_astar_kernel", lines)


if __name__ == "__main__":
    main()
