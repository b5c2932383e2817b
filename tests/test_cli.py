"""The CLI end to end on a tiny map in a temporary directory (real subprocesses for exit codes)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from dronenav_mj.cli import main
from dronenav_mj.runlog import tensorboard_available

TINY = "...G\n.#..\n....\nS...\n"


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dronenav_mj", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


@pytest.fixture
def tiny_map(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.txt"
    path.write_text(TINY)
    return path


def test_train_eval_round_trip(tmp_path: Path, tiny_map: Path, capsys):
    out = tmp_path / "run"
    rc = main(
        [
            "train",
            "--algo",
            "qlearning",
            "--map",
            str(tiny_map),
            "--episodes",
            "300",
            "--seed",
            "1",
            "--out",
            str(out),
            "--no-progress",
            "--set",
            "alpha=0.5",
        ]
    )
    assert rc == 0
    names = {p.name for p in out.iterdir()}
    events = {n for n in names if n.startswith("events.out.tfevents.")}
    assert names - events == {"config.json", "metrics.csv", "agent.pt", "summary.json"}
    assert bool(events) == tensorboard_available()
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows) == 300
    assert list(rows[0])[:10] == [
        "episode",
        "env_steps",
        "return",
        "length",
        "success",
        "collision",
        "off_grid",
        "epsilon",
        "loss",
        "wall_s",
    ]
    config = json.loads((out / "config.json").read_text())
    assert config["agent_config"]["alpha"] == 0.5 and config["map_text"] == TINY
    assert main(["eval", str(out), "--episodes", "2"]) == 0
    result = json.loads((out / "eval.json").read_text())
    for key in (
        "success_rate",
        "collision_rate",
        "timeout_rate",
        "mean_return",
        "mean_length",
        "path_ratio",
    ):
        assert key in result
    assert result["success_rate"] == 1.0 and result["path_ratio"] == 1.0
    assert "success_rate" in capsys.readouterr().out


def test_train_from_toml_config(tmp_path: Path, tiny_map: Path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(
        f'algo = "qlearning"\nmap = "{tiny_map}"\nepisodes = 50\nseed = 2\n[agent]\nalpha = 0.3\n[reward]\nstep = -0.2\n'
    )
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["episodes"] == 50 and config["reward"] == {"step": -0.2}
    assert config["agent_config"]["alpha"] == 0.3


def test_maps_commands():
    proc = run("maps", "list")
    assert proc.returncode == 0 and "paper10" in proc.stdout
    proc = run("maps", "show", "paper10", "--json")
    info = json.loads(proc.stdout)
    assert set(info) == {
        "size",
        "obstacles",
        "start",
        "goal",
        "movers",
        "optimal_length",
        "optimal_path",
    }
    assert info["optimal_length"] == 22 and info["start"] == [0, 0]
    proc = run("maps", "show", "paper10", "--start", "0,9", "--goal", "9,0")
    assert proc.returncode == 0 and "start (0, 9)" in proc.stdout


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["train", "--algo", "sarsa", "--out", "{tmp}/x"], "unknown algo 'sarsa'"),
        (["train", "--map", "nowhere.txt", "--out", "{tmp}/x"], "neither a built-in map"),
        (["train", "--set", "lr", "--algo", "dqn", "--out", "{tmp}/x"], "expected key=value"),
        (["train", "--algo", "dqn", "--set", "lr=fast", "--out", "{tmp}/x"], "expected float"),
        (["train", "--algo", "dqn", "--set", "warp=1", "--out", "{tmp}/x"], "unknown key 'warp'"),
        (["train", "--set", "reward.goal=nan", "--out", "{tmp}/x"], "must be finite"),
        (["train", "--set", "wind=1", "--out", "{tmp}/x"], "only to --world physics"),
        (["eval", "{tmp}/missing"], "run directory not found"),
        (["maps", "show", "random:3:0.5"], "random:N:DENSITY:SEED"),
    ],
)
def test_user_errors_are_one_line_exit_2(tmp_path: Path, args, fragment):
    proc = run(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()


def test_corrupt_agent_is_a_clear_error(tmp_path: Path, tiny_map: Path):
    out = tmp_path / "run"
    assert (
        main(
            ["train", "--map", str(tiny_map), "--episodes", "5", "--out", str(out), "--no-progress"]
        )
        == 0
    )
    (out / "agent.pt").write_bytes(b"not a checkpoint at all")
    proc = run("eval", str(out))
    assert proc.returncode == 2 and "agent.pt" in proc.stderr and "Traceback" not in proc.stderr


def test_existing_run_dir_is_not_overwritten(tmp_path: Path, tiny_map: Path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    proc = run("train", "--map", str(tiny_map), "--episodes", "5", "--out", str(out))
    assert proc.returncode == 2 and "already exists" in proc.stderr
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_airframe_and_rates_through_set_on_train_eval_and_video(tmp_path: Path, tiny_map: Path):
    out = tmp_path / "cf2"
    flags = ["--set", "airframe=cf2", "--set", "physics_hz=240", "--set", "control_hz=48"]
    args = ["train", "--algo", "qlearning", "--world", "physics", "--map", str(tiny_map)]
    assert main([*args, "--episodes", "2", "--out", str(out), "--no-progress", *flags]) == 0
    env = json.loads((out / "config.json").read_text())["env"]
    assert env["airframe"] == "cf2" and env["physics_hz"] == 240
    assert main(["eval", str(out), "--episodes", "1", "--set", "airframe=quadrotor"]) == 0
    gif = tmp_path / "cf2.gif"
    video = ["video", "--policy", "astar", "--world", "physics", "--map", str(tiny_map)]
    assert main([*video, "--out", str(gif), "--size", "64x48", "--no-progress", *flags]) == 0
    assert gif.is_file()
    bad = run(*video, "--out", str(tmp_path / "x.gif"), "--set", "airframe=x500")
    assert bad.returncode == 2 and "unknown airframe 'x500'" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
