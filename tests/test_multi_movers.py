"""Moving obstacles with several drones: planned around in space-time, pillars in both worlds."""

import numpy as np
from pettingzoo.test import parallel_api_test

import dronenav_mj
from dronenav_mj import mapf
from dronenav_mj.maps import GridMap, parse_text, random_map
from dronenav_mj.multi_rollout import (
    compare,
    plan_joint_actions,
    plan_outcome,
    random_joint,
    replay,
)
from dronenav_mj.scenarios import load_scenario

PATROL = (
    ".....\n.....\n.....\n.....\n.....\n"
    "agent: 2,0 2,4\n"
    "agent: 0,3 4,1\n"
    "mover: 0,2 1,2 2,2 3,2 4,2 3,2 2,2 1,2\n"
)
"""5×5, one mover patrolling row 2, drone 0 crossing it, drone 1 running beside it."""
UP, DOWN, LEFT, RIGHT = range(4)


def _without_movers(grid: GridMap) -> GridMap:
    return GridMap(grid.size, grid.obstacles, grid.start, grid.goal, grid.name, grid.agents)


def test_cbs_plans_around_the_mover_in_space_time_and_is_optimal():
    sc = load_scenario(parse_text(PATROL))
    plan = mapf.cbs(sc.grid, sc.starts, sc.goals)
    mapf.check_plan(sc.grid, sc.starts, sc.goals, plan.paths)
    assert plan.sum_of_costs == mapf.joint_optimum(sc.grid, sc.starts, sc.goals) == 11
    # the static map's optimum (10) meets the mover: drone 0 waits a step at its edge
    static = _without_movers(sc.grid)
    assert mapf.cbs(static, sc.starts, sc.goals).sum_of_costs == 10
    fast = mapf.cbs(static, sc.starts, sc.goals)
    try:
        mapf.check_plan(sc.grid, sc.starts, sc.goals, fast.paths)
    except ValueError as exc:
        assert "meets mover 0" in str(exc)
    else:
        raise AssertionError("the static optimum should meet the mover")
    assert mapf.prioritized(sc.grid, sc.starts, sc.goals).sum_of_costs >= plan.sum_of_costs


def test_cbs_matches_brute_force_on_random_mover_maps():
    for seed in range(4):
        grid = random_map(5, 0.15, seed, movers=1)
        sc = load_scenario(grid, f"random:{seed}", agents=2)
        plan = mapf.cbs(sc.grid, sc.starts, sc.goals)
        mapf.check_plan(sc.grid, sc.starts, sc.goals, plan.paths)
        assert plan.sum_of_costs == mapf.joint_optimum(sc.grid, sc.starts, sc.goals), seed


def test_mover_collision_is_a_pillar_collision_in_both_worlds():
    grid = parse_text(PATROL)
    joint = [[UP, LEFT], [UP, LEFT]]  # drone 0 enters (2, 2) as the mover does; drone 1 holds
    traces = [
        replay(dronenav_mj.parallel_env(map=grid, world=w), joint) for w in ("grid", "physics")
    ]
    assert traces[0] == traces[1]
    assert traces[0][1]["drone_0"] == ("collision", (2, 2), ("mover0",))
    assert traces[0][1]["drone_1"] == ("off_grid", (0, 3), ())
    env = dronenav_mj.parallel_env(map=grid, world="grid")
    env.reset(seed=0)
    env.step({"drone_0": UP, "drone_1": LEFT})
    _, reward, term, _, info = env.step({"drone_0": UP, "drone_1": LEFT})
    assert term["drone_0"] and info["drone_0"]["collision"] and reward["drone_0"] < -9


def test_cbs_plan_flies_past_the_mover_in_both_worlds():
    grid = parse_text(PATROL)
    for world in ("grid", "physics"):
        env = dronenav_mj.parallel_env(map=grid, world=world)
        sc = env.task.scenario
        plan = mapf.cbs(sc.grid, sc.starts, sc.goals)
        flown = plan_outcome(replay(env, plan_joint_actions(env, plan)))
        assert flown["collided"] == {} and len(flown["arrived"]) == 2, world
        assert flown["sum_of_costs"] == plan.sum_of_costs == 11


def test_observations_hold_the_phase_and_the_api_holds():
    grid = parse_text(PATROL)
    env = dronenav_mj.parallel_env(map=grid, world="grid", obs_mode="relative")
    obs, _ = env.reset(seed=0)
    assert env.observation_space("drone_0").shape == (8 + 1 + 3 * 3,)
    assert obs["drone_0"][8] == 0.0
    obs, *_ = env.step({"drone_0": DOWN, "drone_1": LEFT})  # both hold at their edges
    assert obs["drone_0"][8] == 1 / 8
    assert obs["drone_0"][7] == 0.0  # (3, 0) is free; the mover moved to (1, 2)
    parallel_api_test(dronenav_mj.parallel_env(map=grid, world="grid"), num_cycles=20)


def test_grid_and_physics_agree_on_random_actions_with_a_mover():
    grid = parse_text(PATROL)
    rng = np.random.default_rng(0)
    for _ in range(3):
        joint = random_joint(rng, 12, 2)
        a = replay(dronenav_mj.parallel_env(map=grid, world="grid"), joint)
        b = replay(dronenav_mj.parallel_env(map=grid, world="physics"), joint)
        agree, total = compare(a, b)
        assert agree == total
