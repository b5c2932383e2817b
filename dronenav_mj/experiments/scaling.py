"""The scalability section of `reproduce`: tabular Q-learning against DQN on random maps of
growing size, with an env-step budget that grows linearly with the number of cells.

Seed i of size N trains on the map `random:N:DENSITY:(map_seed + i)` — the first seeds of one
rule, never selected, as the paper section's random-map runs draw theirs — and is run seed i.
Every run trains on the map's own start/goal pair (`fixed`) or on random pairs (`random`, the
fair protocol: the held-out pairs and the map's pair never sampled). A run stops at its budget
(`RunConfig.max_env_steps`); "solved" is the curve code's: the first periodic greedy evaluation
from which every later one succeeds (on the map's pair, or on the first held-out pairs).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.experiments.claims import FAILED_PATH_RATIO, claim_cells, verdict
from dronenav_mj.experiments.runner import EvalSpec, Trial
from dronenav_mj.stats import describe

KEY = "scaling"
"""The section's group tag, its key in the profile, the results and timing.json's `scaling_wall_s`."""
PROTOCOLS = ("fixed", "random")
"""Training on the map's own start/goal pair, and on random pairs (held-out pairs excluded)."""


@dataclass(frozen=True)
class Learner:
    """One row of the comparison: an algorithm, its observation and its config overrides."""

    label: str
    """Name in tables, trial names and the figure."""
    algo: str
    """Registry name."""
    obs: str
    """Observation mode."""
    agent: tuple[tuple[str, str], ...] = ()
    """Agent config overrides (key, value) on top of the algorithm's defaults."""


TABLE = Learner("qlearning", "qlearning", "relative")
"""Tabular Q-learning; with `relative` its table key is the exact state (cell and goal)."""
DQN_TRAIN_FREQ = "4"
"""The section's DQN learns every 4 env steps (SB3's default), not every step."""
LEARNERS = (
    TABLE,
    Learner("dqn-relative", "dqn", "relative", (("train_freq", DQN_TRAIN_FREQ),)),
    Learner("dqn-patch", "dqn", "patch", (("train_freq", DQN_TRAIN_FREQ),)),
)


@dataclass(frozen=True, kw_only=True)
class ScalingSpec:
    """Sizes, seeds and budgets of the scalability section (frozen; checked at construction)."""

    sizes: tuple[int, ...] = (10, 20, 32, 48)
    """Map sizes N (N×N cells)."""
    density: float = 0.2
    """Fraction of blocked cells of every map (maps.random_map)."""
    seeds: int = 10
    """Seeds per size, learner and protocol; seed i trains on map seed map_seed + i."""
    map_seed: int = 200
    """Map seed of run seed 0 (the paper section's random-map runs start there too)."""
    steps_per_cell: int = 100
    """Env-step budget of every run: steps_per_cell · N² (unsolved runs count as unsolved)."""
    limit_per_side: int = 8
    """Episode time limit limit_per_side · N steps, in training and every evaluation."""
    evaluations: int = 40
    """Periodic greedy evaluations per run, which decide "solved": one after each episode that
    crosses a multiple of budget / evaluations env steps (the last one at the budget)."""
    heldout: int = 20
    """Held-out start/goal pairs of every map (evaluation; never sampled in training)."""
    curve_pairs: int = 5
    """The first held-out pairs, evaluated periodically for random-pair runs."""
    learners: tuple[Learner, ...] = LEARNERS
    """The algorithms compared; the first is the table the claim is about."""
    protocols: tuple[str, ...] = PROTOCOLS
    """Start/goal protocols."""

    def __post_init__(self) -> None:
        for name in (
            "seeds",
            "steps_per_cell",
            "limit_per_side",
            "evaluations",
            "heldout",
            "curve_pairs",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"scaling spec: {name} must be a positive integer, got {value!r}")
        if not self.sizes or any(
            isinstance(n, bool) or not isinstance(n, int) or n < 4 for n in self.sizes
        ):
            raise ValueError(f"scaling spec: sizes must be integers ≥ 4, got {self.sizes!r}")
        if list(self.sizes) != sorted(set(self.sizes)):
            raise ValueError(f"scaling spec: sizes must increase, got {self.sizes!r}")
        if self.curve_pairs > self.heldout:
            raise ValueError("scaling spec: curve_pairs must be at most heldout")
        if not set(self.protocols) <= set(PROTOCOLS) or not self.protocols:
            raise ValueError(f"scaling spec: protocols must be among {PROTOCOLS}")
        if len({lr.label for lr in self.learners}) != len(self.learners) or not self.learners:
            raise ValueError("scaling spec: learners must be named, each name once")

    def budget(self, n: int) -> int:
        """The env-step budget of a run on an N×N map."""
        return self.steps_per_cell * n * n

    def map_spec(self, n: int, seed: int) -> str:
        """The map of run seed `seed` at size N."""
        return f"random:{n}:{self.density:g}:{self.map_seed + seed}"


