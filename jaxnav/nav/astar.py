"""A* on an occupancy grid: 8-connected, no corner cutting, Euclidean heuristic, optional cell costs."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxnav.nav.search import EXHAUSTED, FOUND, LIMIT, backtrack, grid_search, legal_moves, new_scratch, path_cost


@dataclasses.dataclass(frozen=True)
class SearchResult:
    path: np.ndarray | None  # [N, 2] (row, col) from start to goal, None when not found
    cost: float  # the path's cost (its length in cells without a cost array); inf when not found
    expansions: int
    status: str  # "found", "unreachable" (search exhausted) or "limit" (max_expansions reached)


class SearchGrid:
    """One grid searched many times, one search at a time (a planner's costmap): checked once, with its
    legal moves, heuristic weight and search buffers built once.

    blocked [H, W] bool; cost [H, W] >= 0 makes a step cost length x (1 + cost of the cell entered)."""

    def __init__(self, blocked: np.ndarray, cost: np.ndarray | None = None):
        blocked = np.asarray(blocked, bool)
        if blocked.ndim != 2 or 0 in blocked.shape:
            raise ValueError(f"blocked must be a non-empty [H, W] array, got shape {blocked.shape}")
        free = ~blocked
        if cost is not None:
            cost = np.asarray(cost, np.float64)
            if cost.shape != blocked.shape:
                raise ValueError(f"cost has shape {cost.shape} but blocked has {blocked.shape}")
            if not np.all(np.isfinite(cost[free])) or np.any(cost[free] < 0):
                raise ValueError("cost must be finite and >= 0 on every unblocked cell")
        self.blocked, self.passable = blocked, free
        self.cost = np.zeros(blocked.shape) if cost is None else cost
        # (1 + min cost) x Euclidean distance never overestimates and stays consistent.
        self.heuristic_weight = 1.0 + (float(self.cost[free].min()) if free.any() else 0.0)
        self.moves = legal_moves(free)
        self.scratch = new_scratch(blocked.size)

    def cell(self, name: str, p: tuple[int, int]) -> np.ndarray:
        """p as a (row, col) array; an error naming `name` if it is off the grid or blocked."""
        h, w = self.blocked.shape
        r, c = (int(v) for v in p)
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"{name} {tuple(p)} is outside the {h}x{w} grid")
        if self.blocked[r, c]:
            raise ValueError(f"{name} {tuple(p)} is a blocked cell")
        return np.array([r, c], np.int64)

    def search(
        self,
        start: tuple[int, int],
        goal: tuple[int, int],
        max_expansions: int | None = None,
        heuristic: str = "euclidean",
    ) -> SearchResult:
        """A* from start to goal, (row, col) each; see astar_search."""
        if heuristic not in ("euclidean", "octile"):
            raise ValueError(f"heuristic must be 'euclidean' or 'octile', got {heuristic!r}")
        source, target = self.cell("start", start), self.cell("goal", goal)
        limit = self.blocked.size if max_expansions is None else int(max_expansions)
        _, parent, expansions, outcome = grid_search(
            self.passable, self.cost, source, target, False, self.heuristic_weight, max(limit, 1),
            heuristic == "octile", self.moves, self.scratch,
        )  # fmt: skip
        if outcome != FOUND:
            return SearchResult(None, np.inf, int(expansions), {EXHAUSTED: "unreachable", LIMIT: "limit"}[outcome])
        w = self.blocked.shape[1]
        path = backtrack(parent, target[0] * w + target[1], w)
        return SearchResult(path, path_cost(path, self.cost), int(expansions), "found")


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
    grids, so it expands fewer cells for the same optimal path. To search one grid many times, build its
    SearchGrid once.
    """
    return SearchGrid(blocked, cost).search(start, goal, max_expansions, heuristic)


def astar(
    blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int], cost: np.ndarray | None = None
) -> np.ndarray | None:
    """Cells [N, 2] from start to goal (both (row, col)), or None when the goal cannot be reached.

    blocked [H, W] bool; cost [H, W] >= 0 makes a step cost length x (1 + cost of the cell entered).
    Raises ValueError for an endpoint outside the grid or on a blocked cell.
    """
    return astar_search(blocked, start, goal, cost).path
