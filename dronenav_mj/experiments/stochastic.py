"""The stochastic, non-stationary section of `reproduce`: movers and slip on paper10's pillars,
every algorithm at equal budget, the claims made for them, and grid ≡ physics agreement.

Trials are tagged `group="stochastic"` with their `setting`; each is evaluated greedily on
seeded episodes in the grid and, on the first of those seeds, in MuJoCo, so that the two worlds
draw the same slips episode by episode and their outcomes can be compared one to one.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.experiments.claims import FAILED_PATH_RATIO, HOLDS, verdict
from dronenav_mj.experiments.runner import EvalSpec, Trial
from dronenav_mj.stats import describe

GROUP = "stochastic"
ALGOS = ("qlearning", "dqn", "double-dqn", "anidvn", "ac", "ac-ani", "ac-dvn")
"""Tabular Q-learning, DQN, double DQN, ANI+DVN and its three ablations."""
DOES_NOT_HOLD = "does not hold"


@dataclass(frozen=True)
class Setting:
    """One stochastic world: a map (movers or not) and a slip probability."""

    name: str
    """Short name, used in trial names and figure files."""
    map: str
    """The map spec."""
    slip: float = 0.0
    """Probability that a move slips to one of its perpendicular moves."""

    def describe(self) -> str:
        """The map, and the slip when there is one, in words."""
        return f"`{self.map}`, slip {self.slip:g}" if self.slip else f"`{self.map}`"


SETTINGS = (
    Setting("movers", "paper10-movers"),
    Setting("slip0.1", "paper10", 0.1),
    Setting("slip0.2", "paper10", 0.2),
    Setting("movers+slip0.1", "paper10-movers", 0.1),
)
"""paper10 with movers (drawn by maps.random_movers, seed 0), paper10 slippery at p = 0.1 and
0.2, and both."""

COMPARISONS = (
    ("anidvn", "dqn", "ANI+DVN beats DQN"),
    ("dqn", "qlearning", "DQN beats tabular Q-learning"),
)
"""(X, Y, claim): X's per-seed scores against Y's."""
METRICS = (
    ("success", "greedy success rate", True),
    ("return", "greedy return", True),
)
"""(score key, words, higher is better) of the claims."""


@dataclass(frozen=True, kw_only=True)
class StochasticSpec:
    """Budgets of the stochastic section (frozen; checked at construction)."""

    seeds: int
    """Seeds of every algorithm in every setting."""
    episodes: int
    """Training episodes of every run."""
    eval_every: int
    """Episodes between the greedy evaluations of the learning curve (seed 0 episode)."""
    eval_episodes: int
    """Seeded greedy episodes per run in the grid (seeds 0 … eval_episodes − 1)."""
    physics_episodes: int
    """The first of those episodes flown again in MuJoCo, for the agreement."""
    max_steps: int
    """Time limit of every episode, in training and in both worlds' evaluations (the env's
    default is 4·N² = 400; a lower one caps what a policy that wanders costs)."""
    settings: tuple[Setting, ...] = SETTINGS
    """The worlds the section runs in."""
    algos: tuple[str, ...] = ALGOS
    """The algorithms, each with its default config."""
    obs: str = "relative"
    """The observation of every run (with the phase on mover maps)."""
    key: str = GROUP
    """The section's name: its trials' group tag, its key in the profile and the results, and
    its figures' prefix (the 3D section is this section's machinery on other settings)."""
    prefix: str = "sto"
    """Start of its trials' names."""
    title: str = "Stochastic and non-stationary worlds"
    """Heading of its part of report.md."""
    comparisons: tuple[tuple[str, str, str], ...] = COMPARISONS
    """(X, Y, claim) pairs of its claims table."""

    def __post_init__(self) -> None:
        for name in ("seeds", "episodes", "eval_every", "eval_episodes", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(
                    f"stochastic spec: {name} must be a positive integer, got {value!r}"
                )
        if not 0 <= self.physics_episodes <= self.eval_episodes:
            raise ValueError(
                f"stochastic spec: physics_episodes must be in [0, eval_episodes], "
                f"got {self.physics_episodes!r}"
            )
        if not self.settings or len({s.name for s in self.settings}) != len(self.settings):
            raise ValueError("stochastic spec: settings must be named, each name once")


def build_trials(spec: StochasticSpec, with_algos: tuple[str, ...] = ()) -> list[Trial]:
    """Every trial of the section: each algorithm × setting × seed, the same budget and evals."""
    trials = []
    evals = [EvalSpec("grid", episodes=spec.eval_episodes, seeded=True)]
    if spec.physics_episodes:
        evals.append(
            EvalSpec("physics", world="physics", episodes=spec.physics_episodes, seeded=True)
        )
    for setting in spec.settings:
        env: dict[str, Any] = {"max_episode_steps": spec.max_steps}
        if setting.slip:
            env["slip"] = setting.slip
        for algo in (*spec.algos, *with_algos):
            for s in range(spec.seeds):
                run = dict(
                    algo=algo,
                    map=setting.map,
                    episodes=spec.episodes,
                    seed=s,
                    obs_mode=spec.obs,
                    env=env,
                )
                tags = dict(group=spec.key, setting=setting.name, algo=algo, obs=spec.obs, seed=s)
                name = f"{spec.prefix}-{setting.name}-{algo}-s{s}"
                trials.append(Trial(name, run, evals, spec.eval_every, None, tags))
    return trials


def _runs(results: list[dict], group: str = GROUP) -> dict[tuple[str, str], list[dict]]:
    """Successful trials of the section (`group`) by (setting, algo), in trial order."""
    out: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in results:
        tags = r.get("tags", {})
        if "error" not in r and tags.get("group") == group:
            out[(tags["setting"], tags["algo"])].append(r)
    return dict(out)


def scores(result: dict[str, Any], budget: int) -> dict[str, float]:
    """Per-run scores: greedy success and return (grid), path ratio, episodes to solve, training."""
    grid = (result.get("evals") or {}).get("grid", {})
    physics = (result.get("evals") or {}).get("physics", {})
    solved = (result.get("curve") or {}).get("episodes_to_solve")
    ratio = grid.get("path_ratio")
    ratio = FAILED_PATH_RATIO if ratio is None or math.isnan(ratio) else float(ratio)
    summary = result["summary"]
    return {
        "success": float(grid["success_rate"]),
        "return": float(grid["mean_return"]),
        "collision": float(grid["collision_rate"]),
        "path_ratio": ratio,
        "episodes_to_solve": float(solved) if solved is not None else float(budget + 1),
        "train_return": float(summary["mean_return"]),
        "train_collision_rate": float(summary["collision_rate"]),
        "physics_success": float(physics.get("success_rate", math.nan)),
    }


def agreement(result: dict[str, Any]) -> tuple[int, int, list[int]]:
    """(agreeing episodes, episodes flown, indices that differ): outcome and length of each
    physics episode against the grid episode of the same seed."""
    evals = result.get("evals") or {}
    flown = evals.get("physics", {}).get("outcomes") or []
    grid = evals.get("grid", {}).get("outcomes") or []
    differ = [i for i, (p, g) in enumerate(zip(flown, grid)) if list(p) != list(g)]
    n = min(len(flown), len(grid))
    return n - len(differ), n, differ


def _stat(values: list[float]) -> dict[str, float]:
    clean = [v for v in values if not math.isnan(v)]
    return describe(clean) if clean else {"n": 0}


def _verdict_row(claim: str, setting: str, metric: tuple, x: Any, y: Any) -> dict[str, Any]:
    key, words, higher = metric
    return {
        "claim": claim,
        "setting": setting,
        "metric": key,
        "words": words,
        **verdict(x, y, higher),
    }


def aggregate(results: list[dict], spec: StochasticSpec) -> dict[str, Any]:
    """The section's table, claims (per setting and pooled over settings) and agreement."""
    runs = _runs(results, spec.key)
    per_run = {k: [scores(r, spec.episodes) for r in rs] for k, rs in runs.items()}
    table = {}
    for (setting, algo), rows in per_run.items():
        counts = [agreement(r) for r in runs[(setting, algo)]]
        table[f"{setting}|{algo}"] = {
            "runs": len(rows),
            **{k: _stat([s[k] for s in rows]) for k in rows[0]},
            "agreement": [sum(c[0] for c in counts), sum(c[1] for c in counts)],
        }
    claims = []
    settings = [s.name for s in spec.settings]
    for x_algo, y_algo, text in spec.comparisons:
        for metric in METRICS:
            pooled_x, pooled_y = [], []
            for setting in settings:
                x = [s[metric[0]] for s in per_run.get((setting, x_algo), [])]
                y = [s[metric[0]] for s in per_run.get((setting, y_algo), [])]
                claims.append(_verdict_row(text, setting, metric, x, y))
                pooled_x.append(x)
                pooled_y.append(y)
            counts = {len(v) for v in pooled_x + pooled_y}
            if len(counts) == 1 and 0 not in counts:  # tasks = settings, as rliable pools them
                claims.append(
                    _verdict_row(text, "all", metric, np.array(pooled_x).T, np.array(pooled_y).T)
                )
    return {
        "tables": table,
        "claims": claims,
        "agreement": _agreement(runs),
    }


def _agreement(runs: dict[tuple[str, str], list[dict]]) -> dict[str, Any]:
    """Grid ≡ physics agreement of the learned greedy policies, overall and by algorithm."""
    by_algo: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    differing = []
    for (_, algo), rs in runs.items():
        for r in rs:
            agreed, flown, differ = agreement(r)
            by_algo[algo][0] += agreed
            by_algo[algo][1] += flown
            evals = r["evals"]
            for i in differ:
                differing.append(
                    {
                        "name": r["name"],
                        "episode": i,
                        "grid": evals["grid"]["outcomes"][i],
                        "physics": evals["physics"]["outcomes"][i],
                    }
                )
    agreed = sum(a for a, _ in by_algo.values())
    flown = sum(n for _, n in by_algo.values())
    return {
        "claim": "learned greedy policies fare the same in the grid and in MuJoCo "
        "(outcome and length of every seeded episode)",
        "agreed": agreed,
        "episodes": flown,
        "rate": agreed / flown if flown else math.nan,
        "verdict": (HOLDS if agreed == flown else DOES_NOT_HOLD) if flown else "inconclusive",
        "by_algo": dict(by_algo),
        "differing": differing,
    }


def _fmt(stat: dict[str, float]) -> str:
    if not stat.get("n"):
        return "–"
    return f"{stat['mean']:.2f} ± {stat['std']:.2f}" if stat["n"] > 1 else f"{stat['mean']:.2f}"


def _fmt_iqm(stat: dict[str, float], digits: int = 2) -> str:
    if not stat.get("n"):
        return "–"
    return f"{stat['iqm']:.{digits}f} [{stat['iqm_lo']:.{digits}f}, {stat['iqm_hi']:.{digits}f}]"


def report_lines(out: Path, payload: dict[str, Any], section_key: str = GROUP) -> list[str]:
    """The section (`section_key`) of report.md: what ran, the table, the claims, the agreement,
    figures."""
    section = payload[section_key]
    spec = payload["profile"][section_key]
    settings = [Setting(**s) for s in spec["settings"]]
    lines = [
        "",
        f"## {spec.get('title', 'Stochastic and non-stationary worlds')}",
        "",
        intro(spec),
        "",
        "| setting | algorithm | runs | greedy success | greedy return | path / A* (IQM, 95% CI) "
        "| episodes to solve (IQM, 95% CI) | train return | train collision rate "
        "| physics success | grid ≡ physics |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, row in section["tables"].items():
        setting, algo = key.split("|")
        agreed, flown = row["agreement"]
        lines.append(
            f"| {setting} | {algo} | {row['runs']} | {_fmt(row['success'])} | "
            f"{_fmt(row['return'])} | {_fmt_iqm(row['path_ratio'])} | "
            f"{_fmt_iqm(row['episodes_to_solve'], 0)} | {_fmt(row['train_return'])} | "
            f"{_fmt(row['train_collision_rate'])} | {_fmt(row['physics_success'])} | "
            f"{agreed}/{flown} |"
        )
    lines += [
        "",
        f"A failed greedy path counts as {FAILED_PATH_RATIO:g}× the optimum (path ratio: mean "
        "over the successful episodes); a run never solved counts as budget + 1 episodes.",
        "",
        "### Claims",
        "",
        "Verdict from P(X better than Y) over seed pairs with its 95% bootstrap CI: *holds* when "
        "the CI lies above ½, *does not hold* when its upper end is at or below ½, *inconclusive* "
        "otherwise. Setting `all` pools the settings as tasks (rliable's probability of "
        "improvement averaged over tasks, seeds resampled within each).",
        "",
        "| claim | setting | metric | X mean | Y mean | P(X better) [95% CI] | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in section["claims"]:
        if c.get("p_better") is None:
            lines.append(
                f"| {c['claim']} | {c['setting']} | {c['words']} | – | – | – | {c['verdict']} |"
            )
            continue
        lo, hi = c["p_better_ci"]
        lines.append(
            f"| {c['claim']} | {c['setting']} | {c['words']} | {c['x_mean']:.2f} | "
            f"{c['y_mean']:.2f} | {c['p_better']:.2f} [{lo:.2f}, {hi:.2f}] | **{c['verdict']}** |"
        )
    agree = section["agreement"]
    by_algo = ", ".join(f"{a} {n[0]}/{n[1]}" for a, n in agree["by_algo"].items())
    lines += [
        "",
        "### Grid ≡ physics for the learned policies",
        "",
        f"{agree['claim'][0].upper() + agree['claim'][1:]}: **{agree['verdict']}**, "
        f"{agree['agreed']}/{agree['episodes']} episodes agree ({by_algo}).",
    ]
    if agree["differing"]:
        lines += [
            "",
            "| run | episode (seed) | grid [outcome, length] | physics [outcome, length] |",
        ]
        lines += ["|---|---|---|---|"]
        lines += [
            f"| `{d['name']}` | {d['episode']} | {d['grid']} | {d['physics']} |"
            for d in agree["differing"]
        ]
    lines += _figure_lines(out, payload, settings, section_key)
    return lines


def intro(spec: dict[str, Any]) -> str:
    """What the section (its spec as the profile stores it) ran, in words: the phase only where
    a setting has movers, the slips only where one is slippery."""
    from dronenav_mj.maps import load_map

    settings = [Setting(**s) for s in spec["settings"]]
    movers = any(load_map(s.map).movers for s in settings)
    slips = any(s.slip for s in settings)
    n, flown = spec["eval_episodes"], spec["physics_episodes"]
    grid = (
        f"{n} seeded episodes in the grid (episode i reset with seed i)"
        if n > 1
        else "1 seeded episode in the grid (reset with seed 0)"
    )
    physics = ""
    if flown == n:
        physics = f";{'' if n == 1 else ' each'} flown again in MuJoCo with the same seed"
    elif flown:
        physics = f"; the first {flown} flown again in MuJoCo with the same seeds"
    if physics and slips:
        physics += " (so the same slips)"
    return (
        f"{len(spec['algos'])} algorithms × {len(settings)} settings × {spec['seeds']} seeds, "
        f"{spec['episodes']} training episodes each, `{spec['obs']}` observation"
        + (" (the phase added on mover maps)" if movers else "")
        + ", every algorithm with its defaults. Settings: "
        + "; ".join(f"**{s.name}** {s.describe()}" for s in settings)
        + f". Every episode, in training and in evaluation, ends after at most "
        f"{spec['max_steps']} steps. Greedy evaluation: {grid}{physics}."
    )


def _figure_lines(
    out: Path, payload: dict[str, Any], settings: list[Setting], key: str = GROUP
) -> list[str]:
    """IQM learning curves per setting and interval estimates of the greedy scores."""
    try:
        written = make_figures(payload, out / "runs", out / "figures", settings, key)
    except Exception as exc:  # figures are an extra: the numbers above stand without them
        return ["", f"(figures could not be drawn: {type(exc).__name__}: {exc})"]
    return ["", *[f"![{p.stem}](figures/{p.name})" for p in written]]


def make_figures(
    payload: dict[str, Any], runs: Path, out: Path, settings: list[Setting], key: str = GROUP
) -> list[Path]:
    """<key>_curves_<setting>.png for every setting and <key>_intervals.png (key: stochastic)."""
    from dronenav_mj.experiments.figures import _intervals, _learning_curves

    by_key = _runs(payload["trials"], key)
    if not by_key:
        return []
    out.mkdir(parents=True, exist_ok=True)
    budget = int(payload["profile"][key]["episodes"])
    written = []
    for setting in settings:
        groups = {algo: rs for (s, algo), rs in by_key.items() if s == setting.name}
        path = out / f"{key}_curves_{setting.name.replace('+', '_')}.png"
        written.append(_learning_curves(groups, runs, path))
    score_sets = {
        f"{algo} ({s})": {
            "greedy success": np.array([scores(r, budget)["success"] for r in rs]),
            "greedy return": np.array([scores(r, budget)["return"] for r in rs]),
            "episodes to solve": np.array([scores(r, budget)["episodes_to_solve"] for r in rs]),
        }
        for (s, algo), rs in by_key.items()
    }
    written.append(_intervals(score_sets, out / f"{key}_intervals.png"))
    return [p for p in written if p is not None]
