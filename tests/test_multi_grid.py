"""The multi-drone grid world: PettingZoo API, MAPF conflicts, observations, the vector form."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import dronenav_mj
from dronenav_mj import mapf
from dronenav_mj.envs import GridNavEnv
from dronenav_mj.envs.multi_grid import MultiGridVectorEnv
from dronenav_mj.maps import parse_text

CROSS = """\
.....
.#.#.
.....
.#.#.
.....
agent: 0,2 4,2
agent: 4,2 0,2
agent: 2,0 2,4
"""


@pytest.mark.parametrize("obs_mode", ["paper", "relative", "patch"])
def test_parallel_api(obs_mode):
    env = dronenav_mj.parallel_env(map="open10", agents=3, scen="random", obs_mode=obs_mode)
    parallel_api_test(env, num_cycles=100)
    assert env.possible_agents == ["drone_0", "drone_1", "drone_2"]


def _fly(env, joint):
    out = []
    for step in joint:
        out.append(env.step({a: step[int(a.split("_")[1])] for a in env.agents}))
    return out


def test_vertex_and_swap_conflicts_are_collisions_for_both():
    env = dronenav_mj.parallel_env(map=parse_text(CROSS), agents=2)
    env.reset(seed=0)
    _fly(env, [(3, 2)])  # (1,2) and (3,2)
    obs, rew, term, trunc, info = _fly(env, [(3, 2)])[0]  # both into (2,2): vertex
    assert term == {"drone_0": True, "drone_1": True} and rew["drone_0"] == -10.0
    assert info["drone_0"]["collision_with"] == ["drone_1"] and env.agents == []
    grid = parse_text("....\n....\n....\n....\nagent: 0,0 3,0\nagent: 1,0 0,0\n")
    env = dronenav_mj.parallel_env(map=grid)
    env.reset()
    _, rew, term, _, info = _fly(env, [(3, 2)])[0]  # (0,0) <-> (1,0): swap
    assert term["drone_0"] and term["drone_1"] and info["drone_1"]["collision_with"] == ["drone_0"]


def test_following_a_drone_is_no_conflict_and_a_pillar_is_nobody_elses():
    grid = parse_text("....\n....\n.#..\n....\nagent: 0,0 3,0\nagent: 1,0 3,3\n")
    env = dronenav_mj.parallel_env(map=grid)
    env.reset()
    _, rew, term, _, info = _fly(env, [(3, 3)])[0]  # drone_0 follows drone_1 east
    assert not any(term.values()) and info["drone_0"]["cell"] == (1, 0)
    _, rew, term, _, info = _fly(env, [(0, 0)])[0]  # drone_0 up into the pillar (1,1)
    assert term == {"drone_0": True, "drone_1": False}
    assert info["drone_0"]["collision_with"] == ["pillar"]


@pytest.mark.parametrize("allow_wait", [False, True])
def test_cbs_plans_reach_every_goal_in_the_grid(allow_wait):
    for seed in range(3):
        env = dronenav_mj.parallel_env(
            map="paper10", agents=4, scen=f"random:{seed}", allow_wait=allow_wait
        )
        sc = env.task.scenario
        plan = mapf.cbs(sc.grid, sc.starts, sc.goals, allow_wait)
        actions = [mapf.path_actions(sc.grid, p, allow_wait) for p in plan.paths]
        env.reset(seed=seed)
        arrived = {}
        for t in range(plan.makespan):
            joint = {a: actions[i][t] for i, a in enumerate(env.possible_agents) if a in env.agents}
            _, rew, term, _, info = env.step(joint)
            for a in term:
                assert info[a]["collision_with"] == []
                if term[a]:
                    assert info[a]["is_success"] and rew[a] == 10.0
                    arrived[a] = t + 1
        assert env.agents == []
        assert sum(arrived.values()) == plan.sum_of_costs


def test_one_drone_is_the_single_drone_world():
    for mode in ("paper", "relative", "patch"):
        multi = dronenav_mj.parallel_env(map="paper10", agents=1, obs_mode=mode, nearest=0)
        single = GridNavEnv("paper10", obs_mode=mode)
        o_m, _ = multi.reset(seed=1)
        o_s, _ = single.reset(seed=1)
        if mode != "patch":
            np.testing.assert_array_equal(o_m["drone_0"], o_s)
        rng = np.random.default_rng(0)
        while multi.agents:
            a = int(rng.integers(4))
            o_m, r_m, t_m, tr_m, _ = multi.step({"drone_0": a})
            o_s, r_s, t_s, tr_s, _ = single.step(a)
            assert (r_m["drone_0"], t_m["drone_0"], tr_m["drone_0"]) == (r_s, t_s, tr_s)
            assert np.array_equal(o_m["drone_0"][: o_s.size], o_s)


def test_observations_see_the_other_drones():
    grid = parse_text(".....\n.....\n.....\n.....\n.....\nagent: 1,1 4,4\nagent: 2,1 0,4\n")
    paper = dronenav_mj.parallel_env(map=grid)
    obs, _ = paper.reset()
    assert obs["drone_0"][3] == 1.0  # a drone next door: the paper's obstacle bit
    rel = dronenav_mj.parallel_env(map=grid, obs_mode="relative", nearest=2)
    obs, _ = rel.reset()
    np.testing.assert_allclose(obs["drone_0"][8:], [0.25, 0.0, 1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(obs["drone_1"][8:11], [-0.25, 0.0, 1.0])
    patch = dronenav_mj.parallel_env(map=grid, obs_mode="patch", patch_size=3)
    obs, _ = patch.reset()
    drones = obs["drone_0"][8 + 9 :].reshape(3, 3)  # rows north to south, x west to east
    assert drones[1, 2] == 1.0 and drones.sum() == 1.0


def test_vector_form_matches_the_parallel_env_and_autoresets():
    kwargs = dict(map="paper10", agents=3, scen="random:5", obs_mode="relative")
    vec = MultiGridVectorEnv(3, **kwargs)
    env = dronenav_mj.parallel_env(**kwargs)
    obs_v = vec.reset(seed=0)
    obs_p, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs_v[1, 2], obs_p["drone_2"])
    rng = np.random.default_rng(1)
    while env.agents:
        joint = rng.integers(0, 4, size=(3, 3))
        live = {a: joint[1, i] for i, a in enumerate(env.possible_agents) if a in env.agents}
        obs_p, rew_p, term_p, _, _ = env.step(live)
        obs_v, rew_v, term_v, _, info = vec.step(joint)
        for i, a in enumerate(env.possible_agents):
            assert info["stepped"][1, i] == (a in rew_p)
            if a in rew_p:
                assert (rew_v[1, i], term_v[1, i]) == (rew_p[a], term_p[a])
                np.testing.assert_array_equal(obs_v[1, i], obs_p[a])
    obs_v, *_, info = vec.step(rng.integers(0, 4, size=(3, 3)))
    assert not info["stepped"][1].any()  # copy 1 is reset by this step
    assert np.array_equal(obs_v[1], vec.reset(seed=0)[1])


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        (dict(world="water"), "unknown world 'water'"),
        (dict(agents=0), "agents must be a positive integer"),
        (dict(agents=3), "names 1 drone(s), 3 asked for"),
        (dict(agents=2, scen="random:x"), "random:SEED"),
        (dict(agents=2, scen="random", obs_mode="pixels"), "unknown obs_mode 'pixels'"),
        (dict(agents=2, scen="random", nearest=-1), "nearest must be"),
        (dict(agents=2, scen="nowhere.scen"), "'nowhere.scen' is not a file"),
    ],
)
def test_bad_arguments_are_one_line_errors(kwargs, fragment):
    with pytest.raises(ValueError) as err:
        dronenav_mj.parallel_env(map="paper10", **kwargs)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_bad_actions():
    env = dronenav_mj.parallel_env(map="paper10", agents=2, scen="random:0")
    env.reset()
    with pytest.raises(ValueError, match="no action for drone_1"):
        env.step({"drone_0": 0})
    with pytest.raises(ValueError, match=r"integer in 0\.\.3"):
        env.step({"drone_0": 4, "drone_1": 0})
    wait = dronenav_mj.parallel_env(map="paper10", agents=2, scen="random:0", allow_wait=True)
    wait.reset()
    _, rew, *_ = wait.step({"drone_0": 4, "drone_1": 4})  # hover: the step cost, same cell
    assert rew == {"drone_0": -0.1, "drone_1": -0.1}


def test_a_mover_hits_a_hovering_drone_in_both_worlds():
    grid = parse_text("....\n....\n....\n....\nagent: 2,2 0,0\nagent: 0,3 3,3\nmover: 2,1 2,2\n")
    for world in ("grid", "physics"):
        env = dronenav_mj.parallel_env(map=grid, world=world, allow_wait=True)
        env.reset(seed=0)
        *_, info = env.step({"drone_0": 4, "drone_1": 4})  # the mover enters (2, 2)
        assert info["drone_0"]["collision_with"] == ["mover0"], world
        assert info["drone_0"]["cell"] == (2, 2) and not info["drone_1"]["collision"], world
