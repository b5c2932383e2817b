"""A lockstep group's periodic greedy evaluations, batched over lanes, give each trial's own numbers."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import torch

from dronenav_mj import evaluate as evaluation
from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.dqn import DQNAgent, DQNConfig, NumpyGreedy
from dronenav_mj.evaluate import agent_policy, evaluate, evaluate_nets, heldout_pairs
from dronenav_mj.experiments.runner import Trial, run_group, run_trial
from dronenav_mj.maps import load_map
from dronenav_mj.runlog import RunLog
from dronenav_mj.train import RunConfig, env_from_config


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as the trial workers run."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _pairs(map_spec: str, n: int) -> list[tuple[tuple, tuple]]:
    return heldout_pairs(load_map(map_spec), n, min_length=2)


@pytest.mark.parametrize(
    "obs_mode,dueling,cases",
    [
        (
            "relative",
            False,
            [
                ("paper10", {}, _pairs("paper10", 3)),
                ("paper10", {"slip": 0.3}, _pairs("paper10", 2)),
                ("random:6:0.2:1", {}, None),
            ],
        ),
        ("relative", False, [("random:8:0.15:4:3", {}, _pairs("random:8:0.15:4:3", 2))]),
        ("patch", True, [("paper10", {}, _pairs("paper10", 2)), ("random:6:0.2:1", {}, None)]),
    ],
)
def test_evaluate_nets_is_evaluate_of_each_net(obs_mode, dueling, cases):
    """Nets of several seeds on several maps (slip, movers, pair lists) in one batch: every
    episode's outcome, length and return are those of evaluate() with the agent's policy."""
    jobs = []
    for seed in range(3):
        for map_spec, env, pairs in cases:
            cfg = RunConfig(algo="dqn", map=map_spec, obs_mode=obs_mode, env=env)
            spec = EnvSpec.of_env(env_from_config(cfg))
            agent = DQNAgent(spec, DQNConfig(dueling=dueling), seed=seed)
            jobs.append((cfg, agent, pairs))
    got = evaluate_nets(
        [env_from_config(cfg, start_goal="fixed") for cfg, _, _ in jobs],
        [NumpyGreedy(agent.online).layers for _, agent, _ in jobs],
        [pairs for *_, pairs in jobs],
    )
    keys = ("outcome", "success", "collision", "return", "length")
    outcomes = set()
    for (cfg, agent, pairs), episodes in zip(jobs, got):
        env = env_from_config(cfg, start_goal="fixed")
        want = evaluate(env, agent_policy(agent), len(pairs) if pairs else 1, 0, pairs)
        assert [{k: e[k] for k in keys} for e in episodes] == [
            {k: r[k] for k in keys} for r in want["rollouts"]
        ]
        outcomes |= {e["outcome"] for e in episodes}
    assert len(outcomes) > 1 and len({e["length"] for es in got for e in es}) > 3


QUICK = {"learning_starts": "50", "target_update_interval": "20", "epsilon_decay_steps": "300"}


def _trial(name: str, seed: int, map_spec: str, every: int = 3, steps: int = 0, **run) -> Trial:
    pairs = run.pop("pairs", None)
    base = dict(algo="dqn", map=map_spec, episodes=40, seed=seed, obs_mode="relative")
    base["agent"] = QUICK
    return Trial(name, {**base, **run}, [], every, pairs, {}, steps, tensorboard=False)


def _column(run_dir: Path) -> list[str]:
    with (run_dir / "metrics.csv").open() as fh:
        return [row["greedy_success"] for row in csv.DictReader(fh)]


def _timeless(curve: dict) -> dict:
    return {
        **{k: v for k, v in curve.items() if k != "wall_to_solve"},
        "evaluations": [e[:2] + e[3:] for e in curve["evaluations"]],
    }


def test_group_curves_are_those_of_each_trial_alone(tmp_path, monkeypatch):
    """Three trials of different maps and paces (pairs, an env-step cadence): the batched
    evaluations give every row the greedy_success of the trial trained alone, which
    evaluates one lane at a time; rows are logged live only once evaluated."""
    pairs = [[list(s), list(g)] for s, g in _pairs("random:6:0.2:1", 2)]
    trials = [
        _trial("a", 0, "random:5:0.2:3"),
        _trial("b", 1, "random:6:0.2:1", pairs=pairs, start_goal="random"),
        _trial("c", 2, "random:5:0.2:3", every=0, steps=60),
    ]
    batches = []
    batched = evaluation.evaluate_nets

    def counted(envs, *args, **kw):
        batches.append(len(envs))
        return batched(envs, *args, **kw)

    logged: dict[str, list] = {}
    log_row = RunLog.episode

    def spy(self, row):
        logged.setdefault(self.path.parent.name.strip(".").split(".")[0], []).append(
            row.get("greedy_success")
        )
        log_row(self, row)

    monkeypatch.setattr(evaluation, "evaluate_nets", counted)
    monkeypatch.setattr(RunLog, "episode", spy)
    grouped = run_group([t.to_dict() for t in trials], str(tmp_path / "group"))
    monkeypatch.undo()
    alone = [run_trial(t.to_dict(), str(tmp_path / "alone")) for t in trials]
    assert max(batches) == 3 and sum(batches) == sum(
        1 for t in trials for v in _column(tmp_path / "group" / t.name) if v != "nan"
    )
    successes = 0
    for t, g, a in zip(trials, grouped, alone):
        column = _column(tmp_path / "group" / t.name)
        assert column == _column(tmp_path / "alone" / t.name), t.name
        assert _timeless(g["curve"]) == _timeless(a["curve"]), t.name
        assert ["nan" if math.isnan(v) else f"{v:g}" for v in logged[t.name]] == column
        successes += column.count("1")
    assert successes > 0
