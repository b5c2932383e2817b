"""QuadNavEnv: flight, collisions, the unchanged MDP, disturbances, the gymnasium API."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dronenav_mj  # noqa: F401  (registers the ids)
from dronenav_mj import mdp
from dronenav_mj.envs import GridNavEnv, QuadNavEnv
from dronenav_mj.maps import astar_path, path_actions
from dronenav_mj.sim.scene import cell_centre

FLIGHT_KEYS = {
    "sim_time",
    "physics_steps",
    "tracking_error",
    "settled",
    "min_clearance",
    "cell",
    "unstable",
    "collision_with",
    "action_time",
    "TimeLimit.truncated",
}


@pytest.fixture(scope="module")
def open_env() -> QuadNavEnv:
    env = QuadNavEnv("open10")
    yield env
    env.close()


@pytest.fixture(scope="module")
def paper_env() -> QuadNavEnv:
    env = QuadNavEnv("paper10")
    yield env
    env.close()


@pytest.mark.parametrize("action", [mdp.UP, mdp.DOWN, mdp.LEFT, mdp.RIGHT])
def test_each_action_settles_on_the_neighbour(open_env: QuadNavEnv, action: int) -> None:
    open_env.reset(seed=0, options={"start": (4, 4), "goal": (9, 9)})
    dx, dy = mdp.MOVES[action]
    _, reward, terminated, truncated, info = open_env.step(action)
    assert info["cell"] == (4 + dx, 4 + dy) and open_env.cell == info["cell"]
    assert info["settled"] and info["action_time"] < 2.0
    assert info["tracking_error"] < 0.05
    x, y = cell_centre(info["cell"])
    pos = open_env.data.qpos[:3]
    assert np.linalg.norm(pos - [x, y, 1.0]) < 0.05
    assert np.linalg.norm(open_env.data.qvel[:3]) < 0.1
    assert reward == pytest.approx(-0.1) and not terminated and not truncated
    assert FLIGHT_KEYS <= set(info) and info["physics_steps"] == 5 * round(
        info["action_time"] / 0.01
    )
    assert info["unstable"] is False and info["collision_with"] is None


def test_flying_into_a_pillar_is_a_collision_that_names_it(paper_env: QuadNavEnv) -> None:
    paper_env.reset(seed=0)
    paper_env.step(mdp.UP)  # (0, 1); (0, 2) is a pillar
    _, reward, terminated, truncated, info = paper_env.step(mdp.UP)
    assert info["collision"] and terminated and not truncated
    assert reward == pytest.approx(-10.0)
    assert info["collision_with"] == "pillar_0_2" and info["cell"] == (0, 2)
    assert paper_env.cell == (0, 1)
    assert info["min_clearance"] < 0.2


def test_off_grid_action_holds_the_cell(paper_env: QuadNavEnv) -> None:
    obs0, _ = paper_env.reset(seed=0)
    obs, reward, terminated, truncated, info = paper_env.step(mdp.DOWN)
    assert info["off_grid"] and reward == pytest.approx(-1.0)
    assert not terminated and not truncated and info["cell"] == (0, 0)
    assert info["action_time"] == pytest.approx(paper_env.max_action_time)
    assert np.linalg.norm(paper_env.data.qpos[:2] - cell_centre((0, 0))) < 0.05
    assert np.allclose(obs, obs0, atol=0.02)


def test_reaching_the_goal_is_success(open_env: QuadNavEnv) -> None:
    open_env.reset(seed=0, options={"start": (7, 8), "goal": (8, 8)})
    _, reward, terminated, _, info = open_env.step(mdp.RIGHT)
    assert info["is_success"] and terminated and info["settled"]
    assert reward == pytest.approx(10.0)


def test_goal_needs_the_drone_settled() -> None:
    env = QuadNavEnv("open10", max_action_time=0.6)
    env.reset(seed=0, options={"start": (7, 8), "goal": (8, 8)})
    _, reward, terminated, _, info = env.step(mdp.RIGHT)
    assert info["cell"] == (8, 8) and not info["settled"]  # in the goal cell, still flying
    assert not info["is_success"] and not terminated and reward == pytest.approx(-0.1)
    assert info["action_time"] == pytest.approx(0.6)


def test_touching_the_floor_is_a_collision(open_env: QuadNavEnv) -> None:
    open_env.reset(seed=0, options={"start": (4, 4), "goal": (9, 9)})
    open_env.data.qpos[2] = 0.01
    _, reward, terminated, _, info = open_env.step(mdp.UP)
    assert info["collision"] and terminated and info["collision_with"] == "floor"
    assert reward == pytest.approx(-10.0) and info["cell"] == (4, 4)


@pytest.mark.parametrize("break_it", ["tilt", "nan"])
def test_physical_failure_truncates_without_raising(open_env: QuadNavEnv, break_it: str) -> None:
    open_env.reset(seed=0, options={"start": (4, 4), "goal": (9, 9)})
    if break_it == "tilt":
        open_env.data.qpos[3:7] = [math.cos(0.74), math.sin(0.74), 0.0, 0.0]  # 85° roll
    else:
        open_env.data.qvel[0] = math.nan
    obs, _, terminated, truncated, info = open_env.step(mdp.UP)
    assert truncated and not terminated and info["unstable"]
    assert open_env.observation_space.contains(obs)
    _, _, _, truncated, info = open_env.step(mdp.UP)
    assert truncated and info["unstable"]


def run_episode(env, actions, seed=0) -> dict[str, list]:
    """Cells, rewards, terminated flags, observations and outcomes of one episode."""
    obs, info = env.reset(seed=seed)
    run = {"cells": [info["cell"]], "rewards": [], "terms": [], "obs": [obs], "outcomes": []}
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        run["cells"].append(info["cell"])
        run["rewards"].append(reward)
        run["terms"].append(terminated)
        run["obs"].append(obs)
        run["outcomes"].append(info["outcome"])
        if terminated or truncated:
            break
    return run


def assert_same_mdp(quad: QuadNavEnv, grid: GridNavEnv, actions: list[int]) -> dict[str, list]:
    q, g = run_episode(quad, actions), run_episode(grid, actions)
    assert q["cells"] == g["cells"]
    assert q["rewards"] == pytest.approx(g["rewards"])
    assert q["terms"] == g["terms"]
    # to 0.02 at 1 m cells: the same distance in metres in a smaller airframe's world
    assert np.abs(np.array(q["obs"]) - np.array(g["obs"])).max() < 0.02 / quad.cell_size
    return q


@pytest.mark.parametrize("airframe", ["quadrotor", "cf2"])
@pytest.mark.parametrize("spec", ["paper10", "random:8:0.2:3"])
def test_mdp_is_unchanged_on_the_astar_path(spec: str, airframe: str) -> None:
    quad, grid = QuadNavEnv(spec, airframe=airframe), GridNavEnv(spec)
    actions = path_actions(astar_path(quad.grid))
    run = assert_same_mdp(quad, grid, actions)
    assert run["outcomes"][-1] == mdp.GOAL and len(run["terms"]) == len(actions)


@pytest.mark.parametrize("airframe", ["quadrotor", "cf2"])
@pytest.mark.parametrize("spec", ["paper10", "random:8:0.2:3"])
def test_mdp_is_unchanged_on_random_actions(spec: str, airframe: str) -> None:
    quad, grid = QuadNavEnv(spec, airframe=airframe), GridNavEnv(spec)
    rng = np.random.default_rng(7)
    outcomes: list[str] = []
    for _ in range(4):
        actions = rng.integers(0, 4, size=quad.max_episode_steps).tolist()
        outcomes += assert_same_mdp(quad, grid, actions)["outcomes"]
    assert {mdp.MOVE, mdp.OFF_GRID, mdp.COLLISION} <= set(outcomes)


def test_relative_and_patch_observations_follow_the_grid() -> None:
    for mode in ("relative", "patch"):
        quad, grid = QuadNavEnv("paper10", obs_mode=mode), GridNavEnv("paper10", obs_mode=mode)
        assert_same_mdp(quad, grid, path_actions(astar_path(quad.grid))[:6])


DISTURBED = {"wind": 0.6, "gust": 0.4, "mass_jitter": 0.15, "sensor_noise": 0.01}


def disturbed_trace(seed: int) -> np.ndarray:
    """Observation, state and action time after each of a few actions under every disturbance."""
    env = QuadNavEnv("open10", **DISTURBED)
    obs, _ = env.reset(seed=seed, options={"start": (2, 2), "goal": (9, 9)})
    rows = [np.concatenate([obs, env.data.qpos, [0.0]])]
    for a in (mdp.RIGHT, mdp.UP, mdp.RIGHT):
        obs, _, _, _, info = env.step(a)
        rows.append(np.concatenate([obs, env.data.qpos, [info["action_time"]]]))
    return np.array(rows)


def test_same_seed_same_trajectory_and_other_seeds_differ() -> None:
    a, b, c = disturbed_trace(3), disturbed_trace(3), disturbed_trace(4)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def gust_forces(seed: int) -> np.ndarray:
    """The horizontal force on the drone at every controller tick of one action with gusts."""
    env = QuadNavEnv("open10", gust=0.5)
    env.reset(seed=seed, options={"start": (4, 4), "goal": (9, 9)})
    samples: list[np.ndarray] = []
    body = env.scene.drone_body
    env.on_tick = lambda e: samples.append(e.data.xfrc_applied[body, :2].copy())
    env.step(mdp.UP)
    return np.array(samples)


def test_gusts_are_seeded_and_change_with_the_seed() -> None:
    a, b, c = gust_forces(1), gust_forces(1), gust_forces(2)
    assert np.array_equal(a, b)
    assert not np.allclose(a[:10], c[:10])
    assert 0.05 < np.abs(a).max() < 5.0


def test_undisturbed_env_applies_no_force(open_env: QuadNavEnv) -> None:
    open_env.reset(seed=5)
    assert not open_env.data.xfrc_applied.any()
    assert open_env.model.body_mass[open_env.scene.drone_body] == pytest.approx(0.8)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"wind": -0.1}, "wind"),
        ({"gust": math.nan}, "gust"),
        ({"mass_jitter": 1.0}, "mass_jitter"),
        ({"sensor_noise": "0.1"}, "sensor_noise"),
        ({"max_action_time": 0.0}, "max_action_time"),
        ({"max_action_time": math.inf}, "max_action_time"),
        ({"cell_size": -1.0}, "cell_size"),
        ({"altitude": 0.0}, "altitude"),
        ({"render_mode": "human"}, "render_mode"),
        ({"obs_mode": "pixels"}, "obs_mode"),
    ],
)
def test_bad_arguments_name_themselves(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        QuadNavEnv("open10", **kwargs)


def test_on_tick_runs_once_per_controller_tick(open_env: QuadNavEnv) -> None:
    open_env.reset(seed=0, options={"start": (4, 4), "goal": (9, 9)})
    times: list[float] = []
    open_env.on_tick = lambda env: times.append(env.data.time)
    try:
        _, _, _, _, info = open_env.step(mdp.RIGHT)
    finally:
        open_env.on_tick = None
    assert len(times) * 5 == info["physics_steps"]
    assert np.allclose(np.diff(times), 0.01)


def test_recorded_trajectory_is_the_flight_tick_by_tick() -> None:
    """Each step's trajectory starts where the last one ended and its rows are the positions
    on_tick sees; without the flag no trajectory is recorded."""
    seen: list[list[float]] = []
    env = QuadNavEnv(
        "open10",
        wind=0.3,
        record_trajectory=True,
        on_tick=lambda e: seen.append([e.data.time, *e.data.qpos[:3]]),
    )
    _, info = env.reset(seed=2, options={"start": (4, 4), "goal": (9, 9)})
    start = [0.0, *env.data.qpos[:3]]
    rows = [start]
    for action in (mdp.RIGHT, mdp.UP, mdp.DOWN):
        _, _, _, _, info = env.step(action)
        traj = info["trajectory"]
        assert traj.shape == (info["physics_steps"] // 5 + 1, 4)
        assert traj[0].tolist() == rows[-1]
        rows.extend(traj[1:].tolist())
    assert rows[1:] == seen
    assert np.allclose(rows[-1][1:3], np.array(info["cell"]) + 0.5, atol=0.1)
    plain = QuadNavEnv("open10")
    plain.reset(seed=2)
    assert "trajectory" not in plain.step(mdp.RIGHT)[4]


def test_time_limit_truncates_like_the_grid() -> None:
    env = QuadNavEnv("open10", max_episode_steps=2)
    env.reset(seed=0)
    assert not env.step(mdp.LEFT)[3]
    _, _, terminated, truncated, info = env.step(mdp.LEFT)
    assert truncated and not terminated and info["TimeLimit.truncated"]


@pytest.mark.parametrize("obs_mode", mdp.OBS_MODES)
def test_check_env_passes(obs_mode: str) -> None:
    env = QuadNavEnv("random:6:0.2:1", obs_mode=obs_mode)
    check_env(env.unwrapped)
    env.close()


def test_registered_id_and_public_surface() -> None:
    env = gym.make("DroneNav/Quad-v0", map="open10", start_goal="random")
    base = env.unwrapped
    assert isinstance(base, QuadNavEnv)
    obs, info = env.reset(seed=11)
    assert base.cell == info["cell"] and base.goal == info["goal"]
    assert base.grid is base.task.grid and base.obs_mode == "paper"
    assert base.max_episode_steps == 4 * 10 * 10
    assert np.array_equal(base.obs_scale, GridNavEnv("open10").obs_scale)
    assert base.model is not None and base.data is not None and base.on_tick is None
    env.close()
