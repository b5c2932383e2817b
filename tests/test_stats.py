"""Statistics against hand-computed values and known distributions."""

import numpy as np
import pytest

from dronenav_mj.stats import (
    bootstrap_ci,
    describe,
    iqm,
    mean_std,
    probability_of_improvement,
    probability_of_improvement_ci,
)


def test_iqm_by_hand():
    # 8 values: drop the two lowest and two highest, mean of 3,4,5,6
    assert iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)
    assert iqm([5.0]) == 5.0
    assert iqm([[1, 2], [3, 4]]) == pytest.approx(2.5)  # all scores pooled


def test_mean_std_by_hand():
    mean, std = mean_std([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5 and std == pytest.approx(np.sqrt(5 / 3))
    assert mean_std([3.0]) == (3.0, 0.0)


def test_probability_of_improvement_by_hand():
    assert probability_of_improvement([2, 3], [1, 1]) == 1.0
    assert probability_of_improvement([1, 1], [2, 3]) == 0.0
    # pairs: (1,1) tie, (1,2) loss, (3,1) win, (3,2) win -> (2 + 0.5) / 4
    assert probability_of_improvement([1, 3], [1, 2]) == pytest.approx(0.625)
    two_tasks = probability_of_improvement([[1, 0], [1, 0]], [[0, 1], [0, 1]])
    assert two_tasks == pytest.approx(0.5)


def test_bootstrap_ci_covers_the_true_mean():
    rng = np.random.default_rng(0)
    covered = 0
    trials = 120
    for t in range(trials):
        sample = rng.normal(1.0, 2.0, size=40)
        _, lo, hi = bootstrap_ci(sample, np.mean, reps=400, seed=t)
        covered += lo <= 1.0 <= hi
    # nominal 95%; the percentile bootstrap at n=40 runs a little under it
    assert 0.85 <= covered / trials <= 0.99


def test_bootstrap_is_stratified_and_seeded():
    scores = np.array([[0.0, 10.0], [0.0, 10.0], [0.0, 10.0]])
    point, lo, hi = bootstrap_ci(scores, np.mean, reps=200, seed=1)
    assert point == lo == hi == 5.0  # each task keeps its own runs: no spread at all
    assert bootstrap_ci([1, 2, 3, 9], reps=300, seed=4) == bootstrap_ci(
        [1, 2, 3, 9], reps=300, seed=4
    )


def test_probability_of_improvement_ci_brackets_the_estimate():
    rng = np.random.default_rng(2)
    x, y = rng.normal(1, 1, 20), rng.normal(0, 1, 20)
    p, lo, hi = probability_of_improvement_ci(x, y, reps=300)
    assert lo <= p <= hi and p > 0.6


def test_describe_keys():
    d = describe([1.0, 2.0, 3.0, 4.0], reps=100)
    assert set(d) == {"n", "mean", "std", "iqm", "iqm_lo", "iqm_hi"} and d["n"] == 4
