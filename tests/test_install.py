"""What a new user meets first: --version, LICENSE, --help with defaults and --set keys, extras."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from dronenav_mj import __version__
from dronenav_mj.cli import build_parser, main
from dronenav_mj.docstrings import field_docs

ROOT = Path(__file__).resolve().parents[1]


def test_version_flag_prints_the_package_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "dronenav_mj", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"dronenav-mj {__version__}"
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["version"] == __version__


def test_license_file_is_the_mit_license_pyproject_names() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == {"text": "MIT"}
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def test_every_builtin_config_field_has_a_docstring() -> None:
    from dronenav_mj.agents.registry import ALGOS, REGISTRY
    from dronenav_mj.mdp import RewardConfig

    for cls in {REGISTRY[a][0] for a in ALGOS} | {RewardConfig}:
        names = [f.name for f in dataclasses.fields(cls)]
        assert sorted(field_docs(cls)) == sorted(names), cls.__name__


def test_train_help_shows_defaults_and_every_set_key(capsys) -> None:
    from dronenav_mj.agents.dqn import DQNConfig

    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 2000, or the --config file)" in text  # --episodes, from RunConfig
    assert "(default: 100)" in text  # --checkpoint-every
    assert "double-dqn (double=True)" in text
    docs = field_docs(DQNConfig)
    for f in dataclasses.fields(DQNConfig):
        assert f" {f.name}={getattr(DQNConfig(), f.name)} {docs[f.name]}" in text
    assert "reward.step=-0.1 Reward for any other move." in text
    assert "wind=0.0" in text


def test_every_option_has_help_and_reproduce_names_its_profiles() -> None:
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, type(parser._subparsers._actions[-1])))
    for name, sub in subs.choices.items():
        for action in sub._actions:
            if isinstance(action, type(subs)):
                continue
            assert action.help, f"{name} {action.option_strings or action.dest} has no help"
    text = " ".join(subs.choices["reproduce"].format_help().split())
    assert "--quick" in text and "3 seeds x 500 episodes" in text


def test_workers_default_to_the_cores_this_process_may_use() -> None:
    args = build_parser().parse_args(["reproduce", "--out", "x"])
    assert args.workers == len(os.sched_getaffinity(0))
    args = build_parser().parse_args(["sweep", "s.toml", "--out", "x"])
    assert args.workers == len(os.sched_getaffinity(0))


def test_reproduce_skips_sb3_trials_with_a_note_when_sb3_is_missing(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    from dronenav_mj.experiments.reproduce import PROFILES, build_trials, reproduce

    installed = importlib.util.find_spec("stable_baselines3") is not None
    present = any(t.run["algo"] == "sb3-dqn" for t in build_trials(PROFILES["quick"]))
    assert present == installed
    monkeypatch.setitem(
        sys.modules, "stable_baselines3", None
    )  # what an uninstalled one looks like
    assert not any(t.run["algo"] == "sb3-dqn" for t in build_trials(PROFILES["quick"]))
    with pytest.raises(ValueError, match="no finished trials"):
        reproduce("quick", tmp_path, interim=True)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "skipping the SB3 DQN reference trials" in lines[0]


def test_make_vec_gives_the_batched_physics_env() -> None:
    from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

    vec = gym.make_vec("DroneNav/Quad-v0", num_envs=2, map="physics5")
    sync = gym.make_vec("DroneNav/Quad-v0", num_envs=2, vectorization_mode="sync", map="physics5")
    assert isinstance(vec.unwrapped, QuadNavVectorEnv)
    assert vec.spec.id == "DroneNav/Quad-v0"
    np.testing.assert_allclose(vec.reset(seed=3)[0], sync.reset(seed=3)[0], atol=1e-6)
    for actions in ([3, 0], [0, 3], [3, 3]):
        a = vec.step(np.array(actions))
        b = sync.step(np.array(actions))
        np.testing.assert_allclose(a[0], b[0], atol=0.02)
        for x, y in zip(a[1:4], b[1:4]):
            np.testing.assert_array_equal(x, y)
    vec.close()
    sync.close()


def test_watch_rejects_bad_requests_in_one_line(capsys) -> None:
    assert main(["watch"]) == 2
    assert main(["watch", "--policy", "astar", "--port", "70000"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [
        "dronenav-mj watch: error: give either a RUN_DIR or --policy astar|random",
        "dronenav-mj watch: error: --port 70000: not a TCP port (1..65535)",
    ]
