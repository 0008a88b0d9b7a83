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

FOUND, EXHAUSTED, LIMIT, ROOM = 0, 1, 2, 3  # search outcomes (ROOM: the open list must grow first)
HEAP_START = 1024  # the open list's first capacity; it doubles when full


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


@numba.njit(cache=True, inline="always")
def _precedes(fa, ta, va, fb, tb, vb):
    """Whether open-list entry a leaves before entry b: lower f, then lower tie, then lower cell (the
    order of heapq's (f, tie, cell) tuples)."""
    if fa != fb:
        return fa < fb
    if ta != tb:
        return ta < tb
    return va < vb


@numba.njit(cache=True)
def _heap_push(hf, ht, hv, n, f, tie, v):
    """Put (f, tie, v) into the binary heap of n entries kept in hf, ht, hv, which have room for it."""
    i = n
    while i > 0:
        p = (i - 1) // 2
        if not _precedes(f, tie, v, hf[p], ht[p], hv[p]):
            break
        hf[i], ht[i], hv[i] = hf[p], ht[p], hv[p]
        i = p
    hf[i], ht[i], hv[i] = f, tie, v


@numba.njit(cache=True)
def _heap_pop(hf, ht, hv, n):
    """The cell of the first of the heap's n entries, removed (the last entry sinks from the root)."""
    top = hv[0]
    n -= 1
    f, tie, v = hf[n], ht[n], hv[n]
    i = 0
    while 2 * i + 1 < n:
        c = 2 * i + 1
        if c + 1 < n and _precedes(hf[c + 1], ht[c + 1], hv[c + 1], hf[c], ht[c], hv[c]):
            c += 1
        if not _precedes(hf[c], ht[c], hv[c], f, tie, v):
            break
        hf[i], ht[i], hv[i] = hf[c], ht[c], hv[c]
        i = c
    hf[i], ht[i], hv[i] = f, tie, v
    return top


@numba.njit(cache=True)
def _doubled(a):
    """a copied into an array twice its length."""
    out = np.empty(2 * len(a), a.dtype)
    out[: len(a)] = a
    return out


@numba.njit(cache=True)
def _expand(moves, flat_cost, width, g, parent, stamp, seen, closed, target, reverse, heuristic_weight, octile,
            max_expansions, hf, ht, hv, n, expansions):  # fmt: skip
    """grid_search's loop over the open list (the heap's n entries in hf, ht, hv), from where a previous
    call left it. Returns (n, expansions, outcome), the outcome ROOM when the heap may not hold the next
    expansion's pushes: the arrays are then grown outside this loop, which runs several times slower
    when its arrays may be rebound."""
    offset = DR * width + DC
    t = target[0] * width + target[1] if target[0] >= 0 else -1
    while n > 0:
        if n + 8 > len(hv):
            return n, expansions, ROOM
        u = _heap_pop(hf, ht, hv, n)
        n -= 1
        if stamp[u] == closed:
            continue
        stamp[u] = closed
        expansions += 1
        if u == t:
            return n, expansions, FOUND
        if expansions >= max_expansions:
            return n, expansions, LIMIT
        ur, uc = u // width, u % width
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
                _heap_push(hf, ht, hv, n, f, -ng, v)  # ties go to the deeper node
                n += 1
    return n, expansions, EXHAUSTED if t >= 0 else FOUND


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
    The open list is a binary heap in three flat arrays (f, -g, cell), stale entries skipped when
    popped: faster than heapq's list of tuples, in the same order (experiments/bench_astar_kernel.py).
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
    s = source[0] * w + source[1]
    g[s], parent[s], stamp[s] = 0.0, -1, seen
    hf, ht, hv = np.empty(HEAP_START), np.empty(HEAP_START), np.empty(HEAP_START, np.int64)
    hf[0], ht[0], hv[0] = 0.0, 0.0, s
    n, expansions, outcome = 1, 0, ROOM
    while outcome == ROOM:
        if n + 8 > len(hv):
            hf, ht, hv = _doubled(hf), _doubled(ht), _doubled(hv)
        n, expansions, outcome = _expand(
            moves, cost.ravel(), w, g, parent, stamp, seen, closed, target, reverse, heuristic_weight, octile,
            max_expansions, hf, ht, hv, n, expansions,
        )  # fmt: skip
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
