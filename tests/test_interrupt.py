"""Ctrl-C and SIGTERM are a contract: train, reproduce, sweep and video stop at any point, leave
no process behind, write nothing half-done, and a rerun (or `--resume`) carries on."""

import csv
import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
from pausing import cli, default_sigint, live_members, start_paused, stop, wait_paused

TINY = "....G\n.#.#.\n.#...\n...#.\nS....\n"
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


@pytest.fixture(scope="module")
def tiny_map(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("map") / "tiny.txt"
    path.write_text(TINY)
    return path


def train_args(tiny_map: Path, out: Path) -> list[str]:
    return [
        "train", "--algo", "dqn", "--obs", "relative", "--map", str(tiny_map),
        "--episodes", "60", "--seed", "3", "--checkpoint-every", "10", "--no-progress",
        "--out", str(out),
    ]  # fmt: skip


def finish(proc: subprocess.Popen) -> tuple[int, str]:
    """Wait for the child and for every process of its session; its exit code and stderr."""
    try:
        stderr = proc.communicate(timeout=900)[1]
        failsafe = time.monotonic() + 900
        while live_members(proc.pid):
            assert time.monotonic() < failsafe, "processes of the command outlived it"
            time.sleep(0.05)
        return proc.returncode, stderr.decode() if stderr else ""
    finally:
        stop(proc)


def metrics(run: Path) -> list[dict]:
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    for r in rows:
        r.pop("wall_s")
    return rows


def carry_on(tiny_map: Path, out: Path) -> None:
    """Continue an interrupted `train`: --resume if it left a checkpoint, else run it again."""
    args = ["train", "--resume", str(out), "--no-progress"]
    if not (out.parent / f".{out.name}.partial" / "checkpoint.pt").is_file():
        args = train_args(tiny_map, out)
    done = subprocess.run(cli(*args), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def train_ref(tiny_map, tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("ref") / "run"
    subprocess.run(cli(*train_args(tiny_map, out)), check=True, capture_output=True)
    return metrics(out)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["int", "term"])
def test_train_stops_while_it_imports(tmp_path, tiny_map, train_ref, sig):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        cli(*train_args(tiny_map, out)),
        stderr=subprocess.PIPE,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    proc.send_signal(sig)  # wherever it is: starting Python, importing, or already training
    code, stderr = finish(proc)
    if "Traceback" in stderr:  # Ctrl-C while Python imports the package: Python's own report
        assert sig == signal.SIGINT and stderr.strip().endswith("KeyboardInterrupt")
        assert code in (1, -sig)
    else:
        assert code in (EXIT[sig], -sig)
    carry_on(tiny_map, out)
    assert metrics(out) == train_ref


@pytest.mark.parametrize(
    "target, file, nth, when, sig",
    [
        ("dronenav_mj.train:save_checkpoint", "checkpoint.pt", 1, "after", signal.SIGINT),
        ("dronenav_mj.train:save_checkpoint", "checkpoint.pt", 3, "before", signal.SIGTERM),
        ("dronenav_mj.train:atomic_write_bytes", "metrics.csv", 1, "before", signal.SIGTERM),
    ],
    ids=["training-int", "between-checkpoints-term", "writing-term"],
)
def test_train_stops_and_resumes(tmp_path, tiny_map, train_ref, target, file, nth, when, sig):
    out = tmp_path / "run"
    proc, markers = start_paused(cli(*train_args(tiny_map, out)), tmp_path, target, file, nth, when)
    wait_paused(proc, markers)
    proc.send_signal(sig)
    code, stderr = finish(proc)
    assert code == EXIT[sig] and "interrupted" in stderr and "Traceback" not in stderr
    assert not out.exists() and not list(tmp_path.rglob("*.tmp"))
    carry_on(tiny_map, out)
    assert metrics(out) == train_ref


def test_reproduce_stops_its_workers_while_they_evaluate(tmp_path):
    out = tmp_path / "repro"
    argv = cli(
        "reproduce", "--profile", "tiny", "--workers", "2", "--no-video", "--no-progress",
        "--out", str(out),
    )  # fmt: skip
    proc, markers = start_paused(argv, tmp_path, "dronenav_mj.evaluate:evaluate", when="before")
    wait_paused(proc, markers, count=2)  # both workers are in their first greedy evaluation
    proc.send_signal(signal.SIGTERM)
    code, stderr = finish(proc)  # ...which also waits for the workers to be gone
    assert code == 143 and "Traceback" not in stderr
    timing = json.loads((out / "timing.json").read_text())
    assert timing["complete"] is False and timing["invocations"][0]["wall_s"] > 0
    assert not list(out.rglob("*.tmp")) and not (out / "results.json").exists()
    again = subprocess.run(argv[:-2] + ["--out", str(out)], capture_output=True)
    assert again.returncode == 0, again.stderr.decode()
    assert json.loads((out / "results.json").read_text())["errors"] == []


def test_sweep_stops_its_workers_and_a_rerun_finishes_the_same(tmp_path, tiny_map):
    spec = tmp_path / "sweep.toml"
    spec.write_text(f'algos = ["dqn"]\nmaps = ["{tiny_map}"]\nseeds = [0, 1]\nepisodes = 150\n')

    def sweep(out: Path) -> list[str]:
        return cli(
            "sweep", str(spec), "--workers", "2", "--group-size", "1", "--no-progress",
            "--out", str(out),
        )  # fmt: skip

    subprocess.run(sweep(tmp_path / "ref"), check=True, capture_output=True)
    out = tmp_path / "out"
    proc, markers = start_paused(
        sweep(out), tmp_path, "dronenav_mj.train:save_checkpoint", "checkpoint.pt"
    )
    wait_paused(proc, markers, count=2)  # both workers have written their first checkpoint
    proc.send_signal(signal.SIGINT)
    code, stderr = finish(proc)
    assert code == 130 and "Traceback" not in stderr
    assert len(list((out / "trials").glob(".*.partial/checkpoint.pt"))) == 2
    subprocess.run(sweep(out), check=True, capture_output=True)

    def trials(root: Path) -> list[dict]:
        return json.loads((root / "sweep.json").read_text())["trials"]

    assert trials(out) == trials(tmp_path / "ref")


def test_video_stops_while_it_writes_and_leaves_no_file(tmp_path, tiny_map):
    video = tmp_path / "videos" / "flight.mp4"
    argv = cli(
        "video", "--policy", "astar", "--world", "physics", "--map", str(tiny_map),
        "--out", str(video), "--size", "64x48", "--no-progress",
    )  # fmt: skip
    target = "dronenav_mj.video:VideoWriter.append"
    proc, markers = start_paused(argv, tmp_path, target, nth=5, when="before")
    wait_paused(proc, markers)
    proc.send_signal(signal.SIGTERM)
    code, stderr = finish(proc)  # the encoder child too
    assert code == 143 and "Traceback" not in stderr
    assert list(video.parent.iterdir()) == []  # neither the video nor its temp file
    again = subprocess.run(argv, capture_output=True)
    assert again.returncode == 0 and video.stat().st_size > 0
