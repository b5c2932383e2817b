"""The grid world on 3D maps: gym ids, six actions, rendering, learning a detour over a wall."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import greedy_rollout, run_episodes
from gymnasium.utils.env_checker import check_env
from test_maps3d import OVER

import dronenav_mj  # noqa: F401  (registers the gym ids)
from dronenav_mj import mdp
from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.registry import make_agent
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.envs.grid_vector import GridNavVectorEnv
from dronenav_mj.maps import astar_path, load_map, parse_text, path_actions

GRID = parse_text(OVER, name="over")


@pytest.mark.parametrize("mode", mdp.OBS_MODES)
def test_gym_make_on_a_3d_file_has_six_actions_and_passes_check_env(tmp_path, mode):
    path = tmp_path / "over.txt"
    path.write_text(OVER)
    env = gym.make("DroneNav/Grid-v0", map=str(path), obs_mode=mode)
    assert env.action_space == gym.spaces.Discrete(6)
    assert env.observation_space.shape == (mdp.obs_size(mode, layers=True),)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(
        GridNavEnv("random3d:6:3:0.2:1", obs_mode=mode, start_goal="random"),
        skip_render_check=True,
    )


def test_the_astar_path_flies_to_the_goal_and_observations_are_mdps():
    env = GridNavEnv(GRID, obs_mode="relative", render_mode="ansi")
    obs, info = env.reset(seed=0)
    assert info["cell"] == (0, 3, 0) and info["distance"] == 6
    path = astar_path(GRID)
    total = 0.0
    for action, cell in zip(path_actions(path), path[1:]):
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        assert info["cell"] == cell and env.cell == cell
        assert np.array_equal(obs, mdp.observe_cell(GRID, cell, GRID.goal, "relative"))
    assert terminated and info["is_success"] and total == pytest.approx(10 - 0.9)
    assert "layer 0" in env.render() and "action right" in env.render()


def test_collisions_name_the_box_and_leaving_the_stack_is_off_grid():
    env = GridNavEnv(GRID)
    env.reset()
    _, reward, terminated, _, info = env.step(mdp.DESCEND)
    assert (reward, terminated, info["off_grid"], env.cell) == (-1.0, False, True, (0, 3, 0))
    _, reward, terminated, _, info = env.step(mdp.DOWN)
    assert (reward, terminated, info["collision_with"]) == (-10.0, True, "block_0_2_0_1")


def test_rgb_frames_show_the_drones_layer():
    env = GridNavEnv(GRID, render_mode="rgb_array", cell_pixels=8)
    env.reset()
    low = env.render()
    env.step(mdp.ASCEND)
    env.step(mdp.ASCEND)
    top = env.render()
    assert low.shape == top.shape == (32, 32, 3)
    wall = (slice(8, 24), slice(0, 32))  # rows y = 2, 1
    assert (low[wall] != top[wall]).any()  # walls below, open air on the top layer


def test_a_3d_random_map_is_a_valid_env_with_random_pairs():
    env = GridNavEnv(load_map("random3d:8:4:0.25:2"), start_goal="random")
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert len(info["cell"]) == 3 and env.grid.is_free(info["goal"])


@pytest.mark.parametrize(
    "algo, mode, episodes", [("qlearning", "paper", 400), ("dqn", "relative", 400)]
)
def test_agents_learn_the_detour_over_the_wall(algo, mode, episodes):
    env = GridNavEnv(GRID, obs_mode=mode)
    agent = make_agent(algo, EnvSpec.of_env(env), {}, seed=0)
    rows = run_episodes(agent, env, episodes, seed=0)
    success, moves, actions = greedy_rollout(agent, env)
    assert success and moves == 10
    assert mdp.ASCEND in actions and mdp.DESCEND in actions
    assert sum(r["success"] for r in rows[-50:]) >= 20


@pytest.mark.parametrize("mode", mdp.OBS_MODES)
@pytest.mark.parametrize("start_goal", ["fixed", "random"])
def test_the_vector_env_replays_grid_nav_env_on_a_3d_map(mode, start_goal):
    grid = load_map("random3d:6:3:0.25:2")
    vec = GridNavVectorEnv(4, grid, obs_mode=mode, start_goal=start_goal, max_episode_steps=30)
    assert vec.single_action_space == gym.spaces.Discrete(6)
    singles = [GridNavEnv(grid, obs_mode=mode, max_episode_steps=30) for _ in range(4)]
    obs, info = vec.reset(seed=3)
    rng = np.random.default_rng(0)
    for i, env in enumerate(singles):
        start, goal = tuple(info["cell"][i]), tuple(info["goal"][i])
        first, _ = env.reset(options={"start": start, "goal": goal})
        assert np.array_equal(first, obs[i])
    outcomes = set()
    for _ in range(60):
        actions = rng.integers(0, 6, size=4)
        obs, reward, terminated, truncated, info = vec.step(actions)
        for i, env in enumerate(singles):
            if not info.get("_is_success", np.zeros(4, bool))[i]:  # reset (NEXT_STEP): replay it
                env.reset(options={"start": tuple(info["cell"][i]), "goal": tuple(info["goal"][i])})
                continue
            o, r, te, tr, inf = env.step(int(actions[i]))
            assert np.array_equal(o, obs[i]) and (r, te, tr) == (
                reward[i],
                terminated[i],
                truncated[i],
            )
            assert tuple(info["cell"][i]) == inf["cell"]
            outcomes.add(inf["outcome"])
            if inf["collision"]:
                assert info["collision_with"][i] == inf["collision_with"]
    assert {mdp.MOVE, mdp.COLLISION, mdp.OFF_GRID} <= outcomes


def test_train_eval_in_physics_video_and_plot_take_a_3d_map(tmp_path, capsys):
    from dronenav_mj.cli import main

    path = tmp_path / "over.txt"
    path.write_text(OVER)
    run = tmp_path / "run"
    train = ["train", "--algo", "qlearning", "--map", str(path), "--episodes", "400"]
    assert main([*train, "--seed", "0", "--out", str(run), "--no-progress"]) == 0
    assert main(["eval", str(run), "--world", "physics", "--episodes", "1"]) == 0
    report = json.loads((run / "eval.json").read_text())
    assert report["success_rate"] == 1.0 and report["path_ratio"] == 1.0
    gif = tmp_path / "grid.gif"
    assert main(["video", str(run), "--out", str(gif), "--size", "160x120"]) == 0
    assert gif.stat().st_size > 0
    assert main(["plot", str(run), "--out", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "physics_flight.png").is_file()


@pytest.mark.parametrize("algo", ["qlearning", "dqn"])
@pytest.mark.parametrize("start_goal", ["fixed", "random"])
def test_lockstep_on_a_3d_map_gives_the_rows_of_a_run_alone(algo, start_goal):
    """What reproduce's 3D section relies on: seed 3 beside {0, 5} trains as seed 3 alone."""
    from test_lockstep import QUICK_DQN, _comparable, _rows_lockstep, _rows_single

    from dronenav_mj.lockstep import lockstep_problem
    from dronenav_mj.train import RunConfig

    def cfg(seed: int) -> RunConfig:
        agent = QUICK_DQN if algo == "dqn" else {}
        return RunConfig(
            algo=algo,
            map="detour3d",
            episodes=20,
            seed=seed,
            obs_mode="relative",
            agent=agent,
            start_goal=start_goal,
        )

    assert lockstep_problem(cfg(3)) is None
    rows = _rows_lockstep([cfg(s) for s in (0, 3, 5)])
    assert _comparable(rows[1]) == _comparable(_rows_single(cfg(3)))
