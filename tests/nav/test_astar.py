import heapq
import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from jaxnav.nav import SearchGrid, astar, astar_search, search
from jaxnav.nav.search import DC, DR, FOUND, LIMIT, descend, grid_search, legal_moves, path_cost


def dijkstra_reference(blocked, start, goal, cost):
    """scipy's Dijkstra on the same 8-connected graph: the cost from start to goal."""
    return dijkstra_costs(blocked, start, cost)[goal[0] * blocked.shape[1] + goal[1]]


def dijkstra_costs(blocked, start, cost):
    """scipy's Dijkstra on the same 8-connected graph, built cell by cell: the cost to every cell [H * W]."""
    h, w = blocked.shape
    rows, cols, weights = [], [], []
    for r in range(h):
        for c in range(w):
            if blocked[r, c]:
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    nr, nc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= nr < h and 0 <= nc < w) or blocked[nr, nc]:
                        continue
                    if dr and dc and (blocked[nr, c] or blocked[r, nc]):
                        continue
                    rows.append(r * w + c)
                    cols.append(nr * w + nc)
                    weights.append(math.hypot(dr, dc) * (1.0 + cost[nr, nc]))
    graph = csr_matrix((weights, (rows, cols)), shape=(h * w, h * w))
    return dijkstra(graph, indices=start[0] * w + start[1])


def random_case(rng):
    h, w = rng.integers(5, 25, size=2)
    blocked = rng.random((h, w)) < rng.uniform(0.0, 0.45)
    free = np.argwhere(~blocked)
    if len(free) < 2:
        blocked[0, 0] = blocked[-1, -1] = False
        free = np.argwhere(~blocked)
    start, goal = (tuple(int(v) for v in free[i]) for i in rng.choice(len(free), 2, replace=False))
    return blocked, start, goal


@pytest.mark.parametrize("with_cost", [False, True])
def test_astar_matches_scipy_dijkstra_on_random_grids(with_cost):
    rng = np.random.default_rng(42 + with_cost)
    reachable = unreachable = 0
    expansions = np.zeros(2)
    for _ in range(250):
        blocked, start, goal = random_case(rng)
        cost = rng.uniform(0, 3, blocked.shape) if with_cost else np.zeros(blocked.shape)
        ref = dijkstra_reference(blocked, start, goal, cost)
        result = astar_search(blocked, start, goal, cost if with_cost else None)
        if np.isinf(ref):
            assert result.path is None and result.status == "unreachable"
            unreachable += 1
            continue
        reachable += 1
        path = result.path
        assert tuple(path[0]) == start and tuple(path[-1]) == goal
        assert not blocked[path[:, 0], path[:, 1]].any()
        steps = np.diff(path, axis=0)
        assert np.abs(steps).max() == 1 and (np.abs(steps).sum(1) > 0).all()
        diagonal = (steps != 0).all(1)
        corner = path[:-1][diagonal]
        assert not blocked[corner[:, 0] + steps[diagonal, 0], corner[:, 1]].any()  # no corner cutting
        assert not blocked[corner[:, 0], corner[:, 1] + steps[diagonal, 1]].any()
        assert path_cost(path, cost if with_cost else None) == pytest.approx(ref, rel=1e-9)
        assert result.cost == pytest.approx(ref, rel=1e-9)
        octile = astar_search(blocked, start, goal, cost if with_cost else None, heuristic="octile")
        assert octile.cost == pytest.approx(ref, rel=1e-9)
        expansions += np.array([result.expansions, octile.expansions])
    assert reachable > 50 and unreachable > 20
    assert expansions[1] < expansions[0]  # the tighter heuristic searches less, overall


@pytest.mark.slow
def test_uncompiled_kernel_agrees_with_the_compiled_one():
    rng = np.random.default_rng(7)
    for _ in range(5):
        blocked, start, goal = random_case(rng)
        cost = rng.uniform(0, 2, blocked.shape)
        args = (~blocked, cost, np.array(start), np.array(goal), False, 1.0, blocked.size)
        fast, slow = grid_search(*args), grid_search.py_func(*args)
        np.testing.assert_array_equal(fast[1], slow[1])
        np.testing.assert_allclose(fast[0], slow[0])


