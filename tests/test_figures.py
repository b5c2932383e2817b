"""rliable-style figures from real (tiny) trials: four PNGs with drawn content."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dronenav_mj.experiments.figures import FIGURES, make_rliable_figures
from dronenav_mj.experiments.runner import EvalSpec, Trial, run_trials
from dronenav_mj.runlog import tensorboard_available

TINY = "...G\n.#..\n....\nS...\n"


def test_figures_from_tiny_trials(tmp_path: Path) -> None:
    import imageio.v3 as iio

    grid = tmp_path / "tiny.txt"
    grid.write_text(TINY)
    pairs = [[[0, 1], [2, 3]], [[1, 0], [3, 1]]]
    trials = []
    for algo in ("qlearning", "dqn"):
        for seed in range(3):
            run = dict(algo=algo, map=str(grid), episodes=40, seed=seed, obs_mode="relative")
            if algo == "dqn":
                run["agent"] = {"learning_starts": "50", "epsilon_decay_steps": "300"}
            tags = dict(group="main", algo=algo, obs="relative", seed=seed)
            evals = [EvalSpec("train_pair"), EvalSpec("heldout", pairs=pairs)]
            trials.append(Trial(f"main-{algo}-s{seed}", run, evals, 10, None, tags))
    results = run_trials(trials, tmp_path / "runs", progress=False)
    assert not [r for r in results if "error" in r]
    events = list((tmp_path / "runs" / "main-dqn-s0").glob("events.out.tfevents.*"))
    assert bool(events) == tensorboard_available()  # every trial logs its own scalars
    payload = {"trials": results, "profile": {"episodes": 40}}
    written = make_rliable_figures(payload, tmp_path / "runs", tmp_path / "figs")
    assert [p.name for p in written] == list(FIGURES)
    for path in written:
        img = iio.imread(path)
        assert img.shape[0] > 200 and img.shape[1] > 400
        # drawn content: many distinct colours, not an empty canvas
        assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 50, path.name
