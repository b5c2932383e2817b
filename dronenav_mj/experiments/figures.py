"""rliable-style figures across seeds: IQM learning curves, performance profiles, probability of
improvement and interval estimates (Agarwal et al. 2021), from a reproduction's trials."""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.experiments.claims import FAILED_PATH_RATIO, claim_scores
from dronenav_mj.plots import COLORS, DPI, save_png
from dronenav_mj.stats import (
    interval_estimates,
    iqm_curve,
    performance_profile,
    probability_of_improvement_ci,
)

FIGURES = (
    "rliable_curves.png",
    "rliable_profiles.png",
    "rliable_improvement.png",
    "rliable_intervals.png",
)
REPS = 50_000
"""Bootstrap resamples of the interval and improvement figures (scripts/bootstrap_reps.py)."""
CURVE_REPS = 2_000
"""Resamples per point of the learning-curve bands and profiles (drawn, not printed)."""
PATH_RATIO = f"path ratio (failed = {FAILED_PATH_RATIO:g})"
CURVE_POINTS = 40
"""Points per learning curve (the training return is averaged over windows between them)."""


def _figure(width: float, height: float, ncols: int) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    return fig, np.atleast_1d(fig.subplots(1, ncols))


def _groups(payload: dict[str, Any]) -> dict[str, list[dict]]:
    """Successful head-to-head trials by "algo (obs)", in trial order."""
    out: dict[str, list[dict]] = defaultdict(list)
    for t in payload["trials"]:
        tags = t.get("tags", {})
        if "error" not in t and tags.get("group") == "main":
            out[f"{tags.get('algo')} ({tags.get('obs')})"].append(t)
    return dict(out)


