"""Compatibility with the ecosystem: Stable-Baselines3 and gymnasium's checker and wrappers.

Both registered worlds pass SB3's and gymnasium's `check_env` (gymnasium's with its warnings
turned into errors, on every registered id and observation mode), train a few hundred steps of
SB3 DQN, report episode statistics through `RecordEpisodeStatistics` and record MP4s through
`RecordVideo` (which needs moviepy).
"""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import dronenav_mj  # noqa: F401  (registers the ids)
from dronenav_mj.registration import GRID_ID, QUAD_ID

WORLDS = {
    "grid": (GRID_ID, {}),
    "physics": (QUAD_ID, {"map": "physics5", "max_episode_steps": 10}),
}
"""gym.make arguments of each world (physics on its small map, 10-step episodes for speed)."""
REGISTERED = sorted(env_id for env_id in gym.registry if env_id.startswith("DroneNav/"))
SMALL_MAP = {GRID_ID: "paper10", QUAD_ID: "physics5"}


def make(world: str, **kwargs: object) -> gym.Env:
    """gym.make of a world with its test settings (kwargs override)."""
    env_id, base = WORLDS[world]
    return gym.make(env_id, **{**base, **kwargs})


def test_both_worlds_are_registered() -> None:
    """`import dronenav_mj` registers exactly the two documented ids."""
    assert REGISTERED == sorted([GRID_ID, QUAD_ID])


# ------------------------------------------------------------------ gymnasium's checker


@pytest.mark.parametrize("obs_mode", ["paper", "relative", "patch"])
@pytest.mark.parametrize("env_id", REGISTERED)
def test_gymnasium_check_env_without_warnings(env_id: str, obs_mode: str) -> None:
    """gymnasium's check_env (render modes and close included) raises and warns nothing."""
    env = gym.make(env_id, map=SMALL_MAP[env_id], obs_mode=obs_mode)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            gym_check_env(env.unwrapped)
    finally:
        env.close()


# ------------------------------------------------------------------ Stable-Baselines3


@pytest.mark.parametrize("world", list(WORLDS))
def test_sb3_check_env(world: str) -> None:
    """SB3's env checker accepts both worlds, with no warning."""
    from stable_baselines3.common.env_checker import check_env

    env = make(world)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, warn=True)
    finally:
        env.close()


@pytest.mark.parametrize("world, steps", [("grid", 600), ("physics", 300)])
def test_sb3_dqn_trains_briefly(world: str, steps: int) -> None:
    """A short SB3 DQN run learns without error and predicts valid actions."""
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    env = make(world)
    try:
        model = DQN(
            "MlpPolicy",
            env,
            learning_starts=50,
            buffer_size=1_000,
            batch_size=32,
            train_freq=4,
            target_update_interval=100,
            policy_kwargs={"net_arch": [32, 32]},
            seed=0,
            device="cpu",
        )
        model.learn(total_timesteps=steps)
        assert model.num_timesteps >= steps
        assert model._n_updates > 0  # gradient steps happened
        obs, _ = env.reset(seed=0)
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(int(action))
        env.step(int(action))
    finally:
        env.close()


# ------------------------------------------------------------------ gymnasium wrappers


@pytest.mark.parametrize("world", list(WORLDS))
def test_record_episode_statistics(world: str) -> None:
    """RecordEpisodeStatistics puts the return, length and time of each episode in info."""
    env = gym.wrappers.RecordEpisodeStatistics(make(world))
    rng = np.random.default_rng(0)
    try:
        for episode in range(2):
            env.reset(seed=episode)
            total, length = 0.0, 0
            while True:
                _, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
                total += float(reward)
                length += 1
                if terminated or truncated:
                    break
                assert "episode" not in info
            stats = info["episode"]
            assert stats["l"] == length
            assert stats["r"] == pytest.approx(total, abs=1e-5)
            assert stats["t"] >= 0.0
        assert len(env.return_queue) == 2 and len(env.length_queue) == 2
    finally:
        env.close()


HAS_MOVIEPY = importlib.util.find_spec("moviepy") is not None


@pytest.mark.skipif(not HAS_MOVIEPY, reason="RecordVideo needs moviepy (pip install moviepy)")
@pytest.mark.parametrize(
    "world, kwargs, shape",
    [
        ("grid", {"map": "physics5", "cell_pixels": 32}, (160, 160, 3)),
        ("physics", {"render_width": 160, "render_height": 128}, (128, 160, 3)),
    ],
)
def test_record_video(world: str, kwargs: dict, shape: tuple, tmp_path: Path) -> None:
    """RecordVideo writes an MP4 of an rgb_array episode in either world: one frame a step."""
    import imageio.v2 as imageio

    env = gym.wrappers.RecordVideo(
        make(world, render_mode="rgb_array", **kwargs),
        video_folder=str(tmp_path),
        episode_trigger=lambda episode: True,
        name_prefix=world,
        disable_logger=True,
    )
    steps = 0
    try:
        env.reset(seed=0)
        for action in [0, 3, 0, 3, 0, 3, 0, 3, 0, 3]:
            _, _, terminated, truncated, _ = env.step(action)
            steps += 1
            if terminated or truncated:
                break
    finally:
        env.close()
    path = tmp_path / f"{world}-episode-0.mp4"
    assert path.is_file(), sorted(p.name for p in tmp_path.iterdir())
    reader = imageio.get_reader(path, "ffmpeg")
    try:
        assert reader.count_frames() == steps + 1  # the reset frame and one per step
        assert reader.get_data(0).shape == shape
    finally:
        reader.close()
