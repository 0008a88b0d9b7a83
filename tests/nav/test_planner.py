import numpy as np
import pytest

from jaxnav.nav import CostmapConfig, GlobalPlanner, OccupancyGrid, PlannerConfig, PlanStatus, astar_search, inflate
from jaxnav.nav.maps import office_map
from jaxnav.nav.search import path_cost

RES = 0.05


def two_rooms(door=True):
    data = np.zeros((60, 100), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[:, 50] = 100
    if door:
        data[25:35, 50] = 0
    return OccupancyGrid(data, RES, (0.0, 0.0, 0.0))


def planner(grid, **kw):
    return GlobalPlanner(inflate(grid, CostmapConfig(inscribed_radius=0.1, inflation_radius=0.3)), PlannerConfig(**kw))


def test_plan_through_the_door_is_valid_and_ends_at_the_goal():
    p = planner(two_rooms())
    plan = p.plan((0.5, 0.5, 0.0), (4.5, 2.5, 1.0))
    assert plan.ok and not plan.snapped
    np.testing.assert_allclose(plan.poses[0, :2], [0.5, 0.5])
    np.testing.assert_allclose(plan.poses[-1], [4.5, 2.5, 1.0])
    dense = np.concatenate(
        [np.linspace(a, b, 20) for a, b in zip(plan.poses[:-1, :2], plan.poses[1:, :2], strict=True)]
    )
    cells = p.grid.world_to_cell(dense)
    assert p.passable[cells[:, 0], cells[:, 1]].all()
    assert plan.length == pytest.approx(np.linalg.norm(np.diff(plan.poses[:, :2], axis=0), axis=1).sum())


def test_each_failure_has_its_status():
    p = planner(two_rooms(door=False))
    assert p.plan((0.5, 0.5), (4.0, 1.0)).status == PlanStatus.UNREACHABLE
    assert p.plan((0.5, 0.5), (9.0, 1.0)).status == PlanStatus.OUTSIDE_MAP
    assert p.plan((-1.0, 0.5), (1.0, 1.0)).status == PlanStatus.OUTSIDE_MAP
    assert p.plan((2.525, 1.0), (1.0, 1.0)).status == PlanStatus.START_BLOCKED  # on the wall
    blocked = planner(two_rooms(), goal_tolerance=0.05).plan((0.5, 0.5), (2.525, 0.5))
    assert blocked.status == PlanStatus.GOAL_BLOCKED and "blocked" in blocked.message
    for failed in (blocked, p.plan((0.5, 0.5), (4.0, 1.0))):
        assert not failed.ok and len(failed.poses) == 0 and failed.message


def test_blocked_goal_snaps_to_the_nearest_reachable_cell_within_tolerance():
    p = planner(two_rooms(), goal_tolerance=0.3)
    plan = p.plan((0.5, 0.5), (2.525, 0.5))  # on the dividing wall
    assert plan.ok and plan.snapped
    end = np.asarray(plan.goal)
    assert np.linalg.norm(end - [2.525, 0.5]) <= 0.3
    assert end[0] < 2.5  # on the start's side of the wall
    cell = p.grid.world_to_cell(end)
    assert p.passable[cell[0], cell[1]]
    # An unreachable goal in the other room snaps only if a reachable cell is within tolerance.
    walled = planner(two_rooms(door=False), goal_tolerance=0.3)
    near = walled.plan((0.5, 0.5), (2.65, 1.0))
    assert near.ok and near.snapped and near.goal[0] < 2.5
    assert walled.plan((0.5, 0.5), (4.0, 1.0)).status == PlanStatus.UNREACHABLE


def test_start_in_inscribed_space_escapes():
    p = planner(two_rooms())
    start = (2.43, 1.0)  # 0.1 m from the wall: inscribed, not lethal
    assert not p.passable[tuple(p.grid.world_to_cell(start))]
    plan = p.plan(start, (0.5, 0.5))
    assert plan.ok
    np.testing.assert_allclose(plan.poses[0, :2], start)


@pytest.mark.slow
def test_distance_field_plans_have_astar_cost_and_length():
    grid = office_map(3)
    p = GlobalPlanner(inflate(grid), PlannerConfig(smooth=False))
    rng = np.random.default_rng(0)
    free = np.argwhere(p.passable)
    goal_xy = grid.cell_to_world(free[rng.integers(len(free))])
    field = p.distance_field(goal_xy)
    assert p.distance_field(goal_xy) is field  # cached
    checked = 0
    for cell in free[rng.choice(len(free), 40, replace=False)]:
        start_xy = grid.cell_to_world(cell)
        from_field = p.plan_with_field(field, start_xy)
        searched = p.plan(start_xy, goal_xy)
        assert from_field.ok == searched.ok
        if searched.ok:
            assert from_field.cost == pytest.approx(searched.cost, rel=1e-9)
            ref = astar_search(~p.passable, tuple(cell), field.goal_cell, p.cell_cost)
            assert from_field.cost == pytest.approx(ref.cost, rel=1e-9)
            checked += 1
    assert checked > 30
    # Without cell costs the optimal cost is the length, so the metres agree too.
    flat = GlobalPlanner(inflate(grid), PlannerConfig(smooth=False, cost_weight=0.0))
    start_xy, goal_xy = (1.0, 1.0), (9.0, 4.0)
    a, b = flat.plan(start_xy, goal_xy), flat.plan_with_field(flat.distance_field(goal_xy), start_xy)
    assert a.cost == pytest.approx(b.cost, rel=1e-9)
    assert path_cost(a.cells) == pytest.approx(path_cost(b.cells), rel=1e-9)  # grid-path lengths, in cells


def test_smoothing_shortens_without_raising_the_worst_cost():
    grid = office_map(4)
    rough = GlobalPlanner(inflate(grid), PlannerConfig(smooth=False)).plan((1.0, 1.0), (9.0, 4.0))
    smooth_p = GlobalPlanner(inflate(grid), PlannerConfig(smooth=True))
    smooth = smooth_p.plan((1.0, 1.0), (9.0, 4.0))
    assert smooth.ok and rough.ok
    assert smooth.length <= rough.length + 1e-9
    assert len(smooth.poses) < len(rough.poses)

    def worst(poses):  # brute force: every segment sampled at a tenth of a cell, in world coordinates
        out = 0.0
        for a, b in zip(poses[:-1, :2], poses[1:, :2], strict=True):
            n = int(np.ceil(np.linalg.norm(b - a) / (0.1 * grid.resolution))) + 2
            cells = grid.world_to_cell(a + np.linspace(0, 1, n)[:, None] * (b - a))
            assert smooth_p.passable[cells[:, 0], cells[:, 1]].all()
            out = max(out, float(smooth_p.cell_cost[cells[:, 0], cells[:, 1]].max()))
        return out

    assert worst(smooth.poses) <= worst(rough.poses)


def test_search_limit_status():
    p = planner(two_rooms(), max_expansions=10)
    assert p.plan((0.5, 0.5), (4.5, 2.5)).status == PlanStatus.LIMIT
