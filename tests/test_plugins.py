"""Agents from outside the package: register_agent in-process and entry-point plugins.

The plugin is the worked example of docs/agents.md, examples/expected_sarsa.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from dronenav_mj.agents.qlearning import QLearningAgent
from dronenav_mj.agents.registry import REGISTRY, load_agent, make_agent, register_agent
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.evaluate import agent_policy, evaluate
from dronenav_mj.maps import load_map, optimal_length
from dronenav_mj.train import RunConfig, train_run

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "expected_sarsa"


@pytest.fixture
def expected_sarsa():
    """The example module, registered in this process for the test and removed after it."""
    sys.path.insert(0, str(EXAMPLE))
    try:
        import expected_sarsa

        expected_sarsa.register()
        yield expected_sarsa
    finally:
        REGISTRY.pop("expected-sarsa", None)
        sys.path.remove(str(EXAMPLE))
        sys.modules.pop("expected_sarsa", None)


def test_registered_agent_learns_and_round_trips(tmp_path: Path, expected_sarsa) -> None:
    cfg = RunConfig(
        algo="expected-sarsa",
        map="paper10",
        episodes=500,
        seed=0,
        agent={"epsilon_decay_episodes": "250"},
    )
    train_run(cfg, tmp_path / "run", progress=False)
    agent = load_agent(tmp_path / "run" / "agent.pt")
    assert isinstance(agent, expected_sarsa.ExpectedSarsaAgent)
    grid = load_map("paper10")
    result = evaluate(GridNavEnv(grid), agent_policy(agent), 1, 0)
    assert result["success_rate"] == 1.0
    assert result["mean_length"] == optimal_length(grid)

    again = make_agent("expected-sarsa", agent.spec, seed=0)
    again.load_state_dict(agent.state_dict())
    obs = np.stack([GridNavEnv(grid).reset(seed=s)[0] for s in range(3)])
    assert [again.act(o, explore=False) for o in obs] == [agent.act(o, explore=False) for o in obs]


def test_resume_works_for_a_plugin(tmp_path: Path, expected_sarsa) -> None:
    cfg = RunConfig(algo="expected-sarsa", map="physics5", episodes=120, seed=3)
    train_run(cfg, tmp_path / "full", progress=False)

    class Stop(Exception):
        pass

    def stop_at_110(row, agent):
        if row["episode"] == 110:
            raise Stop

    with pytest.raises(Stop):
        train_run(cfg, tmp_path / "cut", progress=False, on_episode=stop_at_110)
    train_run(None, tmp_path / "cut", progress=False, resume=True)

    def columns(run: Path) -> list[dict[str, str]]:
        with (run / "metrics.csv").open() as fh:
            return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(fh)]

    assert columns(tmp_path / "full") == columns(tmp_path / "cut")


@dataclass(frozen=True)
class NoDefaults:
    alpha: float


@dataclass(frozen=True)
class Defaults:
    alpha: float = 0.5


@pytest.mark.parametrize(
    "name, config, preset, message",
    [
        ("dqn", Defaults, None, "already registered"),
        ("sb3-dqn", Defaults, None, "reserved"),
        ("two words", Defaults, None, "non-empty word"),
        ("mine", dict, None, "must be a dataclass"),
        ("mine", NoDefaults, None, "needs a default"),
        ("mine", Defaults, {"beta": 1}, "unknown key 'beta'"),
        ("mine", Defaults, {"alpha": "fast"}, "expected float"),
    ],
)
def test_bad_registrations_are_refused(name, config, preset, message) -> None:
    with pytest.raises(ValueError, match=message):
        register_agent(name, config, QLearningAgent, preset)
    assert "mine" not in REGISTRY


def _plugin_site(root: Path, value: str) -> Path:
    """A folder holding an installed distribution's metadata, as pip writes it."""
    info = root / "dronenav_expected_sarsa-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: dronenav-expected-sarsa\nVersion: 0.1.0\n"
    )
    (info / "entry_points.txt").write_text(f"[dronenav_mj.agents]\nexpected-sarsa = {value}\n")
    return root


def _cli(site: Path, *args: str) -> subprocess.CompletedProcess:
    path = [str(site), str(EXAMPLE), os.environ.get("PYTHONPATH", "")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in path if p)}
    return subprocess.run(
        [sys.executable, "-m", "dronenav_mj", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=site,
    )


def test_entry_point_plugin_in_the_cli(tmp_path: Path) -> None:
    site = _plugin_site(tmp_path / "site", "expected_sarsa:register")
    listed = _cli(site, "algos")
    assert listed.returncode == 0, listed.stderr
    assert "expected-sarsa" in listed.stdout and "epsilon_decay_episodes=300" in listed.stdout
    out = tmp_path / "run"
    train = _cli(
        site, "train", "--algo", "expected-sarsa", "--map", "physics5", "--episodes", "100",
        "--set", "epsilon_decay_episodes=50", "--out", str(out),
    )  # fmt: skip
    assert train.returncode == 0, train.stderr
    evaluated = _cli(site, "eval", str(out), "--episodes", "1")
    assert evaluated.returncode == 0, evaluated.stderr
    assert json.loads((out / "eval.json").read_text())["success_rate"] == 1.0


def test_broken_plugin_is_one_line_and_only_when_needed(tmp_path: Path) -> None:
    site = _plugin_site(tmp_path / "site", "no_such_module:register")
    broken = _cli(site, "train", "--algo", "expected-sarsa", "--map", "physics5", "--out", "x")
    assert broken.returncode == 2
    assert broken.stderr.count("\n") == 1 and "Traceback" not in broken.stderr
    assert "agent plugin 'expected-sarsa' (no_such_module:register) failed" in broken.stderr
    assert not (site / "x").exists()
    builtin = _cli(site, "train", "--algo", "qlearning", "--map", "physics5", "--episodes", "5",
                   "--out", "y")  # fmt: skip
    assert builtin.returncode == 0, builtin.stderr


def test_reproduce_runs_a_plugin_head_to_head(tmp_path: Path, expected_sarsa) -> None:
    from test_experiments import TEST_PROFILE

    from dronenav_mj.experiments.reproduce import build_trials, reproduce

    base = {t.name for t in build_trials(TEST_PROFILE)}
    payload = reproduce(
        TEST_PROFILE, tmp_path, progress=False, video=False, with_algos=("expected-sarsa",)
    )
    names = {t["name"] for t in payload["trials"]}
    added = names - base
    assert base <= names and added
    assert {n.rsplit("-s", 1)[0] for n in added} == {
        "main-expected-sarsa-paper",
        "main-expected-sarsa-relative",
        "fair-expected-sarsa-paper",
        "fair-expected-sarsa-relative",
    }
    assert {"expected-sarsa|paper", "expected-sarsa|relative"} <= set(payload["tables"]["main"])
    assert "| expected-sarsa | relative |" in (tmp_path / "report.md").read_text()
    for bad, message in ((("dqn",), "already part"), (("nope",), "unknown algo")):
        with pytest.raises(ValueError, match=message):
            build_trials(TEST_PROFILE, bad)
