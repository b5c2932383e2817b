"""Tabular Q-learning: the update rule, tie-breaking, checkpoints and learning paper10."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from agent_helpers import greedy_rollout, run_episodes

from dronenav_mj.agents.base import CheckpointError, EnvSpec, save_checkpoint
from dronenav_mj.agents.qlearning import QLearningAgent, QLearningConfig
from dronenav_mj.agents.registry import load_agent, make_agent
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.maps import optimal_length
from dronenav_mj.mdp import obs_key


def _agent(obs_mode: str = "paper", **config: object) -> tuple[QLearningAgent, GridNavEnv]:
    env = GridNavEnv("paper10", obs_mode=obs_mode)
    return QLearningAgent(EnvSpec.of_env(env), QLearningConfig(**config), seed=0), env


def test_learns_the_optimal_path_on_paper10() -> None:
    agent, env = _agent()
    rows = run_episodes(agent, env, 1000, seed=0)
    success, moves, _ = greedy_rollout(agent, env)
    assert success
    assert moves == optimal_length(env.grid) == 22
    assert sum(r["success"] for r in rows[-100:]) >= 90  # ε has decayed to 0.01
    assert rows[-1]["epsilon"] == pytest.approx(0.01)


def test_terminated_does_not_bootstrap_and_truncated_does() -> None:
    agent, env = _agent(alpha=0.5, gamma=0.9)
    s, _ = env.reset(seed=0)
    s2, *_ = env.step(3)
    agent.table[obs_key(s2, np.asarray(agent.spec.obs_scale))] = np.array([4.0, 0.0, 2.0, 1.0])
    agent.observe(s, 3, -0.1, s2, terminated=True, truncated=False)
    assert agent.q_values(s)[3] == pytest.approx(0.5 * -0.1)
    agent.observe(s, 3, -0.1, s2, terminated=False, truncated=True)
    q = 0.5 * -0.1
    assert agent.q_values(s)[3] == pytest.approx(q + 0.5 * (-0.1 + 0.9 * 4.0 - q))
    assert agent.q_values(s)[:3].tolist() == [0.0, 0.0, 0.0]


def test_training_ties_are_random_and_evaluation_draws_nothing() -> None:
    agent, env = _agent(epsilon_start=0.0, epsilon_end=0.0)
    obs, _ = env.reset(seed=0)
    training = [agent.act(obs, explore=True) for _ in range(200)]
    assert set(training) == {0, 1, 2, 3}  # unseen state: every action ties
    again, _ = _agent(epsilon_start=0.0, epsilon_end=0.0)
    assert [again.act(obs, explore=True) for _ in range(200)] == training

    rng_before = agent.rng.bit_generator.state
    assert {agent.act(obs, explore=False) for _ in range(50)} == {0}  # first maximum
    agent.table[obs_key(obs, np.asarray(agent.spec.obs_scale))] = np.array([0.0, 1.0, 1.0, -1.0])
    assert {agent.act(obs, explore=False) for _ in range(50)} == {1}
    assert agent.rng.bit_generator.state == rng_before  # evaluation never perturbs training
    assert {agent.act(obs, explore=True) for _ in range(100)} == {1, 2}


def test_epsilon_decays_linearly_per_episode() -> None:
    agent, _ = _agent(epsilon_start=1.0, epsilon_end=0.2, epsilon_decay_episodes=4)
    seen = []
    for _ in range(6):
        seen.append(agent.end_episode()["epsilon"])
    assert seen == pytest.approx([1.0, 0.8, 0.6, 0.4, 0.2, 0.2])


def test_same_seed_gives_identical_training() -> None:
    def rows() -> list[dict]:
        agent, env = _agent("relative")
        return run_episodes(agent, env, 60, seed=3)

    assert rows() == rows()


def test_checkpoint_round_trip_and_mismatches(tmp_path) -> None:
    agent, env = _agent()
    run_episodes(agent, env, 300, seed=0)
    path = tmp_path / "agent.pt"
    save_checkpoint(path, agent.state_dict())
    state = torch.load(path, weights_only=True)
    assert state["keys"].dtype == torch.int16 and state["keys"].shape == (len(agent.table), 4)
    loaded = load_agent(path)
    assert isinstance(loaded, QLearningAgent) and loaded.config == agent.config
    assert loaded.table.keys() == agent.table.keys()
    for key, q in agent.table.items():
        np.testing.assert_array_equal(loaded.table[key], q)
    # A table is only valid for the same cell features: obs mode and map size.
    other = EnvSpec.of_env(GridNavEnv("random:6:0.1:1"))
    with pytest.raises(CheckpointError, match="6x6"):
        load_agent(path, spec=other)
    relative = EnvSpec.of_env(GridNavEnv("paper10", obs_mode="relative"))
    with pytest.raises(CheckpointError, match="obs size 4, env has 8"):
        make_agent("qlearning", relative).load_state_dict(state)


def test_full_state_resumes_bit_identically(tmp_path) -> None:
    agent, env = _agent()
    run_episodes(agent, env, 50, seed=0)
    path = tmp_path / "full.pt"
    save_checkpoint(path, agent.state_dict(full=True))
    resumed = load_agent(path)
    assert run_episodes(resumed, GridNavEnv("paper10"), 30, seed=0) == run_episodes(
        agent, env, 30, seed=0
    )


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="alpha"):
        QLearningConfig(alpha=0.0)
    with pytest.raises(ValueError, match="qlearning.alpha: expected float"):
        make_agent("qlearning", EnvSpec.of_env(GridNavEnv("open10")), {"alpha": "fast"})
    agent = make_agent("qlearning", EnvSpec.of_env(GridNavEnv("open10")), {"alpha": "0.25"})
    assert agent.config.alpha == 0.25
