"""The grid world: the reward table, observations, seeding, gymnasium compliance."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dronenav_mj  # noqa: F401  (registers the ids)
from dronenav_mj import mdp
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.maps import parse_text

# y=3 ....
# y=2 .#G.
# y=1 ....
# y=0 S...
SMALL = "....\n.#G.\n....\nS...\n"


def make(**kw):
    return GridNavEnv(parse_text(SMALL), **kw)


def test_move_row():
    env = make()
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(mdp.RIGHT)
    assert r == pytest.approx(-0.1) and not term and not trunc
    assert info["cell"] == (1, 0) and not info["collision"] and not info["off_grid"]


def test_off_grid_row_stays_put_minus_one():
    env = make()
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(mdp.DOWN)
    assert r == pytest.approx(-1.0)  # -1.0 exactly, not -1.1
    assert info["off_grid"] and info["cell"] == (0, 0) and not term
    _, r, _, _, info = env.step(mdp.LEFT)
    assert r == pytest.approx(-1.0) and info["cell"] == (0, 0)


def test_collision_row_terminates():
    env = make()
    env.reset(seed=0, options={"start": (1, 1), "goal": (2, 2)})
    _, r, term, _, info = env.step(mdp.UP)
    assert r == pytest.approx(-10.0) and term and info["collision"] and not info["is_success"]


def test_goal_row_terminates_with_success():
    env = make()
    env.reset(seed=0, options={"start": (2, 1), "goal": (2, 2)})
    _, r, term, _, info = env.step(mdp.UP)
    assert r == pytest.approx(10.0) and term and info["is_success"]


def test_distance_shaping_is_added():
    env = make(reward={"distance_shaping": 0.5})
    env.reset(seed=0)
    _, r, _, _, info = env.step(mdp.RIGHT)  # distance 4 -> 3
    assert r == pytest.approx(-0.1 + 0.5)
    assert info["reward_shaping"] == pytest.approx(0.5)
    _, r, _, _, _ = env.step(mdp.DOWN)  # off-grid: no shaping
    assert r == pytest.approx(-1.0)


def test_truncation_at_time_limit():
    env = make(max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(mdp.DOWN)[3] for _ in range(3)]
    assert flags == [False, False, True]
    assert make().max_episode_steps == 4 * 4 * 4


def test_paper_observation_by_hand():
    env = make()
    obs, _ = env.reset(seed=0)
    # (0,0), goal (2,2): d = 4, N-1 = 3, no obstacle neighbour
    np.testing.assert_allclose(obs, [0, 0, 4 / 6, 0], atol=1e-6)
    obs, *_ = env.step(mdp.UP)  # (0,1): no pillar next to it
    np.testing.assert_allclose(obs, [0, 1 / 3, 3 / 6, 0], atol=1e-6)
    obs, *_ = env.step(mdp.UP)  # (0,2): the pillar (1,2) is its east neighbour
    np.testing.assert_allclose(obs, [0, 2 / 3, 2 / 6, 1], atol=1e-6)


def test_relative_observation_by_hand():
    env = make(obs_mode="relative")
    obs, _ = env.reset(seed=0)
    # (0,0): up free, down off-grid, left off-grid, right free
    np.testing.assert_allclose(obs, [0, 0, 2 / 3, 2 / 3, 0, 1, 1, 0], atol=1e-6)
    obs, *_ = env.step(mdp.UP)  # (0,1): only the west edge blocks
    np.testing.assert_allclose(obs, [0, 1 / 3, 2 / 3, 1 / 3, 0, 0, 1, 0], atol=1e-6)
    obs, *_ = env.step(mdp.UP)  # (0,2): west edge and the pillar east
    np.testing.assert_allclose(obs[4:], [0, 0, 1, 1], atol=1e-6)


def test_patch_observation_by_hand():
    env = make(obs_mode="patch", patch_size=3)
    obs, _ = env.reset(seed=0, options={"start": (1, 1), "goal": (3, 3)})
    # 3x3 around (1,1), rows y=2,1,0 (north first); the pillar (1,2) is north of the drone
    patch = obs[8:].reshape(3, 3)
    np.testing.assert_array_equal(patch, [[0, 1, 0], [0, 0, 0], [0, 0, 0]])
    obs, _ = env.reset(seed=0, options={"start": (0, 0), "goal": (3, 3)})
    np.testing.assert_array_equal(obs[8:].reshape(3, 3), [[1, 0, 0], [1, 0, 0], [1, 1, 1]])
    assert obs.shape == (17,)


def test_same_seed_same_episode_random_start_goal():
    def episode(seed):
        env = make(start_goal="random")
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(3)
        trace = [obs.tolist(), info["cell"], info["goal"]]
        for _ in range(20):
            obs, r, term, trunc, info = env.step(int(rng.integers(4)))
            trace.append((obs.tolist(), r, term))
            if term or trunc:
                obs, info = env.reset()
                trace.append((info["cell"], info["goal"]))
        return trace

    assert episode(5) == episode(5)
    assert episode(5) != episode(6)


def test_exclude_pairs_never_sampled():
    grid = parse_text(SMALL)
    cells = sorted(grid.reachable_from(grid.start))
    pairs = [(s, g) for s in cells for g in cells if s != g]
    keep = pairs[0]
    env = GridNavEnv(grid, start_goal="random", exclude_pairs=pairs[1:])
    env.reset(seed=1)
    for _ in range(20):
        env.reset()
        assert (env.cell, env.goal) == keep


@pytest.mark.parametrize("mode", mdp.OBS_MODES)
def test_check_env_every_mode(mode):
    env = gym.make("DroneNav/Grid-v0", obs_mode=mode, render_mode="rgb_array")
    check_env(env.unwrapped)
    frame = env.unwrapped.render()
    assert frame.ndim == 3 and frame.dtype == np.uint8


def test_ansi_render_shows_the_drone():
    env = make(render_mode="ansi")
    env.reset(seed=0)
    env.step(mdp.RIGHT)
    text = env.render()
    assert text.splitlines()[3] == "*D.."
    assert text.splitlines()[1] == ".#G."
    assert "right" in text


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"obs_mode": "pixels"}, "unknown obs_mode"),
        ({"reward": {"goal": float("nan")}}, "reward goal must be finite"),
        ({"reward": {"bonus": 1.0}}, "unknown reward key 'bonus'"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"start_goal": "sometimes"}, "unknown start_goal"),
        ({"render_mode": "human"}, "unknown render_mode"),
        ({"patch_size": 4}, "patch_size"),
    ],
)
def test_bad_constructor_arguments(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        make(**kwargs)


def test_bad_action_and_bad_reset_option():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be an integer in 0..3"):
        env.step(4)
    with pytest.raises(ValueError, match="on an obstacle"):
        env.reset(options={"start": (1, 2)})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"begin": (0, 0)})