def _pairs(pairs: list) -> list[list[list[int]]]:
    return [[list(s), list(g)] for s, g in pairs]


def build_trials(spec: ScalingSpec) -> list[Trial]:
    """Every trial: size × protocol × learner × seed, in that order (so the lockstep groups of
    ten are one size, protocol and learner each)."""
    from dronenav_mj.evaluate import heldout_pairs
    from dronenav_mj.maps import load_map

    trials = []
    for n in spec.sizes:
        budget = spec.budget(n)
        env = {"max_episode_steps": spec.limit_per_side * n}
        maps = []
        for s in range(spec.seeds):
            grid = load_map(spec.map_spec(n, s))
            maps.append((grid, _pairs(heldout_pairs(grid, spec.heldout))))
        for protocol in spec.protocols:
            for learner in spec.learners:
                for s, (grid, heldout) in enumerate(maps):
                    run: dict[str, Any] = dict(
                        algo=learner.algo,
                        map=spec.map_spec(n, s),
                        episodes=budget,
                        max_env_steps=budget,
                        seed=s,
                        obs_mode=learner.obs,
                        agent=dict(learner.agent),
                        env=env,
                    )
                    evals = [EvalSpec("train_pair"), EvalSpec("heldout", pairs=heldout)]
                    curve = None
                    if protocol == "random":
                        own = [[list(grid.start), list(grid.goal)]]
                        run.update(start_goal="random", exclude_pairs=heldout + own)
                        curve = heldout[: spec.curve_pairs]
                    tags = dict(
                        group=KEY,
                        size=n,
                        protocol=protocol,
                        algo=learner.label,
                        obs=learner.obs,
                        seed=s,
                        map=run["map"],
                        cells=n * n,
                        budget=budget,
                    )
                    name = f"scale{n}-{protocol}-{learner.label}-s{s}"
                    every = max(1, budget // spec.evaluations)
                    trial = Trial(name, run, evals, 0, curve, tags, every, tensorboard=False)
                    trials.append(trial)
    return trials


def scores(result: dict[str, Any]) -> dict[str, float]:
    """Per-run scores: solved, env steps / episodes to solve (unsolved: budget + 1 steps, NaN
    episodes), greedy success and path ratio on the map's pair, held-out success."""
    curve = result.get("curve") or {}
    evals = result.get("evals") or {}
    budget = int(result["tags"]["budget"])
    solved = curve.get("steps_to_solve") is not None
    pair = evals.get("train_pair", {})
    ratio = pair.get("path_ratio")
    return {
        "solved": float(solved),
        "steps_to_solve": float(curve["steps_to_solve"]) if solved else float(budget + 1),
        "episodes_to_solve": float(curve["episodes_to_solve"]) if solved else math.nan,
        "greedy_success": float(pair.get("success_rate", math.nan)),
        "path_ratio": FAILED_PATH_RATIO if ratio is None or math.isnan(ratio) else float(ratio),
        "heldout_success": float(evals.get("heldout", {}).get("success_rate", math.nan)),
        "env_steps": float(result["summary"]["env_steps"]),
        "episodes": float(result["summary"]["episodes"]),
    }


def _runs(results: list[dict]) -> dict[tuple[int, str, str], list[dict]]:
    """Successful trials of the section by (size, protocol, learner), in trial order."""
    out: dict[tuple[int, str, str], list[dict]] = defaultdict(list)
    for r in results:
        tags = r.get("tags", {})
        if "error" not in r and tags.get("group") == KEY:
            out[(int(tags["size"]), tags["protocol"], tags["algo"])].append(r)
    return dict(out)


def _stat(values: list[float]) -> dict[str, float]:
    clean = [v for v in values if not math.isnan(v)]
    return describe(clean) if clean else {"n": 0}


CLAIM = "DQN scales where the table does not"
METRICS = {
    "fixed": (
        ("solved", "solved within the budget (1/0)", True),
        ("steps_to_solve", "env steps to solve (unsolved: budget + 1)", False),
    ),
    "random": (
        ("heldout_success", "held-out-pair success", True),
        ("steps_to_solve", "env steps to solve (unsolved: budget + 1)", False),
    ),
}
"""(score key, words, higher is better) of the claim, per protocol."""


def aggregate(results: list[dict], spec: ScalingSpec) -> dict[str, Any]:
    """The section's tables (per size, protocol and learner) and the claim at every size; the
    verdict is the claim's rows at the largest size."""
    runs = _runs(results)
    per_run = {k: [scores(r) for r in rs] for k, rs in runs.items()}
    tables = {}
    order = {lr.label: i for i, lr in enumerate(spec.learners)}
    ranked = sorted(per_run.items(), key=lambda kv: (kv[0][0], kv[0][1], order.get(kv[0][2], 99)))
    for (n, protocol, label), rows in ranked:
        tables[f"{n}|{protocol}|{label}"] = {
            "runs": len(rows),
            "solved": int(sum(s["solved"] for s in rows)),
            "budget": spec.budget(n),
            **{k: _stat([s[k] for s in rows]) for k in rows[0] if k != "solved"},
        }
    table = spec.learners[0].label
    claims = []
    for n in spec.sizes:
        for protocol in spec.protocols:
            y_rows = per_run.get((n, protocol, table), [])
            for learner in spec.learners[1:]:
                x_rows = per_run.get((n, protocol, learner.label), [])
                for key, words, higher in METRICS[protocol]:
                    claims.append(
                        {
                            "claim": CLAIM,
                            "size": n,
                            "protocol": protocol,
                            "x": learner.label,
                            "y": table,
                            "metric": key,
                            "words": words,
                            **verdict([s[key] for s in x_rows], [s[key] for s in y_rows], higher),
                        }
                    )
    largest = max(spec.sizes)
    return {
        "tables": tables,
        "claims": claims,
        "verdict": [c for c in claims if c["size"] == largest],
    }


def _fmt(stat: dict[str, float], digits: int = 2) -> str:
    if not stat.get("n"):
        return "–"
    return (
        f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"
        if stat["n"] > 1
        else (f"{stat['mean']:.{digits}f}")
    )


def _fmt_iqm(stat: dict[str, float], digits: int = 2) -> str:
    if not stat.get("n"):
        return "–"
    return f"{stat['iqm']:.{digits}f} [{stat['iqm_lo']:.{digits}f}, {stat['iqm_hi']:.{digits}f}]"


def _steps(stat: dict[str, float]) -> str:
    if not stat.get("n"):
        return "–"
    return f"{stat['iqm']:,.0f} [{stat['iqm_lo']:,.0f}, {stat['iqm_hi']:,.0f}]"


def _wall_to_solve(trials: list[dict], timing: dict[str, Any]) -> str:
    """Mean ± std of the lockstep group's wall seconds until each solved run was solved."""
    per = timing.get("trials") or {}
    walls = [
        per[t["name"]]["wall_to_solve"]
        for t in trials
        if (per.get(t["name"]) or {}).get("wall_to_solve") is not None
    ]
    if not walls:
        return "–"
    return f"{np.mean(walls):.0f} ± {np.std(walls, ddof=1) if len(walls) > 1 else 0.0:.0f}"


PROTOCOL_WORDS = {
    "fixed": "trained on the map's own start/goal pair; solved = the greedy policy reaches the goal",
    "random": "trained on random start/goal pairs (the held-out pairs and the map's pair never "
    "sampled); solved = the greedy policy reaches the goal of each of the first held-out pairs",
}


def report_lines(out: Path, payload: dict[str, Any], timing: dict[str, Any]) -> list[str]:
    """The section of report.md: what ran, a table per protocol (rows: size × learner), the
    claim at every size with the verdict at the largest, and the cost-to-solve figure."""
    section = payload[KEY]
    spec = payload["profile"][KEY]
    learners = [
        Learner(**{**lr, "agent": tuple(map(tuple, lr["agent"]))}) for lr in spec["learners"]
    ]
    overrides = "; ".join(
        f"`{lr.label}`: {lr.algo}, `{lr.obs}` observation"
        + (f", {', '.join(f'{k}={v}' for k, v in lr.agent)}" if lr.agent else ", defaults")
        for lr in learners
    )
    trials = _runs(payload["trials"])
    lines = [
        "",
        "## Scalability: random maps of growing size",
        "",
        f"Random solvable maps `random:N:{spec['density']:g}:SEED`, N ∈ "
        f"{{{', '.join(str(n) for n in spec['sizes'])}}}, {spec['seeds']} seeds each: run seed i "
        f"trains on map seed {spec['map_seed']} + i (the first seeds of that rule, none "
        f"selected). Learners: {overrides}. Env-step budget per run: "
        f"**{spec['steps_per_cell']} · N² steps** ({spec['steps_per_cell']} per cell; a run "
        "stops there, the episode that spends it truncated); episodes end after "
        f"{spec['limit_per_side']}·N steps in training and evaluation. {spec['evaluations']} "
        "periodic greedy evaluations per run (after each episode that crosses a multiple of "
        "budget / "
        f"{spec['evaluations']} env steps); solved = the first evaluation from which every later "
        "one succeeds. {spec['heldout']} held-out pairs per map (evaluation).",
        "",
    ]
    for protocol in spec["protocols"]:
        lines += [
            f"### {protocol} pairs: {PROTOCOL_WORDS[protocol]}",
            "",
            "| N | cells | budget | learner | runs | solved | env steps to solve (IQM, 95% CI; "
            "unsolved = budget + 1) | episodes to solve (solved runs) | group wall s to solve "
            "(solved runs) | greedy success (map's pair) | path / A* (IQM, 95% CI) "
            "| held-out success | episodes trained |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for key, row in section["tables"].items():
            n, proto, label = key.split("|")
            if proto != protocol:
                continue
            lines.append(
                f"| {n} | {int(n) ** 2:,} | {row['budget']:,} | {label} | {row['runs']} | "
                f"{row['solved']}/{row['runs']} | {_steps(row['steps_to_solve'])} | "
                f"{_fmt(row['episodes_to_solve'], 0)} | "
                f"{_wall_to_solve(trials.get((int(n), proto, label), []), timing)} | "
                f"{_fmt(row['greedy_success'])} | {_fmt_iqm(row['path_ratio'])} | "
                f"{_fmt(row['heldout_success'])} | {_fmt(row['episodes'], 0)} |"
            )
        lines.append("")
    lines += [
        "Wall time to solve is the elapsed time of the run's lockstep group (up to ten runs "
        f"trained together) when it was solved. A failed greedy path counts as "
        f"{FAILED_PATH_RATIO:g}× the optimum.",
        "",
        f"### Claim: {CLAIM}",
        "",
        "Metric: on the fixed pair, whether a run is solved within its budget (1/0) and its env "
        "steps to solve (unsolved: budget + 1); on random pairs, held-out-pair success and env "
        "steps to solve. P(DQN better than the table) over seed pairs with its 95% bootstrap CI, "
        "as for the other claims: *holds* when the CI lies above ½, *does not hold* when its upper "
        f"end is at or below ½, *inconclusive* otherwise. **The verdict is the largest size's "
        f"rows (N = {max(spec['sizes'])})**; the smaller sizes show the trend.",
        "",
        "| N | pairs | DQN | metric | DQN mean | table mean | P(DQN better) [95% CI] | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in section["claims"]:
        lines.append(
            f"| {c['size']} | {c['protocol']} | {c['x']} | {c['words']} | {claim_cells(c)} |"
        )
    try:
        path = make_figure(payload, out / "figures" / f"{KEY}_cost.png")
        lines += ["", f"![{path.stem}](figures/{path.name})"] if path else []
    except Exception as exc:  # a figure is an extra: the numbers above stand without it
        lines += ["", f"(figure could not be drawn: {type(exc).__name__}: {exc})"]
    return lines


def make_figure(payload: dict[str, Any], path: Path) -> Path | None:
    """Env steps to solve against the number of cells (log axes), one panel per protocol: every
    run a point (unsolved: a cross at its budget), the IQM a line, the budget dashed."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    from dronenav_mj.plots import COLORS, DPI, save_png

    spec = payload["profile"][KEY]
    by_key = {k: [scores(r) for r in rs] for k, rs in _runs(payload["trials"]).items()}
    if not by_key:
        return None
    protocols = spec["protocols"]
    fig = Figure(figsize=(5.5 * len(protocols), 4.2), dpi=DPI, layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(protocols), sharey=True))
    sizes = list(spec["sizes"])
    cells = np.array([n * n for n in sizes], dtype=float)
    labels = [lr["label"] for lr in spec["learners"]]
    for ax, protocol in zip(axes, protocols):
        ax.plot(cells, spec["steps_per_cell"] * cells, "k--", lw=1, label="budget")
        for i, label in enumerate(labels):
            color = COLORS[i % len(COLORS)]
            shift = 1.0 + 0.03 * (i - (len(labels) - 1) / 2)
            iqms = []
            for n, c in zip(sizes, cells):
                rows = by_key.get((n, protocol, label), [])
                steps = np.array([s["steps_to_solve"] for s in rows])
                solved = np.array([s["solved"] for s in rows], dtype=bool)
                x = np.full(len(rows), c * shift)
                ax.scatter(x[solved], steps[solved], s=12, color=color, alpha=0.6)
                ax.scatter(x[~solved], steps[~solved], s=30, color=color, marker="x")
                iqms.append(describe(steps, reps=1000)["iqm"] if rows else math.nan)
            ax.plot(cells * shift, iqms, "-o", color=color, ms=4, label=f"{label} (IQM)")
        ax.set(xscale="log", yscale="log", xlabel="states: cells N²", title=f"{protocol} pairs")
        ax.set_xticks(cells, [f"{n}²" for n in sizes])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("env steps to solve (×: unsolved, at budget + 1)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Cost to solve against state count")
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_png(fig, path)
