"""DQN and its options: targets, dueling head, fast greedy path, learning, checkpoints, registry."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from agent_helpers import SMALL_MAP, greedy_rollout, run_episodes

from dronenav_mj.agents.base import CheckpointError, EnvSpec, load_checkpoint, save_checkpoint
from dronenav_mj.agents.dqn import DQNAgent, DQNConfig, QNetwork, td_target
from dronenav_mj.agents.registry import (
    ALGOS,
    REGISTRY,
    agent_config_class,
    load_agent,
    make_agent,
)
from dronenav_mj.agents.replay import PrioritizedReplayBuffer
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.maps import optimal_length

SMALL_EPISODES = 200
"""Every variant solves SMALL_MAP greedily by 150 episodes with seed 0 (optimally by 200)."""

PAPER10_EPISODES, PAPER10_SEED = 500, 0
"""paper10, relative obs: seeds 0-2 first reach the goal at episodes 450-500 / 350-400 /
150-200 and are greedy-optimal at 600 / 450 / 250; seed 1 stays optimal from 450 to 600."""


def _spec(obs_mode: str = "relative", grid: object = SMALL_MAP) -> EnvSpec:
    return EnvSpec.of_env(GridNavEnv(grid, obs_mode=obs_mode))


# ---------------------------------------------------------------- the pieces


def test_double_and_plain_targets_follow_their_formulas() -> None:
    q_target = torch.tensor([[1.0, 5.0, 2.0], [0.0, -1.0, 3.0], [4.0, 4.5, 0.5]])
    q_online = torch.tensor([[9.0, 0.0, 1.0], [0.0, 2.0, 1.0], [0.0, 1.0, 0.0]])
    rewards = torch.tensor([0.5, -0.1, 10.0])
    discounts = torch.tensor([0.9, 0.81, 0.9])
    dones = torch.tensor([0.0, 0.0, 1.0])
    plain = td_target(q_target, rewards, discounts, dones)
    double = td_target(q_target, rewards, discounts, dones, q_online)
    # plain: max over the target net; double: the target net at the online argmax (0, 1, 1).
    torch.testing.assert_close(plain, torch.tensor([0.5 + 0.9 * 5.0, -0.1 + 0.81 * 3.0, 10.0]))
    torch.testing.assert_close(double, torch.tensor([0.5 + 0.9 * 1.0, -0.1 - 0.81 * 1.0, 10.0]))


def test_dueling_advantages_have_zero_mean() -> None:
    torch.manual_seed(0)
    net = QNetwork(8, 4, (16, 16), dueling=True)
    x = torch.randn(32, 8)
    value, adv = net.streams(x)
    assert value.shape == (32, 1) and adv.shape == (32, 4)
    torch.testing.assert_close(adv.mean(dim=1), torch.zeros(32), atol=1e-6, rtol=0)
    torch.testing.assert_close(net(x), value + adv)


@pytest.mark.parametrize("dueling", [False, True])
def test_numpy_greedy_matches_the_torch_network(dueling: bool) -> None:
    agent = DQNAgent(_spec(), DQNConfig(hidden=(32, 16, 8), dueling=dueling), seed=4)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(256, 8)).astype(np.float32)
    expected = agent.q_values(obs).argmax(axis=1)
    assert [agent.act(o, explore=False) for o in obs] == expected.tolist()
    with torch.no_grad():  # the numpy views follow the weights as they change
        for p in agent.online.parameters():
            p.mul_(-1.5)
    expected = agent.q_values(obs).argmax(axis=1)
    assert [agent.act(o, explore=False) for o in obs] == expected.tolist()


def test_agent_leaves_the_global_torch_rng_alone() -> None:
    torch.manual_seed(123)
    before = torch.get_rng_state()
    a = DQNAgent(_spec(), seed=5)
    assert torch.equal(torch.get_rng_state(), before)
    b = DQNAgent(_spec(), seed=5)
    for p, q in zip(a.online.parameters(), b.online.parameters()):
        assert torch.equal(p, q)


def test_schedule_counts_env_steps() -> None:
    cfg = DQNConfig(
        learning_starts=10,
        train_freq=2,
        gradient_steps=3,
        batch_size=4,
        target_update_interval=5,
        epsilon_decay_steps=20,
        epsilon_end=0.1,
    )
    agent = DQNAgent(_spec(), cfg, seed=0)
    env = GridNavEnv(SMALL_MAP, obs_mode="relative")
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        action = agent.act(obs)
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, reward, nxt, terminated, truncated)
        obs = nxt if not (terminated or truncated) else env.reset()[0]
    # updates at steps 12, 14, ..., 20: five train calls of three gradient steps
    assert agent.updates == 15
    assert agent.epsilon == pytest.approx(0.1)
    stats = agent.end_episode()
    assert stats["epsilon"] == pytest.approx(0.1) and math.isfinite(stats["loss"])
    assert math.isnan(agent.end_episode()["loss"])  # no updates in an empty episode
    for t, p in zip(agent.target.parameters(), agent.online.parameters()):
        assert torch.equal(t, p)  # synced at step 20 after the last update


def test_n_step_transitions_reach_the_buffer() -> None:
    agent = DQNAgent(_spec(), DQNConfig(n_step=3, gamma=0.5, learning_starts=10**6), seed=0)
    env = GridNavEnv(SMALL_MAP, obs_mode="relative")
    obs, _ = env.reset(seed=0)
    for action in (3, 3, 3, 3, 0):  # right ×4 along the bottom row, then up
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, reward, nxt, terminated, truncated)
        obs = nxt
    assert len(agent.buffer) == 3 and len(agent.nstep) == 2
    np.testing.assert_allclose(agent.buffer.rewards[:3], -0.1 * (1 + 0.5 + 0.25), rtol=1e-6)
    np.testing.assert_allclose(agent.buffer.discounts[:3], 0.125)
    agent.end_episode()  # stopped without a flag: open windows are flushed, bootstrapping
    assert len(agent.buffer) == 5 and len(agent.nstep) == 0
    np.testing.assert_allclose(agent.buffer.discounts[3:5], [0.25, 0.5])
    assert agent.buffer.dones[:5].tolist() == [0.0] * 5


def test_config_validation_and_string_overrides() -> None:
    with pytest.raises(ValueError, match="loss must be one of mse, huber"):
        DQNConfig(loss="l1")
    with pytest.raises(ValueError, match="n_step"):
        DQNConfig(n_step=0)
    agent = make_agent(
        "dqn", _spec(), {"per": "true", "n_step": "3", "hidden": "32,16", "lr": "3e-4"}
    )
    assert isinstance(agent.buffer, PrioritizedReplayBuffer)
    assert (agent.config.n_step, agent.config.hidden, agent.config.lr) == (3, (32, 16), 3e-4)
    with pytest.raises(ValueError, match="unknown key 'nstep'"):
        make_agent("dqn", _spec(), {"nstep": 3})
    with pytest.raises(ValueError, match="dqn.per: expected true or false"):
        make_agent("dqn", _spec(), {"per": "maybe"})


# ---------------------------------------------------------------- learning


def _learn(algo: str, overrides: dict | None, grid: object, episodes: int, seed: int = 0):
    env = GridNavEnv(grid, obs_mode="relative")
    agent = make_agent(algo, EnvSpec.of_env(env), overrides, seed=seed)
    rows = run_episodes(agent, env, episodes, seed=seed)
    return agent, env, rows


@pytest.mark.parametrize(
    ("algo", "overrides"),
    [
        ("dqn", None),
        ("double-dqn", None),
        ("dueling-dqn", None),
        ("dqn", {"per": "true"}),
        ("dqn", {"n_step": "3"}),
    ],
    ids=["dqn", "double", "dueling", "per", "nstep3"],
)
def test_variants_solve_the_small_map(algo: str, overrides: dict | None) -> None:
    agent, env, rows = _learn(algo, overrides, SMALL_MAP, SMALL_EPISODES)
    success, moves, _ = greedy_rollout(agent, env)
    assert success, f"{algo} {overrides}: greedy policy fails after {SMALL_EPISODES} episodes"
    assert moves <= optimal_length(env.grid) + 2
    assert math.isfinite(rows[-1]["loss"])


def test_dqn_solves_paper10_with_the_relative_observation() -> None:
    agent, env, rows = _learn("dqn", None, "paper10", PAPER10_EPISODES, seed=PAPER10_SEED)
    success, moves, _ = greedy_rollout(agent, env)
    assert success
    assert moves == optimal_length(env.grid) == 22
    assert sum(r["success"] for r in rows[-50:]) >= 35


def test_same_seed_gives_identical_training_rows() -> None:
    overrides = {"per": "true", "n_step": "2", "learning_starts": "64"}
    first = _learn("dqn", overrides, SMALL_MAP, 25, seed=3)[2]
    assert first[-1]["updates"] > 50
    assert _learn("dqn", overrides, SMALL_MAP, 25, seed=3)[2] == first
    assert _learn("dqn", overrides, SMALL_MAP, 25, seed=4)[2] != first


def test_full_state_resumes_bit_identically(tmp_path) -> None:
    overrides = {"per": "true", "n_step": "3", "double": "true", "learning_starts": "64"}
    agent, env, _ = _learn("dqn", overrides, SMALL_MAP, 12)
    path = tmp_path / "full.pt"
    save_checkpoint(path, agent.state_dict(full=True))
    resumed = load_agent(path)
    assert isinstance(resumed, DQNAgent)
    later = run_episodes(agent, env, 8, seed=0)
    assert later[-1]["updates"] > later[0]["updates"] > 0
    assert run_episodes(resumed, GridNavEnv(SMALL_MAP, obs_mode="relative"), 8, seed=0) == later
    for p, q in zip(agent.online.parameters(), resumed.online.parameters()):
        assert torch.equal(p, q)


# ---------------------------------------------------------------- registry and checkpoints


def test_registry_names_and_presets() -> None:
    assert {"qlearning", "dqn", "double-dqn", "dueling-dqn"} <= set(ALGOS)
    assert agent_config_class("double-dqn") is DQNConfig
    assert make_agent("double-dqn", _spec()).config.double
    assert make_agent("dueling-dqn", _spec()).config.dueling
    assert make_agent("dueling-dqn", _spec()).algo == "dueling-dqn"
    with pytest.raises(ValueError, match="unknown algo 'ppo' \\(known: qlearning, dqn"):
        make_agent("ppo", _spec())


@pytest.mark.parametrize("algo", sorted(REGISTRY))
def test_save_load_round_trip_keeps_greedy_actions(algo: str, tmp_path) -> None:
    env = GridNavEnv(SMALL_MAP, obs_mode="relative")
    agent = make_agent(algo, EnvSpec.of_env(env), seed=1)
    run_episodes(agent, env, 20, seed=1)
    path = tmp_path / "agent.pt"
    save_checkpoint(path, agent.state_dict())
    loaded = load_agent(path)
    assert loaded.algo == algo and loaded.config == agent.config
    cells = [(x, y) for x in range(5) for y in range(5)]
    table = env.task.table(env.grid.goal)
    for x, y in cells:
        obs = table[y, x]
        assert loaded.act(obs, explore=False) == agent.act(obs, explore=False)
        if algo == "qlearning":
            np.testing.assert_array_equal(loaded.q_values(obs), agent.q_values(obs))


def test_bad_checkpoints_are_checkpoint_errors(tmp_path) -> None:
    agent = make_agent("dqn", _spec(), seed=0)
    path = tmp_path / "agent.pt"
    save_checkpoint(path, agent.state_dict())
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint at all")
    for name in ("cut.pt", "junk.pt", "missing.pt"):
        with pytest.raises(CheckpointError) as info:
            load_agent(tmp_path / name)
        assert "\n" not in str(info.value) and name in str(info.value)
    paper = _spec("paper")
    with pytest.raises(CheckpointError, match="checkpoint is for obs size 8, env has 4"):
        load_agent(path, spec=paper)
    with pytest.raises(CheckpointError, match="checkpoint is for obs size 8, env has 4"):
        make_agent("dqn", paper).load_state_dict(load_checkpoint(path))
    state = load_checkpoint(path)
    state["config"]["hidden"] = [32]
    save_checkpoint(tmp_path / "other_net.pt", state)
    with pytest.raises(CheckpointError, match="other_net.pt: checkpoint does not fit this dqn"):
        load_agent(tmp_path / "other_net.pt")
    state["config"]["colour"] = "blue"
    save_checkpoint(tmp_path / "new_key.pt", state)
    with pytest.raises(CheckpointError, match="unknown key 'colour'"):
        load_agent(tmp_path / "new_key.pt")


def test_full_state_is_weights_only_loadable(tmp_path) -> None:
    agent, _, _ = _learn("dueling-dqn", {"per": "true", "learning_starts": "50"}, SMALL_MAP, 6)
    path = tmp_path / "full.pt"
    save_checkpoint(path, agent.state_dict(full=True))
    state = torch.load(path, weights_only=True)
    assert {"online", "target", "optimizer", "buffer", "rng", "nstep"} <= set(state)
    assert state["buffer"]["size"] == len(agent.buffer) == agent.steps
    assert state["buffer"]["priorities"].shape == (agent.steps,)
