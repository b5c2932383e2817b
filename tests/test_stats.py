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


@pytest.mark.filterwarnings("ignore::FutureWarning")  # arch, inside rliable
def test_agrees_with_the_rliable_package():
    """Point estimates equal rliable's; bootstrap CIs agree within Monte-Carlo error."""
    rly = pytest.importorskip("rliable.library")
    metrics = pytest.importorskip("rliable.metrics")
    from dronenav_mj.stats import interval_estimates, performance_profile

    rng = np.random.default_rng(5)
    x, y = rng.normal(1.0, 1.0, size=(10, 3)), rng.normal(0.5, 1.0, size=(10, 3))
    assert iqm(x) == pytest.approx(metrics.aggregate_iqm(x), abs=1e-12)
    assert probability_of_improvement(x, y) == pytest.approx(
        metrics.probability_of_improvement(x, y), abs=1e-12
    )
    ours = interval_estimates(x, reps=20_000, seed=1)
    points, cis = rly.get_interval_estimates(
        {"x": x},
        lambda s: np.array([metrics.aggregate_iqm(s), metrics.aggregate_mean(s)]),
        reps=20_000,
        random_state=np.random.RandomState(1),
    )
    for k, name in enumerate(("iqm", "mean")):
        assert ours[name][0] == pytest.approx(points["x"][k], abs=1e-12)
        assert ours[name][1:] == pytest.approx(tuple(cis["x"][:, k]), abs=0.02)
    taus = np.linspace(-1.0, 3.0, 9)
    frac, lo, hi = performance_profile(x, taus, reps=5_000, seed=2)
    dists, bands = rly.create_performance_profile({"x": x}, taus, reps=5_000)
    np.testing.assert_allclose(frac, dists["x"], atol=1e-12)
    # band ends move in steps of 1/30 (30 scores) and rliable draws unseeded: two steps
    np.testing.assert_allclose(lo, bands["x"][0], atol=0.07)
    np.testing.assert_allclose(hi, bands["x"][1], atol=0.07)
    assert bootstrap_ci(x, iqm, reps=2000, seed=3)[1:] == pytest.approx(ours["iqm"][1:], abs=0.04)


def test_curves_and_profiles_by_hand():
    from dronenav_mj.stats import iqm_curve, performance_profile

    curves = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 3.0], [0.0, 100.0]])
    point, lo, hi = iqm_curve(curves, reps=500)
    np.testing.assert_allclose(point, [0.0, 2.0])  # middle two of 1, 1, 3, 100
    assert lo[0] == hi[0] == 0.0 and lo[1] <= 2.0 <= hi[1]
    frac, _, _ = performance_profile([0.1, 0.5, 0.9, 1.0], [0.0, 0.5, 0.95], reps=100)
    np.testing.assert_allclose(frac, [1.0, 0.5, 0.25])  # strictly above τ
    frac, _, _ = performance_profile([1.0, 1.2, 3.0], [1.0, 2.0], reps=100, higher_is_better=False)
    np.testing.assert_allclose(frac, [1 / 3, 2 / 3])  # at or below τ
