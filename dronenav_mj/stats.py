"""Statistics across seeds: mean ± std, IQM with stratified-bootstrap CIs, probability of improvement."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Statistic = Callable[[np.ndarray], float]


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
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Point estimate and percentile CI; runs are resampled within each task (stratified)."""
    arr = _as_2d(scores)
    runs, tasks = arr.shape
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, runs, size=(reps, runs, tasks))
    samples = np.take_along_axis(arr[None, :, :].repeat(reps, 0), idx, axis=1)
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
    reps: int = 2000,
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


def describe(scores: np.ndarray | list, seed: int = 0, reps: int = 2000) -> dict[str, float]:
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
