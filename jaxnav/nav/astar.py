"""A* on an occupancy grid: 8-connected, no corner cutting, Euclidean heuristic, optional cell costs."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxnav.nav.search import EXHAUSTED, FOUND, LIMIT, backtrack, grid_search, path_cost


@dataclasses.dataclass(frozen=True)
class SearchResult:
    path: np.ndarray | None  # [N, 2] (row, col) from start to goal, None when not found
    cost: float  # the path's cost (its length in cells without a cost array); inf when not found
    expansions: int
    status: str  # "found", "unreachable" (search exhausted) or "limit" (max_expansions reached)


def _check_inputs(blocked: np.ndarray, cost: np.ndarray | None, points: dict[str, tuple[int, int]]):
    blocked = np.asarray(blocked, bool)
    if blocked.ndim != 2 or 0 in blocked.shape:
        raise ValueError(f"blocked must be a non-empty [H, W] array, got shape {blocked.shape}")
    if cost is not None:
        cost = np.asarray(cost, np.float64)
        if cost.shape != blocked.shape:
            raise ValueError(f"cost has shape {cost.shape} but blocked has {blocked.shape}")
        if not np.all(np.isfinite(cost[~blocked])) or np.any(cost[~blocked] < 0):
            raise ValueError("cost must be finite and >= 0 on every unblocked cell")
    h, w = blocked.shape
    cells = {}
    for name, p in points.items():
        r, c = (int(v) for v in p)
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"{name} {tuple(p)} is outside the {h}x{w} grid")
        if blocked[r, c]:
            raise ValueError(f"{name} {tuple(p)} is a blocked cell")
        cells[name] = np.array([r, c], np.int64)
    return blocked, cost, cells


def astar_search(
    blocked: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    cost: np.ndarray | None = None,
    max_expansions: int | None = None,
    heuristic: str = "euclidean",
) -> SearchResult:
    """A* with its bookkeeping; never expands more than max_expansions cells (default: all of them).

    heuristic: "euclidean" (the default) or "octile", which is also admissible and tighter on 8-connected
    grids, so it expands fewer cells for the same optimal path.
    """
    if heuristic not in ("euclidean", "octile"):
        raise ValueError(f"heuristic must be 'euclidean' or 'octile', got {heuristic!r}")
    blocked, cost, cells = _check_inputs(blocked, cost, {"start": start, "goal": goal})
    cost_arr = np.zeros(blocked.shape) if cost is None else cost
    # (1 + min cost) x Euclidean distance never overestimates and stays consistent.
    weight = 1.0 + (float(cost_arr[~blocked].min()) if cost is not None else 0.0)
    limit = blocked.size if max_expansions is None else int(max_expansions)
    g, parent, expansions, outcome = grid_search(
        ~blocked, cost_arr, cells["start"], cells["goal"], False, weight, max(limit, 1), heuristic == "octile"
    )
    if outcome != FOUND:
        return SearchResult(None, np.inf, int(expansions), {EXHAUSTED: "unreachable", LIMIT: "limit"}[outcome])
    w = blocked.shape[1]
    path = backtrack(parent, cells["goal"][0] * w + cells["goal"][1], w)
    return SearchResult(path, path_cost(path, cost), int(expansions), "found")


def astar(
    blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int], cost: np.ndarray | None = None
) -> np.ndarray | None:
    """Cells [N, 2] from start to goal (both (row, col)), or None when the goal cannot be reached.

    blocked [H, W] bool; cost [H, W] >= 0 makes a step cost length x (1 + cost of the cell entered).
    Raises ValueError for an endpoint outside the grid or on a blocked cell.
    """
    return astar_search(blocked, start, goal, cost).path
