"""The grid-search kernels behind A*, distance fields and their descent (numba-compiled).

The graph: 8-connected cells; a diagonal step only when both orthogonal cells it passes are passable;
a step costs its length (1 or sqrt 2 cells) x (1 + cost of the cell entered). The kernels are plain
Python that numba compiles; `.py_func` runs the same code uncompiled (NUMBA_DISABLE_JIT=1 does it
globally).
"""

from __future__ import annotations

import heapq
import math

import numba
import numpy as np

DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], np.int64)
DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], np.int64)
STEP = np.array([1.0, 1.0, 1.0, 1.0, math.sqrt(2.0), math.sqrt(2.0), math.sqrt(2.0), math.sqrt(2.0)])

FOUND, EXHAUSTED, LIMIT = 0, 1, 2  # search outcomes


@numba.njit(cache=True)
def _can_step(passable, r, c, k):
    """Whether the move k from (r, c) lands on a passable cell without cutting a corner."""
    h, w = passable.shape
    nr, nc = r + DR[k], c + DC[k]
    if nr < 0 or nr >= h or nc < 0 or nc >= w or not passable[nr, nc]:
        return False
    return k < 4 or (passable[nr, c] and passable[r, nc])


@numba.njit(cache=True)
def legal_moves(passable):
    """Bit k of cell i (row-major) set when move k from it is allowed: [H*W] uint8. Built once per grid,
    it replaces the bounds, passability and corner tests of every relaxation (experiments/bench_astar_kernel.py)."""
    h, w = passable.shape
    moves = np.zeros(h * w, np.uint8)
    for r in range(h):
        for c in range(w):
            if passable[r, c]:
                m = 0
                for k in range(8):
                    if _can_step(passable, r, c, k):
                        m |= 1 << k
                moves[r * w + c] = m
    return moves


@numba.njit(cache=True)
def _distance(dr, dc, octile):
    """Euclidean, or octile (the exact 8-connected length on an empty grid), distance in cells."""
    if octile:
        a, b = abs(dr), abs(dc)
        return max(a, b) + (math.sqrt(2.0) - 1.0) * min(a, b)
    return math.sqrt(dr * dr + dc * dc)


@numba.njit(cache=True)
def new_scratch(n):
    """Buffers for many searches of one n-cell grid: g, parent, a stamp per cell, the search count."""
    return np.empty(n), np.empty(n, np.int64), np.zeros(n, np.int64), np.zeros(1, np.int64)


@numba.njit(cache=True)
def grid_search(
    passable, cost, source, target, reverse, heuristic_weight, max_expansions, octile=False, moves=None, scratch=None
):
    """Dijkstra / A* from `source`; stops at `target` when target[0] >= 0, else settles every cell.

    passable [H, W] bool, cost [H, W] float64 >= 0. With reverse=True the cost paid is that of the cell
    left, so g becomes the cost-to-go *to* source (a distance field towards a goal).
    Returns (g [H*W], parent [H*W], expansions, outcome): inf and -1 where the search did not reach.
    For callers that search one grid many times: moves, the grid's `legal_moves`; scratch, its
    `new_scratch`, whose buffers are returned unreset (g and parent hold only on the cells the search
    reached, enough to backtrack a path) instead of two fresh arrays filled cell by cell.
    """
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
def backtrack(parent, target, width):
    """Cells [N, 2] from the search source to target along parent links."""
    n = 0
    u = target
    while u >= 0:
        n += 1
        u = parent[u]
    out = np.empty((n, 2), np.int64)
    u = target
    for i in range(n - 1, -1, -1):
        out[i, 0] = u // width
        out[i, 1] = u % width
        u = parent[u]
    return out


@numba.njit(cache=True)
def descend(field, passable, cost, start):
    """Follow a cost-to-go field [H, W] downhill from start; cells [N, 2], or an empty array if stuck."""
    h, w = passable.shape
    r, c = start[0], start[1]
    rows = [r]
    cols = [c]
    while field[r, c] > 0.0:
        best = np.inf
        best_k = -1
        for k in range(8):
            if not _can_step(passable, r, c, k):
                continue
            nr, nc = r + DR[k], c + DC[k]
            total = STEP[k] * (1.0 + cost[nr, nc]) + field[nr, nc]
            if total < best:
                best = total
                best_k = k
        if best_k < 0 or len(rows) > h * w:  # stuck (no finite neighbour), or a cycle
            return np.empty((0, 2), np.int64)
        r, c = r + DR[best_k], c + DC[best_k]
        rows.append(r)
        cols.append(c)
    out = np.empty((len(rows), 2), np.int64)
    for i in range(len(rows)):
        out[i, 0] = rows[i]
        out[i, 1] = cols[i]
    return out


def path_cost(cells: np.ndarray, cost: np.ndarray | None = None) -> float:
    """The cost of a cell path [N, 2] under the step rule (its length in cells when cost is None)."""
    steps = np.linalg.norm(np.diff(cells, axis=0), axis=1)
    if cost is None:
        return float(steps.sum())
    return float(np.sum(steps * (1.0 + cost[cells[1:, 0], cells[1:, 1]])))