def heapq_astar(blocked, cost, start, goal):
    """A* in plain Python with heapq's (f, -g, cell) tuples: g [H * W] and the number of expansions."""
    h, w = blocked.shape
    g = np.full(h * w, np.inf)
    closed = np.zeros(h * w, bool)
    s, t = start[0] * w + start[1], goal[0] * w + goal[1]
    g[s] = 0.0
    heap, expansions = [(0.0, 0.0, s)], 0
    while heap:
        _, _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        expansions += 1
        if u == t:
            break
        r, c = divmod(u, w)
        for dr, dc in zip(DR, DC, strict=True):
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w) or blocked[nr, nc] or closed[nr * w + nc]:
                continue
            if dr and dc and (blocked[nr, c] or blocked[r, nc]):
                continue
            v, ng = nr * w + nc, g[u] + math.hypot(dr, dc) * (1.0 + cost[nr, nc])
            if ng < g[v]:
                g[v] = ng
                heapq.heappush(heap, (ng + math.hypot(nr - goal[0], nc - goal[1]), -ng, v))
    return g, expansions


@pytest.mark.slow
def test_the_open_list_pops_in_heapqs_order_and_grows_past_its_first_capacity(monkeypatch):
    """The flat-array heap expands exactly what a heapq A* expands (same count, same g), compiled and,
    with a first capacity of 2 so that it doubles many times, uncompiled. Zero costs give f many ties,
    which the deeper entry must win."""
    rng = np.random.default_rng(11)
    for i in range(8):
        blocked = rng.random((40, 60)) < 0.2
        cost = rng.uniform(0, 2, blocked.shape) if i % 2 else np.zeros(blocked.shape)
        free = np.argwhere(~blocked)
        start, goal = (free[i] for i in rng.choice(len(free), 2, replace=False))
        ref_g, ref_expansions = heapq_astar(blocked, cost, start, goal)
        args = (~blocked, cost, start, goal, False, 1.0, blocked.size)
        g, _, expansions, _ = grid_search(*args)
        assert expansions == ref_expansions
        np.testing.assert_array_equal(g, ref_g)
        monkeypatch.setattr(search, "HEAP_START", 2)
        g, _, expansions, _ = grid_search.py_func(*args)
        monkeypatch.undo()
        assert expansions == ref_expansions
        np.testing.assert_array_equal(g, ref_g)


def test_no_diagonal_through_a_corner():
    blocked = np.array([[False, True], [True, False]])
    assert astar(blocked, (0, 0), (1, 1)) is None
    blocked[0, 1] = False
    assert astar(blocked, (0, 0), (1, 1)).tolist() == [[0, 0], [0, 1], [1, 1]]


def test_bad_endpoints_and_inputs_raise():
    blocked = np.zeros((4, 4), bool)
    blocked[2, 2] = True
    with pytest.raises(ValueError, match="outside"):
        astar(blocked, (0, 0), (4, 0))
    with pytest.raises(ValueError, match="start .* blocked"):
        astar(blocked, (2, 2), (0, 0))
    with pytest.raises(ValueError, match="goal .* blocked"):
        astar(blocked, (0, 0), (2, 2))
    with pytest.raises(ValueError, match="shape"):
        astar(blocked, (0, 0), (1, 1), cost=np.zeros((3, 3)))
    with pytest.raises(ValueError, match=">= 0"):
        astar(blocked, (0, 0), (1, 1), cost=-np.ones((4, 4)))
    assert astar(blocked, (1, 1), (1, 1)).tolist() == [[1, 1]]


def test_expansion_limit_is_a_status_not_a_hang():
    blocked = np.zeros((200, 200), bool)
    result = astar_search(blocked, (0, 0), (199, 199), max_expansions=50)
    assert result.path is None and result.status == "limit" and result.expansions == 50


def test_the_heuristic_guides_the_search_to_every_goal_cell_including_the_first():
    """On an open grid A* expands far fewer cells than Dijkstra towards any goal, cell (0, 0) included
    (the search's own index 0: a goal test written `> 0` would silently turn the heuristic off there)."""
    passable, cost = np.ones((30, 30), bool), np.zeros((30, 30))
    for goal in ((0, 0), (0, 29), (29, 0), (15, 15)):
        start = np.array([29 - goal[0], 29 - goal[1]]) if goal != (15, 15) else np.array([0, 0])
        counts = []
        for weight in (1.0, 0.0):
            *_, expansions, outcome = grid_search(passable, cost, start, np.array(goal), False, weight, 900)
            assert outcome == FOUND
            counts.append(expansions)
        assert counts[0] < counts[1] / 4, (goal, counts)


