"""The grid-search kernels behind A*, distance fields and their descent (numba-compiled).

The graph: 8-connected cells; a diagonal step only when both orthogonal cells it passes are passable;
a step costs its length (1 or sqrt 2 cells) x (1 + cost of the cell entered). The kernels are plain
Python that numba compiles; `.py_func` runs the same code uncompiled (NUMBA_DISABLE_JIT=1 does it
globally).
"""

from __future__ import annotations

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
def _distance(dr, dc, octile):
    """Euclidean, or octile (the exact 8-connected length on an empty grid), distance in cells."""
    if octile:
        a, b = abs(dr), abs(dc)
        return max(a, b) + (math.sqrt(2.0) - 1.0) * min(a, b)
    return math.sqrt(dr * dr + dc * dc)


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
def grid_search(passable, cost, source, target, reverse, heuristic_weight, max_expansions, octile=False):
    """Dijkstra / A* from `source`; stops at `target` when target[0] >= 0, else settles every cell.

    passable [H, W] bool, cost [H, W] float64 >= 0. With reverse=True the cost paid is that of the cell
    left, so g becomes the cost-to-go *to* source (a distance field towards a goal).
    Returns (g [H*W], parent [H*W], expansions, outcome).
    """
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
