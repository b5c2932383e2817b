"""Physics never crashes: random solvable maps, action sequences and disturbances (huge ones too).

For every example: `step` never raises; every observation is finite, float32 and inside
`observation_space`; every reward is finite; a physical failure (NaN state, MuJoCo warning,
tilt) ends the episode as truncated, never terminated, with `info["unstable"]`; a step that is
not unstable leaves a finite MuJoCo state.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.maps import random_map


@pytest.fixture(autouse=True, scope="module")
def _in_temp_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """MuJoCo appends its warnings to ./MUJOCO_LOG.TXT: keep that out of the repository."""
    old = Path.cwd()
    os.chdir(tmp_path_factory.mktemp("mujoco_log"))
    yield
    os.chdir(old)


def _force() -> st.SearchStrategy[float]:
    """Disturbance magnitudes: off, realistic, large, and absurd (up to near float max)."""
    return st.one_of(
        st.just(0.0),
        st.floats(0.0, 2.0),
        st.floats(2.0, 1e4),
        st.sampled_from([1e9, 1e100, 1.7e308]),
    )


disturbances = st.fixed_dictionaries(
    {
        "wind": _force(),
        "gust": _force(),
        "sensor_noise": _force(),
        "mass_jitter": st.one_of(st.just(0.0), st.floats(0.0, 0.999)),
    }
)


def _check_step(
    env: QuadNavEnv, obs: np.ndarray, reward: float, term: bool, trunc: bool, info: dict
) -> None:
    """The invariants of one step's result."""
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs)), obs
    assert env.observation_space.contains(obs), obs
    assert isinstance(reward, float) and math.isfinite(reward), reward
    assert isinstance(term, bool) and isinstance(trunc, bool)
    if info["unstable"]:
        assert trunc and not term, info
        assert not info["is_success"] and not info["settled"]
    else:
        assert np.all(np.isfinite(env.data.qpos)) and np.all(np.isfinite(env.data.qvel))
        assert math.isfinite(info["tracking_error"]) and math.isfinite(info["sim_time"])


@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    n=st.integers(3, 6),
    density=st.floats(0.0, 0.35),
    map_seed=st.integers(0, 10_000),
    obs_mode=st.sampled_from(["paper", "relative", "patch"]),
    disturbance=disturbances,
    actions=st.lists(st.integers(0, 3), min_size=1, max_size=20),
    seed=st.integers(0, 2**31 - 1),
    action_time=st.sampled_from([0.5, 2.0]),
)
def test_step_never_raises_and_stays_in_space(
    n: int,
    density: float,
    map_seed: int,
    obs_mode: str,
    disturbance: dict[str, float],
    actions: list[int],
    seed: int,
    action_time: float,
) -> None:
    """Any map × actions × disturbances: valid observations and rewards, instability truncates."""
    grid = random_map(n, density, map_seed)
    env = QuadNavEnv(
        grid, obs_mode=obs_mode, max_episode_steps=6, max_action_time=action_time, **disturbance
    )
    try:
        obs, _ = env.reset(seed=seed)
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs), obs
        for action in actions:
            obs, reward, term, trunc, info = env.step(action)
            _check_step(env, obs, reward, term, trunc, info)
            if term or trunc:
                event("unstable" if info["unstable"] else "terminated" if term else "time limit")
                obs, _ = env.reset()
                assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs), obs
    finally:
        env.close()


@pytest.mark.parametrize("setting", ["wind", "gust", "sensor_noise"])
def test_absurd_disturbance_is_unstable_not_an_exception(setting: str) -> None:
    """A force or noise near float max destabilises the flight: truncated, `unstable`, then frozen."""
    env = QuadNavEnv(random_map(4, 0.0, 0), max_action_time=0.5, **{setting: 1.7e308})
    obs, _ = env.reset(seed=1)
    obs, reward, term, trunc, info = env.step(3)
    _check_step(env, obs, reward, term, trunc, info)
    assert info["unstable"] and trunc and not term
    # stepping on after the failure stays truncated and unstable, and nothing raises
    obs, reward, term, trunc, info = env.step(0)
    _check_step(env, obs, reward, term, trunc, info)
    assert info["unstable"] and trunc and info["physics_steps"] == 0
    # a reset recovers a clean state
    obs, _ = env.reset(seed=2)
    assert np.all(np.isfinite(env.data.qpos)) and env.observation_space.contains(obs)
