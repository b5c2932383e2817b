"""The paper's claims, the evidence for each from per-seed results, and a verdict from the numbers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dronenav_mj.stats import bootstrap_ci, iqm, probability_of_improvement_ci

FAILED_PATH_RATIO = 10.0
"""The path ratio a run scores when its greedy policy does not reach the goal."""

HOLDS, DOES_NOT_HOLD, INCONCLUSIVE = "holds", "does not hold", "inconclusive"


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: DQN's `metric` is better than Q-learning's in direction `higher`."""

    key: str
    text: str
    metric: str
    higher_is_better: bool


CLAIMS = (
    Claim(
        "convergence",
        "DQN converges faster (episodes until the greedy policy stays solved)",
        "episodes_to_solve",
        False,
    ),
    Claim("reward", "DQN reaches a higher mean training reward", "mean_return", True),
    Claim("collisions", "DQN has a lower collision rate during training", "collision_rate", False),
    Claim("paths", "DQN finds shorter paths (greedy length / A* optimum)", "path_ratio", False),
    Claim(
        "generalization",
        "DQN generalizes better to unseen start/goal pairs (success rate)",
        "heldout_success",
        True,
    ),
    Claim(
        "variance",
        "DQN's training reward has the higher variance (std of episode returns)",
        "return_std",
        True,
    ),
)


def verdict(
    x: list[float], y: list[float], higher_is_better: bool, seed: int = 0
) -> dict[str, Any]:
    """Compare per-seed scores of X (DQN) and Y (Q-learning): P(X better) with a 95% CI, and a verdict.

    holds: the CI of P(X better than Y) lies above ½; does not hold: its upper end is at or below
    ½ (X is not better); inconclusive otherwise.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.size == 0 or ya.size == 0:
        return {"verdict": INCONCLUSIVE, "reason": "no runs", "p_better": None}
    sign = 1.0 if higher_is_better else -1.0
    p, lo, hi = probability_of_improvement_ci(sign * xa, sign * ya, seed=seed)
    if lo > 0.5:
        v = HOLDS
    elif hi <= 0.5:
        v = DOES_NOT_HOLD
    else:
        v = INCONCLUSIVE
    return {
        "verdict": v,
        "p_better": p,
        "p_better_ci": [lo, hi],
        "x_iqm_ci": list(_iqm_ci(xa, seed)),
        "y_iqm_ci": list(_iqm_ci(ya, seed)),
        "x_mean": float(xa.mean()),
        "y_mean": float(ya.mean()),
        "n_x": int(xa.size),
        "n_y": int(ya.size),
    }


def _iqm_ci(a: np.ndarray, seed: int) -> tuple[float, float, float]:
    if a.size == 1:
        return float(a[0]), float(a[0]), float(a[0])
    return bootstrap_ci(a, iqm, seed=seed)


def claim_scores(result: dict[str, Any], budget: int) -> dict[str, float]:
    """Per-run scores of every claim metric from one trial result (unsolved runs count as budget+1)."""
    summary = result["summary"]
    curve = result.get("curve") or {}
    evals = result.get("evals") or {}
    solved = curve.get("episodes_to_solve")
    train_pair = evals.get("train_pair", {})
    path_ratio = train_pair.get("path_ratio")
    return {
        "episodes_to_solve": float(solved) if solved is not None else float(budget + 1),
        "mean_return": float(summary["mean_return"]),
        "collision_rate": float(summary["collision_rate"]),
        "path_ratio": float(path_ratio) if path_ratio is not None else FAILED_PATH_RATIO,
        "heldout_success": float(evals.get("heldout", {}).get("success_rate", float("nan"))),
        "return_std": float(summary["return_std"]),
    }


def _num(value: float) -> str:
    """Three significant digits below 1,000, whole numbers above (1,905, not 1.91e+03)."""
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.3g}"


def claim_cells(c: dict[str, Any]) -> str:
    """A claim's `X mean | Y mean | P(X better) [95% CI] | verdict` table cells."""
    if c.get("p_better") is None:
        return f"– | – | – | {c['verdict']}"
    lo, hi = c["p_better_ci"]
    return (
        f"{_num(c['x_mean'])} | {_num(c['y_mean'])} | "
        f"{c['p_better']:.2f} [{lo:.2f}, {hi:.2f}] | **{c['verdict']}**"
    )