def test_a_search_without_a_goal_is_dijkstra_to_every_cell():
    """No goal (-1): the whole cost field, exact for every cell, cell (0, 0) free and reachable (a search
    that mistook 'no goal' for goal index 0 would stop there)."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        blocked = rng.random((12, 15)) < 0.25
        blocked[0, 0] = False
        cost = rng.uniform(0, 2, blocked.shape)
        free = np.argwhere(~blocked)
        start = free[rng.integers(len(free))]
        g, _, _, outcome = grid_search(~blocked, cost, start, np.array([-1, -1]), False, 1.0, blocked.size)
        assert outcome == FOUND  # every reachable cell settled
        exact = dijkstra_costs(blocked, tuple(start), cost)
        np.testing.assert_allclose(g.ravel(), exact, rtol=1e-9)
        # Stopped after n expansions it has settled the n cheapest cells, as Dijkstra does (no heuristic).
        n = int(np.isfinite(exact).sum()) // 3
        g, _, _, outcome = grid_search(~blocked, cost, start, np.array([-1, -1]), False, 1.0, n)
        cheapest = np.argsort(exact)[:n]
        assert outcome == LIMIT and np.allclose(g[cheapest], exact[cheapest], rtol=1e-9)


def test_descending_from_a_cell_the_goal_cannot_reach_gives_no_path():
    """An infinite cost-to-go at the start (walled off from the goal): an empty path, not a walk."""
    passable = np.ones((10, 10), bool)
    passable[:, 5] = False  # a wall cuts the grid in two
    cost = np.zeros(passable.shape)
    field, *_ = grid_search(passable, cost, np.array([2, 8]), np.array([-1, -1]), True, 1.0, passable.size)
    field = field.reshape(passable.shape)
    assert np.isinf(field[2, 2])
    assert descend(field, passable, cost, np.array([2, 2])).shape == (0, 2)
    path = descend(field, passable, cost, np.array([9, 9]))
    assert tuple(path[0]) == (9, 9) and tuple(path[-1]) == (2, 8)


def test_legal_moves_are_the_graphs_edges():
    """Bit k of a cell: move k (search.DR, DC) stays on the grid, lands on a free cell and, if diagonal,
    passes two free cells; checked cell by cell on random grids."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        blocked, start, goal = random_case(rng)
        h, w = blocked.shape
        moves = legal_moves(~blocked)
        for r in range(h):
            for c in range(w):
                for k in range(8):
                    nr, nc = r + DR[k], c + DC[k]
                    legal = not blocked[r, c] and 0 <= nr < h and 0 <= nc < w and not blocked[nr, nc]
                    legal = legal and (k < 4 or not (blocked[nr, c] or blocked[r, nc]))
                    assert bool(moves[r * w + c] >> k & 1) == legal, (r, c, k)


def test_one_search_grid_searched_many_times_equals_fresh_searches():
    """A SearchGrid reuses its buffers from search to search (as a planner does), a stopped (limit)
    search among them: every result equals a fresh astar_search, and the cost scipy's Dijkstra."""
    rng = np.random.default_rng(11)
    blocked = rng.random((30, 40)) < 0.3
    cost = rng.uniform(0, 2, blocked.shape)
    grid = SearchGrid(blocked, cost)
    free = [tuple(int(v) for v in p) for p in np.argwhere(~blocked)]
    for i in range(30):
        start, goal = (free[j] for j in rng.choice(len(free), 2, replace=False))
        limit = 5 if i % 7 == 3 else None
        shared, fresh = grid.search(start, goal, limit), astar_search(blocked, start, goal, cost, limit)
        assert (shared.status, shared.expansions, shared.cost) == (fresh.status, fresh.expansions, fresh.cost)
        if fresh.path is not None:
            np.testing.assert_array_equal(shared.path, fresh.path)
            assert math.isclose(shared.cost, dijkstra_reference(blocked, start, goal, cost), rel_tol=1e-9)
    with pytest.raises(ValueError, match=r"goal \(30, 0\) is outside the 30x40 grid"):
        grid.search(free[0], (30, 0))
