"""Interrupted training loses nothing: SIGKILL a real `train` subprocess, resume, compare the files."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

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


def kill_after_checkpoints(cmd: list[str], out: Path, checkpoints: int, extra_delay: float) -> None:
    """Start training, wait until `checkpoints` checkpoint writes were seen, then SIGKILL it."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = partial_dir(out) / CHECKPOINT
    seen, last = 0, None
    deadline = time.time() + 120
    while seen < checkpoints and proc.poll() is None and time.time() < deadline:
        if ckpt.exists():
            stamp = ckpt.stat().st_mtime_ns
            if stamp != last:
                seen, last = seen + 1, stamp
        time.sleep(0.002)
    time.sleep(extra_delay)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


@pytest.mark.parametrize(
    "algo, num_envs", [("dqn", 1), ("qlearning", 1), ("dqn", 4), ("qlearning", 4)]
)
def test_sigkill_then_resume_equals_uninterrupted(tmp_path: Path, algo: str, num_envs: int):
    map_path = tmp_path / "tiny.txt"
    map_path.write_text(TINY)
    ref = tmp_path / "ref"
    cmd = train_cmd(map_path, ref, algo, num_envs)
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    resumed = 0
    for i, (checkpoints, delay) in enumerate([(1, 0.0), (3, 0.05), (6, 0.01)]):
        out = tmp_path / f"killed{i}"
        kill_after_checkpoints(train_cmd(map_path, out, algo, num_envs), out, checkpoints, delay)
        if not (out / "agent.pt").exists():
            assert (partial_dir(out) / CHECKPOINT).is_file()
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
                timeout=300,
            )
            assert done.returncode == 0, done.stderr
            resumed += 1
        assert metrics_without_wall(out) == metrics_without_wall(ref)
        assert greedy_actions(out) == greedy_actions(ref)
        assert not partial_dir(out).exists()
    assert resumed >= 2  # the kills landed mid-run


def test_fresh_train_refuses_to_clobber_an_interrupted_run(tmp_path: Path):
    map_path = tmp_path / "tiny.txt"
    map_path.write_text(TINY)
    out = tmp_path / "run"
    kill_after_checkpoints(train_cmd(map_path, out, "qlearning"), out, 1, 0.0)
    if (out / "agent.pt").exists():
        pytest.skip("the run finished before it could be killed")
    proc = subprocess.run(train_cmd(map_path, out, "qlearning"), capture_output=True, text=True)
    assert proc.returncode == 2 and "--resume" in proc.stderr
    assert (partial_dir(out) / CHECKPOINT).is_file()
    proc = subprocess.run(
        [sys.executable, "-m", "dronenav_mj", "train", "--resume", str(tmp_path / "nothing")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "no interrupted run" in proc.stderr
