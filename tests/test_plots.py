"""`make_plots` / `dronenav-mj plot`: every figure a valid PNG; grouping, paths and errors."""

import json
import shutil
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest
from matplotlib import image as mpimg

import dronenav_mj  # noqa: F401
from dronenav_mj.cli import main
from dronenav_mj.plots import (
    FIGURES,
    greedy_path,
    group_runs,
    load_run,
    make_plots,
    moving_average,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SMALL_TEXT = "...G\n.#..\n..#.\nS...\n"


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    import torch

    from dronenav_mj.train import RunConfig, train_run

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny nets: threads only add overhead
    root = tmp_path_factory.mktemp("runs")
    map_file = root / "small.txt"
    map_file.write_text(SMALL_TEXT)
    out = {}
    for seed in (0, 1):
        cfg = RunConfig(algo="qlearning", map=str(map_file), episodes=40, seed=seed)
        train_run(cfg, root / f"q{seed}", progress=False)
        out[f"q{seed}"] = root / f"q{seed}"
    cfg = RunConfig(
        algo="dqn",
        map=str(map_file),
        episodes=5,
        seed=0,
        agent={"learning_starts": 8, "batch_size": 8, "hidden": "16"},
        env={"max_episode_steps": 20},
    )
    train_run(cfg, root / "dqn", progress=False)
    torch.set_num_threads(threads)
    out["dqn"] = root / "dqn"
    return out


def assert_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = iio.imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img[..., :3].std() > 5  # not a blank canvas
    assert mpimg.imread(path).shape[:2] == img.shape[:2]


def test_every_figure_is_a_valid_png(tmp_path, runs):
    written = make_plots([runs["q0"], runs["q1"], runs["dqn"]], tmp_path / "figs")
    assert [p.name for p in written] == list(FIGURES)
    for path in written:
        assert_png(path)
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(FIGURES)


def test_cli_plot_prints_the_files(tmp_path, runs, capsys):
    assert main(["plot", str(runs["q0"]), "--out", str(tmp_path / "p")]) == 0
    printed = capsys.readouterr().out.split()
    assert len(printed) == len(FIGURES) and all(Path(p).is_file() for p in printed)


def test_seeds_of_one_experiment_are_one_group(runs):
    groups = group_runs([load_run(runs["q0"]), load_run(runs["q1"]), load_run(runs["dqn"])])
    assert [len(g.runs) for g in groups] == [2, 1]
    assert groups[0].label == "qlearning, 2 seeds" and groups[1].label == "dqn"
    assert groups[0].color != groups[1].color


def test_the_loss_figure_is_drawn_even_without_a_loss(tmp_path, runs):
    written = make_plots([runs["q0"]], tmp_path)
    assert_png(tmp_path / "fig3_loss.png")
    assert tmp_path / "fig3_loss.png" in written


def test_greedy_path_comes_from_eval_json_when_present(tmp_path, runs):
    run = tmp_path / "q"
    shutil.copytree(runs["q0"], run)
    cells = [[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2], [3, 3]]
    rollout = {"start": [0, 0], "goal": [3, 3], "success": True, "cells": cells}
    (run / "eval.json").write_text(json.dumps({"world": "grid", "rollouts": [rollout]}))
    path = greedy_path(load_run(run))
    assert path["cells"] == [tuple(c) for c in cells] and path["outcome"] == "success"
    assert "eval.json" in path["source"]
    (run / "eval.json").unlink()
    rolled = greedy_path(load_run(run))
    assert rolled["cells"][0] == (0, 0) and "rollout" in rolled["source"]


def test_moving_average_is_trailing_and_skips_nans():
    v = np.array([1.0, 3.0, np.nan, 5.0, 7.0])
    np.testing.assert_allclose(moving_average(v, 2), [1.0, 2.0, 3.0, 5.0, 6.0])
    assert np.isnan(moving_average(np.array([np.nan, np.nan]), 3)).all()


def test_missing_or_empty_run_dirs_are_clear_errors(tmp_path, runs):
    with pytest.raises(ValueError, match="not found"):
        make_plots([tmp_path / "nope"], tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty"):
        make_plots([tmp_path / "empty"], tmp_path / "out")
    partial = tmp_path / "partial"
    partial.mkdir()
    shutil.copy(runs["q0"] / "config.json", partial / "config.json")
    with pytest.raises(ValueError, match="metrics.csv"):
        make_plots([partial], tmp_path / "out")
    (partial / "metrics.csv").write_text("episode,return,success,collision\n")
    with pytest.raises(ValueError, match="no episodes"):
        make_plots([partial], tmp_path / "out")
    with pytest.raises(ValueError, match="no run"):
        make_plots([], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_plot_error_is_exit_code_2(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "run directory not found" in capsys.readouterr().err
