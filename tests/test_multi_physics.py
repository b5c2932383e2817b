"""The multi-drone physics world: K quadrotors in one scene, contacts, agreement with the grid."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from test_multi_grid import CROSS

import dronenav_mj
from dronenav_mj import mapf
from dronenav_mj.maps import parse_text
from dronenav_mj.multi_rollout import (
    compare,
    plan_joint_actions,
    plan_outcome,
    random_joint,
    replay,
)


def test_one_scene_holds_every_drone():
    env = dronenav_mj.parallel_env(map=parse_text(CROSS), world="physics")
    assert env.model.nu == 12 and env.model.nq == 21
    assert env.model.body("drone_2/quadrotor").id == env.scene.drone_bodies[2]
    parallel_api_test(env, num_cycles=8)


def test_scripted_vertex_and_swap_conflicts_end_in_contact():
    grid = parse_text(CROSS)
    for world in ("grid", "physics"):
        env = dronenav_mj.parallel_env(map=grid, agents=2, world=world)
        env.reset(seed=0)
        env.step({"drone_0": 3, "drone_1": 2})
        *_, info = env.step({"drone_0": 3, "drone_1": 2})  # both into (2, 2)
        assert info["drone_0"]["collision_with"] == ["drone_1"], world
        assert info["drone_1"]["collision_with"] == ["drone_0"], world
        assert env.agents == []
    swap = parse_text("....\n....\n....\n....\nagent: 1,1 3,1\nagent: 2,1 0,1\n")
    traces = [
        replay(dronenav_mj.parallel_env(map=swap, world=w), [[3, 2]]) for w in ("grid", "physics")
    ]
    assert traces[0] == traces[1]
    assert traces[1][0]["drone_0"] == ("collision", (2, 1), ("drone_1",))


def test_cbs_plans_fly_to_every_goal_without_contact():
    cases = [dict(map=parse_text(CROSS))]
    cases += [dict(map="physics5", agents=3, scen=f"random:{s}") for s in range(2)]
    for kw in cases:
        env = dronenav_mj.parallel_env(world="physics", **kw)
        sc = env.task.scenario
        plan = mapf.cbs(sc.grid, sc.starts, sc.goals)
        flown = plan_outcome(replay(env, plan_joint_actions(env, plan)))
        assert flown["collided"] == {} and len(flown["arrived"]) == sc.agents
        assert flown["sum_of_costs"] == plan.sum_of_costs


@pytest.mark.parametrize("seed", [0, 1])
def test_grid_and_physics_agree_on_random_actions(seed):
    rng = np.random.default_rng(seed)
    kw = dict(map="physics5", agents=3, scen=f"random:{seed}")
    grid_env = dronenav_mj.parallel_env(world="grid", **kw)
    phys_env = dronenav_mj.parallel_env(world="physics", **kw)
    for _ in range(2):
        joint = random_joint(rng, 12, 3)
        a, b = replay(grid_env, joint), replay(phys_env, joint)
        assert compare(a, b) == (sum(len(s) for s in a),) * 2


def test_video_of_a_flight(tmp_path):
    from dronenav_mj.multi_video import record_flight

    env = dronenav_mj.parallel_env(map=parse_text(CROSS), agents=2, world="physics")
    out = record_flight(env, [[3, 2], [0, 0]], tmp_path / "f.gif", fps=5, size=(64, 48))
    assert out["frames"] >= 3 and (tmp_path / "f.gif").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.gif"]


def test_swapping_drones_never_reach_the_cell_a_third_drone_enters():
    # drone_0 (1,1) and drone_1 (2,1) swap; drone_2 comes down from (1,2) into (1,1):
    # the swappers meet on their edge, so drone_2 arrives in an empty cell, in both worlds
    grid = parse_text("....\n....\n....\n....\nagent: 1,1 3,1\nagent: 2,1 0,1\nagent: 1,2 1,0\n")
    traces = [
        replay(dronenav_mj.parallel_env(map=grid, world=w), [[3, 2, 1]])
        for w in ("grid", "physics")
    ]
    assert traces[0] == traces[1]
    assert traces[0][0]["drone_2"][0] == "move" and traces[0][0]["drone_0"][0] == "collision"
