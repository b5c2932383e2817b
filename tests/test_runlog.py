"""Live run logs: metrics.csv grows every episode (resume-safe), TensorBoard scalars by CleanRL tags."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest

from dronenav_mj.runlog import episodes_logged
from dronenav_mj.train import RunConfig, partial_dir, train_run

TINY = "...G\n.#..\n....\nS...\n"


class Stop(RuntimeError):
    """Raised from the episode hook to interrupt a run after its checkpoint."""


def _cfg(tmp_path: Path, algo: str = "qlearning", episodes: int = 30) -> RunConfig:
    path = tmp_path / "tiny.txt"
    path.write_text(TINY)
    return RunConfig(algo=algo, map=str(path), episodes=episodes, seed=3)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def _scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_metrics_csv_grows_during_the_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    seen: list[int] = []
    train_run(
        _cfg(tmp_path),
        out,
        progress=False,
        on_episode=lambda row, agent: seen.append(episodes_logged(partial_dir(out))),
        tensorboard=False,
    )
    # the hook runs before the row is appended: it sees every earlier episode on disk
    assert seen == list(range(30))
    assert episodes_logged(out) == 30
    assert not list(out.glob("events.out.tfevents.*"))


def test_tensorboard_scalars_use_cleanrl_tags(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    out = tmp_path / "run"
    cfg = replace(_cfg(tmp_path, "dqn", 12), agent={"learning_starts": "20", "batch_size": "8"})
    train_run(cfg, out, progress=False, checkpoint_every=5)
    assert len(list(out.glob("events.out.tfevents.*"))) == 1
    scalars = _scalars(out)
    for tag in (
        "charts/episodic_return",
        "charts/episodic_length",
        "charts/epsilon",
        "charts/success_rate",
        "charts/collision_rate",
        "charts/SPS",
    ):
        assert len(scalars[tag]) == 12, tag
    rows = _rows(out / "metrics.csv")
    assert [s for s, _ in scalars["charts/episodic_return"]] == [int(r["env_steps"]) for r in rows]
    assert [round(v, 4) for _, v in scalars["charts/episodic_return"]] == [
        round(float(r["return"]), 4) for r in rows
    ]
    learned = [r for r in rows if r["loss"] != "nan"]
    assert learned and len(scalars["losses/td_loss"]) == len(learned)


def test_a_resumed_run_logs_like_an_uninterrupted_one(tmp_path: Path) -> None:
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    train_run(_cfg(tmp_path), whole, progress=False, checkpoint_every=10)

    def stop_at_25(row: dict, agent: object) -> None:
        if row["episode"] == 25:
            raise Stop

    with pytest.raises(Stop):
        train_run(_cfg(tmp_path), cut, progress=False, on_episode=stop_at_25, checkpoint_every=10)
    assert episodes_logged(partial_dir(cut)) == 24
    train_run(None, cut, progress=False, resume=True, checkpoint_every=10)
    assert _rows(cut / "metrics.csv") == _rows(whole / "metrics.csv")
    if pytest.importorskip("tensorboard"):
        got, want = _scalars(cut), _scalars(whole)
        assert sorted(got) == sorted(want)
        for tag in ("charts/episodic_return", "charts/success_rate"):
            assert got[tag] == want[tag], tag


def test_lockstep_seeds_log_live_per_run(tmp_path: Path) -> None:
    from dronenav_mj.lockstep import train_seeds
    from dronenav_mj.runlog import tensorboard_available

    out = tmp_path / "seeds"
    seen: list[int] = []
    cfg = _cfg(tmp_path, episodes=15)
    train_seeds(cfg, [0, 1], out, progress=False)
    for seed in (0, 1):
        run = out / f"seed-{seed}"
        seen.append(episodes_logged(run))
        assert bool(list(run.glob("events.out.tfevents.*"))) == tensorboard_available()
    assert seen == [15, 15]


def test_reproduce_progress_counts_episodes_of_running_trials(tmp_path: Path) -> None:
    from dronenav_mj.experiments.runner import EpisodeProgress
    from dronenav_mj.runlog import METRIC_COLUMNS, RunLog

    done, running = tmp_path / "done", partial_dir(tmp_path / "running")
    for path, n in ((done, 10), (running, 4)):
        path.mkdir()
        log = RunLog(path, [], tensorboard=False)
        for k in range(n):
            log.episode({c: 0 for c in METRIC_COLUMNS} | {"episode": k + 1})
    dicts = [
        {"name": "done", "run": {"episodes": 10}},
        {"name": "running", "run": {"episodes": 30}},
        {"name": "waiting", "run": {"episodes": 30}},
    ]
    bar = EpisodeProgress(dicts, str(tmp_path), False, "episodes")
    assert (bar.bar.n, bar.bar.total) == (14, 70)
    bar.finished(1)
    assert bar.bar.n == 40
    bar.close()
