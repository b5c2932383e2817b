"""Sweeps: local pool and Ray give the same table; reruns skip; an invalid trial fails alone."""

from pathlib import Path

import pytest
from pausing import live_members

from dronenav_mj.experiments.sweep import load_sweep, run_sweep

SWEEP = """\
algos = ["qlearning"]
maps = ["physics5"]
obs = ["paper", "relative"]
seeds = [0, 1]
episodes = 60
heldout = 3
overrides = [["epsilon_decay_episodes=30"]]
"""


def numbers(payload: dict) -> dict:
    return {"table": payload["table"], "trials": payload["trials"], "errors": payload["errors"]}


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sweep") / "sweep.toml"
    path.write_text(SWEEP)
    return path


def test_local_and_ray_give_identical_tables(sweep_file: Path, tmp_path: Path):
    pytest.importorskip("ray")
    local = run_sweep(sweep_file, tmp_path / "local", "local", workers=2, progress=False)
    ray = run_sweep(sweep_file, tmp_path / "ray", "ray", progress=False)
    assert len(local["trials"]) == 4 and not local["errors"]
    assert numbers(local) == numbers(ray)
    assert (tmp_path / "local" / "sweep.md").read_text() == (
        tmp_path / "ray" / "sweep.md"
    ).read_text()


def test_rerun_skips_completed_trials(sweep_file: Path, tmp_path: Path):
    first = run_sweep(sweep_file, tmp_path / "s", "local", workers=1, progress=False)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "s" / "trials").glob("*/result.json")}
    assert len(stamps) == 4
    again = run_sweep(sweep_file, tmp_path / "s", "local", workers=1, progress=False)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert numbers(first) == numbers(again)


def test_invalid_trial_is_reported_and_the_rest_complete(tmp_path: Path):
    path = tmp_path / "bad.toml"
    path.write_text(
        SWEEP.replace(
            'overrides = [["epsilon_decay_episodes=30"]]',
            'overrides = [["epsilon_decay_episodes=30"], ["alpha=fast"]]',
        )
    )
    payload = run_sweep(path, tmp_path / "out", "local", workers=2, progress=False)
    assert len(payload["errors"]) == 4
    assert all("alpha" in e["error"] for e in payload["errors"])
    ok = [t for t in payload["trials"] if "error" not in t]
    assert len(ok) == 4
    assert "Failed trials" in (tmp_path / "out" / "sweep.md").read_text()


def test_sweep_file_errors(tmp_path: Path):
    path = tmp_path / "s.toml"
    path.write_text('algos = ["qlearning"]\nseeds = [-1]\n')
    with pytest.raises(ValueError, match="seeds must be"):
        load_sweep(path)
    path.write_text('colours = ["red"]\n')
    with pytest.raises(ValueError, match="unknown key 'colours'"):
        load_sweep(path)
    path.write_text(SWEEP)
    assert load_sweep(path)["episodes"] == 60


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_workers_exit_when_the_sweep_is_killed(tmp_path: Path):
    import os
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "long.toml"
    path.write_text('algos = ["dqn"]\nmaps = ["paper10"]\nseeds = [0, 1]\nepisodes = 5000\n')
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dronenav_mj", "sweep", str(path), "--workers", "2",
         "--out", str(out), "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    try:
        failsafe = time.monotonic() + 900  # events, not durations: only a hung child hits it
        while len(list((out / "trials").glob(".*.partial"))) < 2:
            assert proc.poll() is None and time.monotonic() < failsafe
            time.sleep(0.2)
        assert len(live_members(proc.pid)) >= 3  # the sweep and its two workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        while live_members(proc.pid) and time.monotonic() < failsafe:
            time.sleep(0.2)
        assert live_members(proc.pid) == []
    finally:
        for pid in live_members(proc.pid):
            os.kill(pid, signal.SIGKILL)