def _metrics(run_dir: Path) -> dict[str, np.ndarray]:
    with (run_dir / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    cols = ("episode", "return", "greedy_success")
    return {c: np.array([float(r.get(c) or "nan") for r in rows], dtype=np.float64) for c in cols}


def _curves(trials: list[dict], runs: Path) -> dict[str, np.ndarray] | None:
    """Per-run curves of a group, cut to its shortest run: the training return averaged over
    windows (`episodes`, `returns` [runs, points]) and the periodic greedy evaluations
    (`eval_episodes`, `greedy` [runs, evals])."""
    data = [
        _metrics(runs / t["name"]) for t in trials if (runs / t["name"] / "metrics.csv").is_file()
    ]
    if not data:
        return None
    n = min(len(d["episode"]) for d in data)
    edges = np.linspace(0, n, min(CURVE_POINTS, n) + 1).astype(int)
    evaluated = ~np.isnan(data[0]["greedy_success"][:n])
    return {
        "episodes": edges[1:],
        "returns": np.array(
            [[d["return"][a:b].mean() for a, b in zip(edges, edges[1:])] for d in data]
        ),
        "eval_episodes": np.flatnonzero(evaluated) + 1,
        "greedy": np.array([d["greedy_success"][:n][evaluated] for d in data]),
    }


def _band(ax: Any, x: np.ndarray, curves: np.ndarray, color: str, label: str) -> None:
    point, lo, hi = iqm_curve(curves, reps=CURVE_REPS)
    ax.plot(x, point, color=color, label=label)
    ax.fill_between(x, lo, hi, color=color, alpha=0.2, linewidth=0)


def _learning_curves(groups: dict[str, list[dict]], runs: Path, path: Path) -> Path | None:
    fig, (ax_ret, ax_succ) = _figure(11, 4, 2)
    drawn = False
    for i, (label, trials) in enumerate(groups.items()):
        got = _curves(trials, runs)
        if got is None:
            continue
        color = COLORS[i % len(COLORS)]
        runs_drawn = got["returns"].shape[0]
        _band(ax_ret, got["episodes"], got["returns"], color, f"{label}, {runs_drawn} runs")
        if got["eval_episodes"].size:
            _band(ax_succ, got["eval_episodes"], got["greedy"], color, label)
        drawn = True
    if not drawn:
        return None
    ax_ret.set(xlabel="episode", ylabel="training return (window mean)", title="IQM return")
    ax_succ.set(xlabel="episode", ylabel="greedy success (train pair)", title="IQM greedy success")
    ax_succ.set_ylim(-0.05, 1.05)
    ax_ret.legend(fontsize=8)
    for ax in (ax_ret, ax_succ):
        ax.grid(alpha=0.3)
    fig.suptitle("IQM across seeds, stratified-bootstrap 95% bands")
    return save_png(fig, path)


def _scores(trials: list[dict], budget: int) -> dict[str, np.ndarray]:
    cs = [claim_scores(t, budget) for t in trials]
    train = [(t.get("evals") or {}).get("train_pair", {}).get("success_rate") for t in trials]
    return {
        "greedy success (train pair)": np.array([math.nan if v is None else v for v in train]),
        "greedy success (held-out pairs)": np.array([c["heldout_success"] for c in cs]),
        PATH_RATIO: np.array([c["path_ratio"] for c in cs]),
        "episodes to solve": np.array([c["episodes_to_solve"] for c in cs]),
    }


def _clean(values: np.ndarray) -> np.ndarray:
    return values[~np.isnan(values)]


def _profiles(scores: dict[str, dict[str, np.ndarray]], path: Path) -> Path:
    fig, (ax_s, ax_p) = _figure(11, 4, 2)
    for i, (label, s) in enumerate(scores.items()):
        color = COLORS[i % len(COLORS)]
        for ax, key, taus, higher in (
            (ax_s, "greedy success (held-out pairs)", np.linspace(0, 1, 101), True),
            (ax_p, PATH_RATIO, np.linspace(1, 3, 101), False),
        ):
            values = _clean(s[key])
            if not values.size:
                continue
            frac, lo, hi = performance_profile(
                values, taus, reps=CURVE_REPS, higher_is_better=higher
            )
            ax.plot(taus, frac, color=color, label=label)
            ax.fill_between(taus, lo, hi, color=color, alpha=0.15, linewidth=0)
    ax_s.set(xlabel="τ", ylabel="fraction of runs with success > τ", title="held-out success")
    ax_p.set(
        xlabel="τ",
        ylabel="fraction of runs with path ratio ≤ τ",
        title="path ratio (train pair; failed runs never count)",
    )
    for ax in (ax_s, ax_p):
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    ax_s.legend(fontsize=8)
    fig.suptitle("Performance profiles, stratified-bootstrap 95% bands")
    return save_png(fig, path)


def _improvement(scores: dict[str, dict[str, np.ndarray]], path: Path) -> Path | None:
    """P(X better than Y) on the path ratio for every algorithm against Q-learning, same obs."""
    pairs = []
    for label, s in scores.items():
        algo, obs = label.split(" (")
        base = f"qlearning ({obs}"
        if algo == "qlearning" or base not in scores:
            continue
        x, y = _clean(s[PATH_RATIO]), _clean(scores[base][PATH_RATIO])
        if x.size and y.size:
            p, lo, hi = probability_of_improvement_ci(-x, -y, reps=REPS)
            pairs.append((f"P({label} < {base} path ratio)", p, lo, hi))
    if not pairs:
        return None
    fig, (ax,) = _figure(8, 0.6 * len(pairs) + 1.4, 1)
    for i, (_, p, lo, hi) in enumerate(pairs):
        ax.barh(i, hi - lo, left=lo, height=0.5, color=COLORS[i % len(COLORS)], alpha=0.6)
        ax.plot([p, p], [i - 0.25, i + 0.25], color="k")
    ax.set_yticks(range(len(pairs)), [t for t, *_ in pairs], fontsize=8)
    ax.axvline(0.5, color="0.5", linestyle="--", linewidth=1)
    ax.set(xlim=(0, 1), xlabel="probability of improvement (95% CI)")
    return save_png(fig, path)


def _intervals(scores: dict[str, dict[str, np.ndarray]], path: Path) -> Path:
    metrics = list(next(iter(scores.values())))
    labels = list(scores)
    fig, axes = _figure(3.2 * len(metrics), 0.5 * len(labels) + 1.6, len(metrics))
    for ax, metric in zip(axes, metrics):
        for i, label in enumerate(labels):
            values = _clean(scores[label][metric])
            if not values.size:
                continue
            est = interval_estimates(values, reps=REPS)
            for offset, (name, marker) in ((0.15, ("iqm", "o")), (-0.15, ("mean", "s"))):
                p, lo, hi = est[name]
                ax.plot([lo, hi], [i + offset] * 2, color=COLORS[i % len(COLORS)], linewidth=3)
                ax.plot([p], [i + offset], marker=marker, color="k", markersize=4)
        ax.set_yticks(range(len(labels)), labels if ax is axes[0] else [""] * len(labels))
        ax.set_title(metric, fontsize=9)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("IQM (circle) and mean (square) with stratified-bootstrap 95% CIs")
    return save_png(fig, path)


def make_rliable_figures(payload: dict[str, Any], runs: Path, out: Path) -> list[Path]:
    """The four figures of the head-to-head trials into `out`; the paths written."""
    groups = _groups(payload)
    if not groups:
        return []
    out.mkdir(parents=True, exist_ok=True)
    budget = int(payload["profile"]["episodes"])
    scores = {label: _scores(trials, budget) for label, trials in groups.items()}
    written = [
        _learning_curves(groups, runs, out / FIGURES[0]),
        _profiles(scores, out / FIGURES[1]),
        _improvement(scores, out / FIGURES[2]),
        _intervals(scores, out / FIGURES[3]),
    ]
    return [p for p in written if p is not None]
