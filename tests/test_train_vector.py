"""Training from vector envs: DQN and Q-learning collect from B copies per step and still learn."""

import csv
import json

import numpy as np
import pytest
from agent_helpers import SMALL_MAP
from gymnasium.vector import AutoresetMode

from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.registry import make_agent
from dronenav_mj.cli import main
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.envs.grid_vector import GridNavVectorEnv
from dronenav_mj.evaluate import agent_policy, rollout
from dronenav_mj.train import fit_vector


def _vec(obs_mode: str, b: int = 4) -> GridNavVectorEnv:
    return GridNavVectorEnv(b, SMALL_MAP, obs_mode=obs_mode, autoreset_mode=AutoresetMode.SAME_STEP)


@pytest.mark.parametrize(
    "algo, obs_mode, episodes", [("dqn", "relative", 240), ("qlearning", "paper", 400)]
)
def test_vector_training_solves_the_small_map(algo: str, obs_mode: str, episodes: int):
    env = GridNavEnv(SMALL_MAP, obs_mode=obs_mode)
    agent = make_agent(algo, EnvSpec.of_env(env), seed=0)
    rows = fit_vector(agent, _vec(obs_mode), episodes, seed=0)
    assert len(rows) == episodes
    assert rows[-1]["env_steps"] % 4 == 0
    assert sum(r["success"] for r in rows[-50:]) > 25
    result = rollout(env, agent_policy(agent), seed=0)
    assert result["success"] and result["path_ratio"] == 1.0


def test_vector_rows_account_for_every_step():
    env = GridNavEnv(SMALL_MAP, obs_mode="relative")
    agent = make_agent("qlearning", EnvSpec.of_env(env), seed=1)
    rows = fit_vector(agent, _vec("relative", 3), 30, seed=1)
    lengths = np.array([r["length"] for r in rows])
    assert lengths.sum() <= rows[-1]["env_steps"] and (lengths >= 1).all()
    assert all(r["success"] + r["collision"] <= 1 for r in rows)


def test_vector_training_needs_same_step_autoreset():
    env = GridNavEnv(SMALL_MAP)
    agent = make_agent("qlearning", EnvSpec.of_env(env), seed=0)
    with pytest.raises(ValueError, match="SAME_STEP"):
        fit_vector(agent, GridNavVectorEnv(2, SMALL_MAP), 5, seed=0)


def test_cli_trains_from_a_vector_env(tmp_path):
    map_path = tmp_path / "small.txt"
    map_path.write_text(SMALL_MAP.to_text())
    out = tmp_path / "run"
    args = [
        "train",
        "--algo",
        "qlearning",
        "--map",
        str(map_path),
        "--episodes",
        "300",
        "--num-envs",
        "4",
        "--seed",
        "0",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows) == 300 and all(int(r["env_steps"]) % 4 == 0 for r in rows)
    assert main(["eval", str(out), "--episodes", "1"]) == 0
    assert json.loads((out / "eval.json").read_text())["success_rate"] == 1.0


class _Stop(Exception):
    pass


@pytest.mark.parametrize("world", ["grid", "physics"])
def test_vector_run_resumes_bit_identically(tmp_path, world):
    from dronenav_mj.train import RunConfig, partial_dir, train_run

    # with wind, gusts and sensor noise every RNG stream of the physics world is in use
    env = {"wind": 0.3, "gust": 0.2, "sensor_noise": 0.01} if world == "physics" else {}
    cfg = RunConfig(
        algo="qlearning",
        world=world,
        map="physics5",
        episodes=24,
        seed=2,
        num_envs=3,
        agent={"epsilon_decay_episodes": "12"},
        env=env,
    )
    train_run(cfg, tmp_path / "ref", progress=False, checkpoint_every=5)

    def stop(row, agent):
        if row["episode"] == 17:
            raise _Stop

    with pytest.raises(_Stop):
        train_run(cfg, tmp_path / "cut", progress=False, on_episode=stop, checkpoint_every=5)
    assert (partial_dir(tmp_path / "cut") / "checkpoint.pt").is_file()
    train_run(None, tmp_path / "cut", progress=False, resume=True, checkpoint_every=5)

    def metrics(run):
        with (run / "metrics.csv").open() as fh:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]

    assert metrics(tmp_path / "cut") == metrics(tmp_path / "ref")
