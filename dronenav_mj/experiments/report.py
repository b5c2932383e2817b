"""Aggregate trial results into tables and claims, and write report.md with figures and a video."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.experiments.claims import (
    CLAIMS,
    FAILED_PATH_RATIO,
    claim_cells,
    claim_scores,
    verdict,
)
from dronenav_mj.stats import describe


def _ok(results: list[dict]) -> list[dict]:
    return [r for r in results if "error" not in r]


def _group(results: list[dict], group: str, *keys: str) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = defaultdict(list)
    for r in _ok(results):
        tags = r.get("tags", {})
        if tags.get("group") == group:
            out[tuple(tags.get(k) for k in keys)].append(r)
    return dict(sorted(out.items(), key=lambda kv: tuple(str(k) for k in kv[0])))


def _eval(r: dict, name: str, key: str, default: float = math.nan) -> float:
    value = (r.get("evals") or {}).get(name, {}).get(key)
    return default if value is None else float(value)


def _stat(values: list[float]) -> dict[str, float]:
    clean = [v for v in values if v is not None and not math.isnan(v)]
    if not clean:
        return {
            "n": 0,
            "mean": math.nan,
            "std": math.nan,
            "iqm": math.nan,
            "iqm_lo": math.nan,
            "iqm_hi": math.nan,
        }
    return describe(clean)


def _row(runs: list[dict], budget: int) -> dict[str, Any]:
    scores = [claim_scores(r, budget) for r in runs]
    return {
        "runs": len(runs),
        "greedy_success": _stat([_eval(r, "train_pair", "success_rate") for r in runs]),
        "path_ratio": _stat([s["path_ratio"] for s in scores]),
        "episodes_to_solve": _stat([s["episodes_to_solve"] for s in scores]),
        "train_return": _stat([s["mean_return"] for s in scores]),
        "train_return_std": _stat([s["return_std"] for s in scores]),
        "train_collision_rate": _stat([s["collision_rate"] for s in scores]),
        "heldout_success": _stat([_eval(r, "heldout", "success_rate") for r in runs]),
        "physics_success": _stat([_eval(r, "physics", "success_rate") for r in runs]),
        "physics_wind_success": _stat([_eval(r, "physics_wind", "success_rate") for r in runs]),
        "physics_min_clearance": _stat([_eval(r, "physics", "min_clearance") for r in runs]),
        "physics_flight_time": _stat([_eval(r, "physics", "mean_flight_time") for r in runs]),
    }


def aggregate(results: list[dict], profile: Any) -> dict[str, Any]:
    """Tables (per group, algorithm, observation), claims with verdicts, and the failed trials."""
    budget = profile.episodes
    main = {
        f"{a}|{o}": _row(rs, budget)
        for (a, o), rs in _group(results, "main", "algo", "obs").items()
    }
    fair = {
        f"{a}|{o}": _row(rs, budget)
        for (a, o), rs in _group(results, "fair", "algo", "obs").items()
    }
    rand = {
        f"{a}|{o}": _row(rs, budget)
        for (a, o), rs in _group(results, "random", "algo", "obs").items()
    }
    phys = {
        f"qlearning|{w}": _row(rs, profile.physics_episodes)
        for (w,), rs in _group(results, "physics", "trained_in").items()
    }
    family = {
        f"{a}|{o}": _row(rs, budget)
        for (a, o), rs in _group(results, "family", "algo", "obs").items()
    }
    claims: dict[str, Any] = {}
    groups = _group(results, "main", "algo", "obs")
    for obs in ("paper", "relative") if getattr(profile, "paper", True) else ():
        dqn = [claim_scores(r, budget) for r in groups.get(("dqn", obs), [])]
        ql = [claim_scores(r, budget) for r in groups.get(("qlearning", obs), [])]
        fair_groups = _group(results, "fair", "algo", "obs")
        per_obs = {}
        for claim in CLAIMS:
            x = [s[claim.metric] for s in dqn]
            y = [s[claim.metric] for s in ql]
            text = claim.text
            if claim.key == "generalization":
                fx = [
                    _eval(r, "heldout", "success_rate") for r in fair_groups.get(("dqn", obs), [])
                ]
                fy = [
                    _eval(r, "heldout", "success_rate")
                    for r in fair_groups.get(("qlearning", obs), [])
                ]
                fair_run = bool(fx and fy)
                x, y = (fx, fy) if fair_run else (x, y)
                text += " — fair protocol" if fair_run else " — literal protocol (no fair runs)"
            x = [v for v in x if not math.isnan(v)]
            y = [v for v in y if not math.isnan(v)]
            per_obs[claim.key] = {
                "claim": text,
                "metric": claim.metric,
                **verdict(x, y, claim.higher_is_better),
            }
        claims[obs] = per_obs
    errors = [{"name": r["name"], "error": r["error"]} for r in results if "error" in r]
    sections: dict[str, Any] = {}
    if getattr(profile, "stochastic", None) is not None:
        from dronenav_mj.experiments import stochastic

        sections["stochastic"] = stochastic.aggregate(results, profile.stochastic)
    if getattr(profile, "three_d", None) is not None:
        from dronenav_mj.experiments import stochastic

        sections["three_d"] = stochastic.aggregate(results, profile.three_d)
    if getattr(profile, "scaling", None) is not None:
        from dronenav_mj.experiments import scaling

        sections["scaling"] = scaling.aggregate(results, profile.scaling)
    if getattr(profile, "multi", None) is not None:
        from dronenav_mj.experiments.multi import aggregate_multi

        sections["multi"] = aggregate_multi(results)
    return {
        **sections,
        "grid_physics_disagreements": grid_physics_disagreements(results),
        "tables": {
            "main": main,
            "fair": fair,
            "random_maps": rand,
            "physics": phys,
            "family": family,
        },
        "claims": claims,
        "errors": errors,
    }


def grid_physics_disagreements(results: list[dict]) -> list[dict[str, Any]]:
    """Main runs whose greedy policy fares differently in the grid, in physics and in physics with wind."""
    rows = []
    for r in _ok(results):
        if r.get("tags", {}).get("group") != "main" or "physics" not in (r.get("evals") or {}):
            continue
        worlds = ("train_pair", "physics", "physics_wind")
        success = [_eval(r, w, "success_rate") for w in worlds]
        if len({s for s in success if not math.isnan(s)}) > 1:
            rows.append(
                {
                    "name": r["name"],
                    **{
                        w: {k: _eval(r, w, k) for k in ("success_rate", "mean_length")}
                        for w in worlds
                    },
                }
            )
    return rows


def _fmt(stat: dict[str, float], digits: int = 2) -> str:
    if not stat or stat.get("n", 0) == 0:
        return "–"
    if stat["n"] == 1:
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def _fmt_iqm(stat: dict[str, float], digits: int = 2) -> str:
    if not stat or stat.get("n", 0) == 0:
        return "–"
    return f"{stat['iqm']:.{digits}f} [{stat['iqm_lo']:.{digits}f}, {stat['iqm_hi']:.{digits}f}]"


def _table(rows: dict[str, dict], columns: list[tuple[str, str, str]]) -> list[str]:
    head = "| algorithm | obs | runs | " + " | ".join(c[0] for c in columns) + " |"
    sep = "|" + "---|" * (3 + len(columns))
    lines = [head, sep]
    for key, row in rows.items():
        algo, obs = key.split("|")
        cells = []
        for _, metric, kind in columns:
            stat = row[metric]
            cells.append(_fmt_iqm(stat) if kind == "iqm" else _fmt(stat))
        lines.append(f"| {algo} | {obs} | {row['runs']} | " + " | ".join(cells) + " |")
    return lines


MAIN_COLUMNS = [
    ("greedy success", "greedy_success", "mean"),
    ("path / A* (IQM, 95% CI)", "path_ratio", "iqm"),
    ("episodes to solve (IQM, 95% CI)", "episodes_to_solve", "iqm"),
    ("train return", "train_return", "mean"),
    ("train collision rate", "train_collision_rate", "mean"),
    ("held-out success", "heldout_success", "mean"),
    ("physics success", "physics_success", "mean"),
    ("physics + wind success", "physics_wind_success", "mean"),
]


SECTION_NAMES = {
    "stochastic_wall_s": "the stochastic section",
    "three_d_wall_s": "the 3D section",
    "multi_wall_s": "the multi-drone section",
    "scaling_wall_s": "the scaling section",
    "sb3_wall_s": "the SB3 reference",
}
"""How the report names each section's timing.json key (besides the paper's `wall_s`)."""


def _wall(timing: dict[str, Any]) -> str:
    if not timing.get("invocations"):
        return "Wall time not recorded"
    parts = [f"{timing['wall_s']:.0f} s"] if timing.get("wall_s") else []
    parts += [
        f"{what} {timing[key]:.0f} s" for key, what in SECTION_NAMES.items() if timing.get(key)
    ]
    return (
        f"Wall time {', '.join(parts) or '0 s'} with {timing['workers']} worker(s) "
        f"({timing['backend']}){_invocations(timing)}"
    )


def _invocations(timing: dict[str, Any]) -> str:
    runs = timing.get("invocations", [])
    if len(runs) < 2:
        return ""
    parts = ", ".join(f"{sum(v for k, v in r.items() if k.endswith('wall_s')):.0f} s" for r in runs)
    return f", summed over {len(runs)} invocations of which later ones resumed or skipped trials ({parts})"


def write_report(
    out: Path,
    payload: dict[str, Any],
    timing: dict[str, Any],
    video: bool = True,
    name: str = "report.md",
    note: str | None = None,
) -> None:
    """report.md (tables, claims, figures, video) readable on its own; `note` opens it."""
    from dronenav_mj.agents.base import atomic_write_bytes

    profile = payload["profile"]
    lines = [f"# dronenav-mj reproduction ({profile['name']})", "", *([note, ""] if note else [])]
    if profile.get("paper", True):
        lines += _paper_lines(out, payload, timing, video)
    else:
        lines.append(f"{_wall(timing)}.")
    if payload.get("stochastic"):
        from dronenav_mj.experiments.stochastic import report_lines

        lines += report_lines(out, payload)
    if payload.get("three_d"):
        from dronenav_mj.experiments.stochastic import report_lines

        lines += report_lines(out, payload, "three_d")
        if video:
            lines += _section_video(out, payload, "three_d")
    if payload.get("multi") is not None:
        from dronenav_mj.experiments import multi

        lines += multi.report_lines(out, payload, video)
    if payload.get("scaling"):
        from dronenav_mj.experiments import scaling

        lines += scaling.report_lines(out, payload, timing)
    if payload["errors"]:
        lines += ["", "## Failed trials", ""]
        lines += [f"- `{e['name']}`: {e['error']}" for e in payload["errors"]]
    lines += ["", "## Versions", ""]
    lines += [f"- {k}: {v}" for k, v in payload["versions"].items()]
    atomic_write_bytes(out / name, ("\n".join(lines) + "\n").encode())


def _paper_lines(
    out: Path, payload: dict[str, Any], timing: dict[str, Any], video: bool
) -> list[str]:
    """The paper's sections of the report: head to head, claims, generalization, physics, …"""
    profile = payload["profile"]
    tables = payload["tables"]
    lines = [
        f"{profile['seeds']} seeds, {profile['episodes']} training episodes per run on "
        f"`{profile['map']}`, greedy evaluation every {profile['eval_every']} episodes. "
        f"{_wall(timing)}.",
        "Values are mean ± std over seeds; IQM columns give the interquartile mean and its 95% "
        "stratified-bootstrap CI. A run whose greedy policy never stays solved counts as "
        f"budget + 1 episodes to solve; a failed greedy path counts as {FAILED_PATH_RATIO:g}× the optimum.",
        "",
        f"## Head to head on {profile['map']} (equal map, rewards, observation, budget, seeds)",
        "",
        *_table(tables["main"], MAIN_COLUMNS),
        "",
        "## The paper's claims",
        "",
        "Verdict from P(DQN better than Q-learning) over seed pairs with its 95% bootstrap CI: "
        "*holds* when the CI lies above ½, *does not hold* when its upper end is at or below ½, "
        "*inconclusive* otherwise. Generalization uses the fair protocol (trained on random pairs, "
        "evaluated on held-out pairs) where it was run, else the paper's literal one.",
        "",
        "| claim | obs | DQN | Q-learning | P(DQN better) [95% CI] | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for obs, per in payload["claims"].items():
        for c in per.values():
            lines.append(f"| {c['claim']} | {obs} | {claim_cells(c)} |")
    lines += [
        "",
        "## Generalization to unseen start/goal pairs",
        "",
        "Literal (the paper's): trained on the fixed pair, evaluated on held-out pairs. "
        "Fair: trained with random pairs except the held-out ones, evaluated on them.",
        "",
        "| algorithm | obs | literal held-out success | fair held-out success |",
        "|---|---|---|---|",
    ]
    for key, row in tables["main"].items():
        algo, obs = key.split("|")
        fair = tables["fair"].get(key, {})
        lines.append(
            f"| {algo} | {obs} | {_fmt(row['heldout_success'])} | {_fmt(fair.get('heldout_success', {}))} |"
        )
    lines += [
        "",
        "## Physics vs grid",
        "",
        "Grid-trained policies flown by the MuJoCo quadrotor (table above: physics columns), and "
        "Q-learning on the small `physics5` map trained in each world, evaluated in physics:",
        "",
        *_table(
            tables["physics"],
            [
                ("greedy success (own world)", "greedy_success", "mean"),
                ("physics success", "physics_success", "mean"),
                ("physics + wind success", "physics_wind_success", "mean"),
                ("min clearance (m)", "physics_min_clearance", "mean"),
                ("flight time (s)", "physics_flight_time", "mean"),
            ],
        ),
        "",
        "(The algorithm column reads `qlearning | <world it was trained in>`.)",
        *_disagreement_lines(payload.get("grid_physics_disagreements", [])),
    ]
    if tables["random_maps"]:
        lines += ["", "## Random maps", "", *_table(tables["random_maps"], MAIN_COLUMNS[:5])]
    if tables["family"]:
        lines += [
            "",
            "## The agent family (relative observation)",
            "",
            *_table(tables["family"], MAIN_COLUMNS[:6]),
        ]
    return lines + _figures_and_video(out, payload, video)


def _disagreement_lines(rows: list[dict[str, Any]]) -> list[str]:
    if not rows:
        return [
            "",
            "Every head-to-head run fares the same in the grid, in physics and in physics with wind.",
        ]
    lines = [
        "",
        "Head-to-head runs whose greedy policy fares differently in the grid, in physics and in "
        "physics with wind (success rate, and mean grid moves per episode). The physics world "
        "observes the drone's measured position, a few centimetres from the cell centre, and wind "
        "moves it further: a policy that is not constant over a cell (a function approximator of "
        "continuous inputs) can choose another action there than in the grid, and a policy stuck "
        "in a loop can be knocked out of it. Success under wind is then partly noise-induced "
        "escape, not robustness.",
        "",
        "| run | grid success | grid moves | physics success | physics moves "
        "| physics + wind success | physics + wind moves |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        cells = [
            f"{row[w]['success_rate']:.2f} | {row[w]['mean_length']:.0f}"
            for w in ("train_pair", "physics", "physics_wind")
        ]
        lines.append(f"| `{row['name']}` | " + " | ".join(cells) + " |")
    return lines


def _figures_and_video(out: Path, payload: dict[str, Any], video: bool) -> list[str]:
    runs = out / "runs"
    lines = [
        "",
        "## Figures",
        "",
        "Drawn from the head-to-head runs with the `relative` observation "
        "(every seed of Q-learning and DQN).",
        "",
    ]
    picks = []
    for algo in ("qlearning", "dqn"):
        for t in payload["trials"]:
            tags = t.get("tags", {})
            if "error" not in t and tags.get("group") == "main" and tags.get("algo") == algo:
                if tags.get("obs") == "relative":
                    picks.append(runs / t["name"])
    try:
        from dronenav_mj.plots import make_plots

        written = make_plots(picks, out / "figures") if picks else []
        lines += [f"![{p.stem}](figures/{p.name})" for p in written]
    except Exception as exc:  # figures are an extra: the numbers above stand without them
        lines.append(f"(figures could not be drawn: {type(exc).__name__}: {exc})")
    lines += _rliable_lines(out, payload)
    if video:
        best = _best_dqn(payload)
        if best is not None:
            lines += _policy_video(out, best, "paper10", "dqn_paper10_physics.mp4")
    return lines


def _section_video(out: Path, payload: dict[str, Any], key: str) -> list[str]:
    """A physics video of the section's best DQN run on its first setting (`KEY_dqn_physics.mp4`)."""
    setting = payload["profile"][key]["settings"][0]["name"]
    best, score = None, -np.inf
    for t in payload["trials"]:
        tags = t.get("tags", {})
        if "error" in t or (tags.get("group"), tags.get("setting"), tags.get("algo")) != (
            key,
            setting,
            "dqn",
        ):
            continue
        grid = t["evals"].get("grid", {})
        value = grid.get("success_rate", 0.0) - 0.01 * (grid.get("path_ratio") or FAILED_PATH_RATIO)
        if value > score:
            best, score = t["name"], value
    if best is None:
        return []
    return _policy_video(out, best, setting, f"{key}_dqn_physics.mp4")


def _policy_video(out: Path, run: str, map_name: str, name: str) -> list[str]:
    """Record OUT/NAME, run's greedy policy flown once in physics, and the report's line for it."""
    try:
        from dronenav_mj.video import make_video

        if not (out / name).exists():
            make_video(
                out=out / name,
                run_dir=out / "runs" / run,
                policy=None,
                world="physics",
                map_spec=None,
                start=None,
                goal=None,
                camera="overview",
                size=(640, 480),
                episodes=1,
                seed=0,
                fps=30,
                progress=False,
            )
    except Exception as exc:  # a video is an extra: the numbers above stand without it
        return [f"(video could not be recorded: {type(exc).__name__}: {exc})"]
    return [
        "",
        f"Video of the best DQN policy (`{run}`) flying {map_name} in physics: [{name}]({name})",
    ]


def _rliable_lines(out: Path, payload: dict[str, Any]) -> list[str]:
    """The across-seed figures (experiments/figures.py) of every head-to-head group."""
    lines = [
        "",
        "### Across seeds (rliable-style)",
        "",
        "Every head-to-head group, both observations: IQM learning curves with stratified-"
        "bootstrap 95% bands, performance profiles, the probability that an algorithm finds a "
        "shorter path than Q-learning, and IQM/mean interval estimates (Agarwal et al. 2021).",
        "",
    ]
    try:
        from dronenav_mj.experiments.figures import make_rliable_figures

        written = make_rliable_figures(payload, out / "runs", out / "figures")
        lines += [f"![{p.stem}](figures/{p.name})" for p in written]
    except Exception as exc:  # figures are an extra: the numbers above stand without them
        lines.append(f"(figures could not be drawn: {type(exc).__name__}: {exc})")
    return lines


VIDEO_MAX_STEPS = 40
"""The report's video stops after this many grid actions (a failing policy may wander 4·N²)."""


def _best_dqn(payload: dict[str, Any]) -> str | None:
    best, score = None, -np.inf
    for t in payload["trials"]:
        tags = t.get("tags", {})
        if "error" in t or tags.get("group") != "main" or tags.get("algo") != "dqn":
            continue
        tp = t["evals"].get("train_pair", {})
        value = tp.get("success_rate", 0.0) - 0.01 * (tp.get("path_ratio") or FAILED_PATH_RATIO)
        if value > score:
            best, score = t["name"], value
    return best
