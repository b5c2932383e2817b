"""Interrupted training loses nothing: SIGKILL a real `train` subprocess, resume, compare the files."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
from pausing import start_paused, stop, wait_paused

from dronenav_mj.agents.registry import load_agent
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.maps import parse_text
from dronenav_mj.train import CHECKPOINT, partial_dir

TINY = "....G\n.#.#.\n.#...\n...#.\nS....\n"


def train_cmd(map_path: Path, out: Path, algo: str, num_envs: int = 1) -> list[str]:
    return [
        sys.executable,
        "-m",
        "dronenav_mj",
        "train",
        "--algo",
        algo,
        "--obs",
        "relative",
        "--map",
        str(map_path),
        "--episodes",
        "120",
        "--seed",
        "4",
        "--out",
        str(out),
        "--checkpoint-every",
        "10",
        "--no-progress",
        "--start-goal",
        "random",
        "--num-envs",
        str(num_envs),
    ]


def metrics_without_wall(run: Path) -> list[dict]:
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    for r in rows:
        r.pop("wall_s")
    return rows


def greedy_actions(run: Path) -> list[int]:
    agent = load_agent(run / "agent.pt")
    env = GridNavEnv(parse_text(TINY), obs_mode="relative")
    actions = []
    for goal in [(4, 4), (0, 4), (4, 0)]:
        table = env.task.table(goal)
        actions += [agent.act(table[y, x], explore=False) for y in range(5) for x in range(5)]
    return actions


def kill_at_checkpoint(cmd: list[str], out: Path, checkpoint: int, when: str) -> None:
    """Run `train` until it is about to write (`before`) or has written (`after`) its
    `checkpoint`-th resume checkpoint, hold it there, then SIGKILL it: a progress point, not a
    moment, so the kill lands at the same place on a fast or a loaded machine."""
    where = out.parent / f"{out.name}.pause"
    proc, markers = start_paused(
        cmd, where, "dronenav_mj.train:save_checkpoint", CHECKPOINT, checkpoint, when
    )
    try:
        wait_paused(proc, markers)
    finally:
        stop(proc)


@pytest.mark.parametrize(
    "algo, num_envs", [("dqn", 1), ("qlearning", 1), ("dqn", 4), ("qlearning", 4)]
)
def test_sigkill_then_resume_equals_uninterrupted(tmp_path: Path, algo: str, num_envs: int):
    map_path = tmp_path / "tiny.txt"
    map_path.write_text(TINY)
    ref = tmp_path / "ref"
    cmd = train_cmd(map_path, ref, algo, num_envs)
    subprocess.run(cmd, check=True, capture_output=True)
    for i, (checkpoint, when) in enumerate([(1, "after"), (3, "before"), (6, "after")]):
        out = tmp_path / f"killed{i}"
        kill_at_checkpoint(train_cmd(map_path, out, algo, num_envs), out, checkpoint, when)
        assert not (out / "agent.pt").exists() and (partial_dir(out) / CHECKPOINT).is_file()
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "dronenav_mj",
                "train",
                "--resume",
                str(out),
                "--no-progress",
            ],
            capture_output=True,
            text=True,
        )
        assert done.returncode == 0, done.stderr
        assert metrics_without_wall(out) == metrics_without_wall(ref)
        assert greedy_actions(out) == greedy_actions(ref)
        assert not partial_dir(out).exists()


def test_fresh_train_refuses_to_clobber_an_interrupted_run(tmp_path: Path):
    map_path = tmp_path / "tiny.txt"
    map_path.write_text(TINY)
    out = tmp_path / "run"
    kill_at_checkpoint(train_cmd(map_path, out, "qlearning"), out, 1, "after")
    proc = subprocess.run(train_cmd(map_path, out, "qlearning"), capture_output=True, text=True)
    assert proc.returncode == 2 and "--resume" in proc.stderr
    assert (partial_dir(out) / CHECKPOINT).is_file()
    proc = subprocess.run(
        [sys.executable, "-m", "dronenav_mj", "train", "--resume", str(tmp_path / "nothing")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "no interrupted run" in proc.stderr
