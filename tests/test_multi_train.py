"""Training several drones: shared-parameter DQN and independent Q-learning learn a 2-drone map."""

import torch

import dronenav_mj
from dronenav_mj.envs.multi_grid import MultiGridVectorEnv
from dronenav_mj.maps import parse_text
from dronenav_mj.multi_train import evaluate_multi, fit_multi, make_multi_agents

torch.set_num_threads(1)

TWO = parse_text(".....\n.#.#.\n.#...\n...#.\n.....\nagent: 0,0 3,4\nagent: 4,0 0,4\n")
"""5×5, four pillars, two drones crossing; CBS optimum: sum of costs 15, makespan 8."""


def _train(algo: str, shared: bool, episodes: int, copies: int, seed: int = 0):
    env = MultiGridVectorEnv(copies, map=TWO, obs_mode="relative")
    agents = make_multi_agents(algo, env.task, shared=shared, seed=seed)
    return agents, fit_multi(agents, env, episodes, seed=seed)


def test_shared_dqn_learns_both_drones_and_flies_them_in_physics():
    agents, rows = _train("dqn", shared=True, episodes=150, copies=4)
    assert agents[0] is agents[1]
    for world in ("grid", "physics"):
        env = dronenav_mj.parallel_env(map=TWO, obs_mode="relative", world=world)
        (result,) = evaluate_multi(agents, env)
        assert result["success"] and result["drone_collisions"] == 0, (world, result)
        assert result["sum_of_costs"] >= 15


def test_independent_q_learning_learns_both_drones():
    agents, rows = _train("qlearning", shared=False, episodes=600, copies=1)
    assert agents[0] is not agents[1]
    env = dronenav_mj.parallel_env(map=TWO, obs_mode="relative")
    (result,) = evaluate_multi(agents, env)
    assert result["success"], result
    assert sum(r["success"] for r in rows[-50:]) >= 40


def test_same_seed_same_rows():
    def strip(rows):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]

    a = strip(_train("dqn", shared=True, episodes=6, copies=2, seed=3)[1])
    b = strip(_train("dqn", shared=True, episodes=6, copies=2, seed=3)[1])
    assert a == b and len(a) == 6
