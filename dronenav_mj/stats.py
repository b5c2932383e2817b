"""Statistics across seeds: mean ± std, IQM with stratified-bootstrap CIs, probability of improvement."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Statistic = Callable[[np.ndarray], float]

DEFAULT_REPS = 50_000
"""Bootstrap resamples of reported intervals: stable third digits (scripts/bootstrap_reps.py)."""


def _as_2d(scores: np.ndarray | list) -> np.ndarray:
    """Scores as [runs, tasks] (a 1-D array is one task)."""
    arr = np.asarray(scores, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ValueError(
            f"scores must be a non-empty [runs] or [runs, tasks] array, got shape {arr.shape}"
        )
    return arr


def mean_std(scores: np.ndarray | list) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1; 0 for one run) over all scores."""
    arr = np.asarray(scores, dtype=np.float64).ravel()
    std = float(arr.std(ddof=1)) if arr.size > 1 else 0.0
    return float(arr.mean()), std


def iqm(scores: np.ndarray | list) -> float:
    """Interquartile mean: the mean of the middle 50% of all scores (25% trimmed each side)."""
    arr = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    n = arr.size
    if n == 0:
        raise ValueError("iqm of no scores")
    cut = int(0.25 * n)
    return float(arr[cut : n - cut].mean())


def bootstrap_ci(
    scores: np.ndarray | list,
    statistic: Statistic = iqm,
    reps: int = DEFAULT_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Point estimate and percentile CI; runs are resampled within each task (stratified)."""
    arr = _as_2d(scores)
    samples = _resample(arr, reps, np.random.default_rng(seed))
    if statistic is iqm:
        stats = iqm_batch(samples)
    elif statistic is np.mean:
        stats = samples.reshape(reps, -1).mean(axis=1)
    else:
        stats = np.array([statistic(s) for s in samples])
    lo, hi = np.quantile(stats, [(1 - confidence) / 2, 1 - (1 - confidence) / 2])
    return float(statistic(arr)), float(lo), float(hi)


def probability_of_improvement(x: np.ndarray | list, y: np.ndarray | list) -> float:
    """P(X > Y) + ½·P(X = Y) over all run pairs, averaged over tasks ([runs, tasks] arrays)."""
    xa, ya = _as_2d(x), _as_2d(y)
    if xa.shape[1] != ya.shape[1]:
        raise ValueError(f"x has {xa.shape[1]} tasks, y has {ya.shape[1]}")
    per_task = []
    for t in range(xa.shape[1]):
        diff = xa[:, t][:, None] - ya[:, t][None, :]
        per_task.append(float((diff > 0).mean() + 0.5 * (diff == 0).mean()))
    return float(np.mean(per_task))


def probability_of_improvement_ci(
    x: np.ndarray | list,
    y: np.ndarray | list,
    reps: int = DEFAULT_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Probability of improvement with a stratified-bootstrap percentile CI (both sides resampled)."""
    xa, ya = _as_2d(x), _as_2d(y)
    if xa.shape[1] != ya.shape[1]:
        raise ValueError(f"x has {xa.shape[1]} tasks, y has {ya.shape[1]}")
    rng = np.random.default_rng(seed)
    xs = np.take_along_axis(xa[None], rng.integers(0, xa.shape[0], size=(reps, *xa.shape)), 1)
    ys = np.take_along_axis(ya[None], rng.integers(0, ya.shape[0], size=(reps, *ya.shape)), 1)
    diff = xs[:, :, None, :] - ys[:, None, :, :]  # [reps, runs_x, runs_y, tasks]
    stats = ((diff > 0).mean(axis=(1, 2)) + 0.5 * (diff == 0).mean(axis=(1, 2))).mean(axis=1)
    lo, hi = np.quantile(stats, [(1 - confidence) / 2, 1 - (1 - confidence) / 2])
    return probability_of_improvement(xa, ya), float(lo), float(hi)


def describe(
    scores: np.ndarray | list, seed: int = 0, reps: int = DEFAULT_REPS
) -> dict[str, float]:
    """mean, std, iqm, iqm_lo, iqm_hi and n of a set of per-run scores."""
    mean, std = mean_std(scores)
    point, lo, hi = bootstrap_ci(scores, iqm, reps=reps, seed=seed)
    return {
        "n": int(np.asarray(scores).size),
        "mean": mean,
        "std": std,
        "iqm": point,
        "iqm_lo": lo,
        "iqm_hi": hi,
    }


def _resample(arr: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """[reps, runs, tasks] stratified bootstrap samples of a [runs, tasks] array."""
    idx = rng.integers(0, arr.shape[0], size=(reps, *arr.shape))
    return np.take_along_axis(arr[None], idx, axis=1)


def iqm_batch(samples: np.ndarray) -> np.ndarray:
    """IQM of each row of a [reps, ...] array (all scores of a row pooled)."""
    flat = np.sort(samples.reshape(samples.shape[0], -1), axis=1)
    n = flat.shape[1]
    cut = int(0.25 * n)
    return flat[:, cut : n - cut].mean(axis=1)


def _percentiles(stats: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.quantile(stats, [(1 - confidence) / 2, 1 - (1 - confidence) / 2], axis=0)
    return lo, hi


def interval_estimates(
    scores: np.ndarray | list, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """IQM and mean of [runs, tasks] scores, each with a stratified-bootstrap percentile CI."""
    arr = _as_2d(scores)
    samples = _resample(arr, reps, np.random.default_rng(seed))
    out = {}
    for name, point, stats in (
        ("iqm", iqm(arr), iqm_batch(samples)),
        ("mean", float(arr.mean()), samples.reshape(reps, -1).mean(axis=1)),
    ):
        lo, hi = _percentiles(stats, confidence)
        out[name] = (float(point), float(lo), float(hi))
    return out


def performance_profile(
    scores: np.ndarray | list,
    taus: np.ndarray | list,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
    higher_is_better: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fraction of runs scoring above each τ (at or below it when lower is better), with CIs."""
    arr = _as_2d(scores)
    t = np.asarray(taus, dtype=np.float64)

    def fraction(a: np.ndarray) -> np.ndarray:  # [..., runs, tasks] -> [..., taus]
        hit = a[..., None] > t if higher_is_better else a[..., None] <= t
        return hit.mean(axis=(-3, -2))

    lo, hi = _percentiles(fraction(_resample(arr, reps, np.random.default_rng(seed))), confidence)
    return fraction(arr), lo, hi


def iqm_curve(
    curves: np.ndarray | list, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM across runs at each point of [runs, points] curves, with stratified-bootstrap bands."""
    arr = np.asarray(curves, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ValueError(f"curves must be a non-empty [runs, points] array, got shape {arr.shape}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, arr.shape[0], size=(reps, arr.shape[0]))
    samples = np.sort(arr[idx], axis=1)  # [reps, runs, points]
    n = arr.shape[0]
    cut = int(0.25 * n)
    stats = samples[:, cut : n - cut].mean(axis=1)
    point = np.sort(arr, axis=0)[cut : n - cut].mean(axis=0)
    lo, hi = _percentiles(stats, confidence)
    return point, lo, hi
