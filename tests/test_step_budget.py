"""The env-step budget (RunConfig.max_env_steps): `fit` and the lockstep loop stop exactly there."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
import torch

from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.registry import make_agent
from dronenav_mj.cli import main
from dronenav_mj.lockstep import fit_lockstep, make_learner
from dronenav_mj.train import RunConfig, env_from_config, fit


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as `train` and the trial workers run."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


QUICK_DQN = {"learning_starts": "100", "target_update_interval": "50"}


def _cfg(algo: str, seed: int, budget: int, episodes: int = 100_000, **kw) -> RunConfig:
    agent = QUICK_DQN if algo == "dqn" else {}
    return RunConfig(
        algo=algo,
        map="random:6:0.2:1",
        episodes=episodes,
        seed=seed,
        obs_mode="relative",
        agent=agent,
        max_env_steps=budget,
        **kw,
    )


def _fit_run(cfg: RunConfig) -> tuple[list[dict], Any]:
    """`fit`'s rows and its trained agent."""
    env = env_from_config(cfg)
    agent = make_agent(cfg.algo, EnvSpec.of_env(env), cfg.agent, seed=cfg.seed)
    return fit(agent, env, cfg.episodes, cfg.seed, max_env_steps=cfg.max_env_steps), agent


def _fit(cfg: RunConfig) -> list[dict]:
    return _fit_run(cfg)[0]


def _same(a: Any, b: Any) -> bool:
    """Equal states: tensors bit for bit, dicts key by key."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _comparable(rows: list[dict]) -> list[dict]:
    return [
        {
            k: "nan" if isinstance(v, float) and math.isnan(v) else v
            for k, v in r.items()
            if k != "wall_s"
        }
        for r in rows
    ]


@pytest.mark.parametrize("algo", ["qlearning", "dqn"])
def test_fit_stops_exactly_at_the_budget(algo):
    rows = _fit(_cfg(algo, 0, 237, start_goal="random"))
    assert rows[-1]["env_steps"] == 237
    assert sum(r["length"] for r in rows) == 237
    assert all(a["env_steps"] < b["env_steps"] for a, b in zip(rows, rows[1:]))
    assert len(rows) > 1


@pytest.mark.parametrize("algo", ["qlearning", "dqn"])
def test_lockstep_lanes_stop_exactly_at_their_budgets(algo):
    budgets = [150, 237, 401]
    cfgs = [_cfg(algo, s, b, start_goal="random") for s, b in enumerate(budgets)]
    rows, agents = fit_lockstep(cfgs, make_learner(cfgs))
    assert [r[-1]["env_steps"] for r in rows] == budgets
    assert all(a is not None for a in agents)
    # one lane with the budget is `fit` with it, row for row, and ends with its policy
    alone, agent = _fit_run(cfgs[1])
    assert _comparable(rows[1]) == _comparable(alone)
    assert _same(agents[1].state_dict(), agent.state_dict())


def test_the_episode_budget_still_applies():
    rows = _fit(_cfg("qlearning", 0, 10_000, episodes=7))
    assert len(rows) == 7 and rows[-1]["env_steps"] < 10_000


def test_train_max_env_steps_flag(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "train",
            "--algo",
            "qlearning",
            "--map",
            "random:5:0.2:3",
            "--episodes",
            "100000",
            "--max-env-steps",
            "300",
            "--out",
            str(out),
            "--no-progress",
            "--no-tensorboard",
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == 300
    assert json.loads((out / "config.json").read_text())["max_env_steps"] == 300


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--max-env-steps", "-4"], "expected a non-negative integer, got '-4'"),
        (["--max-env-steps", "50", "--num-envs", "2"], "max_env_steps needs one env per run"),
    ],
)
def test_bad_budget_is_one_line(tmp_path, capsys, extra, message):
    try:
        code = main(["train", "--map", "random:5:0.2:3", "--out", str(tmp_path / "r"), *extra])
    except SystemExit as exc:  # argparse rejects a bad flag value itself
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code != 0 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r").exists()
