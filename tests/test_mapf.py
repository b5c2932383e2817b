"""The multi-drone oracle: CBS against a brute-force joint-state search, the MAPF rules, PP."""

import numpy as np
import pytest

from dronenav_mj import mapf
from dronenav_mj.maps import GridMap, load_map, random_map


def _tiny_instances(count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    while count:
        n = int(rng.integers(2, 5))
        grid = random_map(n, float(rng.choice([0.0, 0.2])), int(rng.integers(1 << 30)))
        cells = sorted(grid.reachable_from(grid.start))
        k = int(rng.integers(2, 4))
        if len(cells) < k + 1:
            continue
        starts = [cells[i] for i in rng.choice(len(cells), k, replace=False)]
        goals = [cells[i] for i in rng.choice(len(cells), k, replace=False)]
        if any(s == g for s, g in zip(starts, goals)):
            continue
        count -= 1
        yield grid, starts, goals, bool(rng.integers(2))


def test_cbs_matches_the_joint_state_optimum_on_tiny_instances():
    solved = 0
    for grid, starts, goals, allow_wait in _tiny_instances(60):
        best = mapf.joint_optimum(grid, starts, goals, allow_wait)
        if best is None:
            continue
        plan = mapf.cbs(grid, starts, goals, allow_wait)
        mapf.check_plan(grid, starts, goals, plan.paths, allow_wait)
        assert plan.sum_of_costs == best and plan.optimal
        pp = None
        try:
            pp = mapf.prioritized(grid, starts, goals, allow_wait)
        except mapf.NoPlan:
            pass
        if pp is not None:
            mapf.check_plan(grid, starts, goals, pp.paths, allow_wait)
            assert pp.sum_of_costs >= best
        solved += 1
    assert solved >= 30


def test_a_corridor_swap_without_a_pocket_has_no_plan():
    grid = GridMap(3, frozenset({(0, 0), (1, 0), (2, 0), (0, 2), (1, 2), (2, 2)}), (0, 1), (2, 1))
    starts, goals = [(0, 1), (2, 1)], [(2, 1), (0, 1)]
    assert mapf.joint_optimum(grid, starts, goals) is None
    with pytest.raises(mapf.NoPlan):
        mapf.cbs(grid, starts, goals, max_nodes=200)
    with pytest.raises(mapf.NoPlan):
        mapf.prioritized(grid, starts, goals)


def test_no_wait_in_the_interior_hover_with_allow_wait():
    grid = GridMap(5, frozenset(), (0, 0), (4, 4))
    assert mapf.successors(grid, (2, 2)) == [(2, 3), (2, 1), (1, 2), (3, 2)]
    assert (2, 2) in mapf.successors(grid, (2, 2), allow_wait=True)
    assert (0, 3) in mapf.successors(grid, (0, 3))  # an edge cell: the off-grid move holds it


def test_corridor_swap_needs_the_side_pocket():
    # two drones swap ends of a corridor with one side cell; disappearing at the target
    # lets the first one through once the other has stepped aside
    grid = GridMap(3, frozenset({(0, 0), (2, 0), (0, 2), (2, 2)}), (0, 1), (2, 1))
    starts, goals = [(0, 1), (2, 1)], [(2, 1), (0, 1)]
    plan = mapf.cbs(grid, starts, goals)
    assert plan.sum_of_costs == mapf.joint_optimum(grid, starts, goals)
    assert mapf.first_conflict(plan.paths) is None


def test_step_conflicts_vertex_and_swap():
    assert mapf.step_conflicts([(0, 0), (2, 0)], [(1, 0), (1, 0)]) == [(0, 1, "vertex")]
    assert mapf.step_conflicts([(0, 0), (1, 0)], [(1, 0), (0, 0)]) == [(0, 1, "swap")]
    assert mapf.step_conflicts([(0, 0), (1, 0)], [(1, 0), (2, 0)]) == []  # following is fine
    assert mapf.step_conflicts([(0, 0), (1, 0)], [(1, 0), None]) == []  # gone at its goal


def test_solve_falls_back_to_prioritized_past_the_node_limit():
    grid = load_map("open10")
    starts = [(0, 4), (9, 4), (4, 0), (4, 9)]
    goals = [(9, 4), (0, 4), (4, 9), (4, 0)]
    exact = mapf.solve(grid, starts, goals)
    assert exact.optimal
    fallback = mapf.solve(grid, starts, goals, max_nodes=0)
    assert fallback.solver == "prioritized" and not fallback.optimal
    mapf.check_plan(grid, starts, goals, fallback.paths)
    assert fallback.sum_of_costs >= exact.sum_of_costs


def test_check_plan_rejects_an_interior_wait():
    grid = GridMap(4, frozenset(), (0, 0), (3, 3))
    with pytest.raises(ValueError, match="illegal step"):
        mapf.check_plan(grid, [(1, 1)], [(1, 3)], [[(1, 1), (1, 1), (1, 2), (1, 3)]])
    mapf.check_plan(grid, [(1, 1)], [(1, 3)], [[(1, 1), (1, 1), (1, 2), (1, 3)]], True)
