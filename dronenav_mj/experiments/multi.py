"""The multi-drone section of `reproduce`: learned drones against the CBS optimum, in both worlds.

For every map, K and seed the scenario is `random:SEED` (K seeded, solvable start/goal pairs).
Each algorithm trains on it in the grid vector env (`multi_run.train_multi`, an ordinary
multi-drone run directory per trial); its greedy policy then flies one episode in the grid and
one in MuJoCo. Per trial: success (every drone at its goal), sum of costs and makespan over
the CBS optimum (of successful episodes), drone–drone and drone–pillar collisions per drone,
and whether the two worlds agree on success.
"""

from __future__ import annotations

import json
import shutil
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ALGOS = {"shared-dqn": ("dqn", True), "iql": ("qlearning", False)}
"""The section's algorithms: (registry algo, parameter sharing)."""
WORLDS = ("grid", "physics")
VIDEO = "multi_k4_physics.mp4"
VIDEO_AGENTS = 4


@dataclass(frozen=True, kw_only=True)
class MultiSection:
    """Budgets of the multi-drone section (frozen; every field named in the profiles)."""

    maps: tuple[str, ...] = ("open10", "paper10")
    """Maps of the section."""
    agents: tuple[int, ...] = (2, 4, 8)
    """Numbers of drones K."""
    seeds: int = 10
    """Seeds (scenario `random:SEED`, agents and env seeded alike) per map, K and algorithm."""
    algos: tuple[str, ...] = tuple(ALGOS)
    """Algorithms (keys of ALGOS)."""
    episodes: dict[str, int] = field(default_factory=lambda: {"shared-dqn": 200, "iql": 600})
    """Training episodes per algorithm."""
    copies: int = 4
    """Env copies of the training vector env."""
    obs_mode: str = "relative"
    """Observation of every drone."""
    max_episode_steps: int = 50
    """Time limit of training and evaluation episodes."""
    agent: dict[str, dict[str, str]] = field(
        default_factory=lambda: {"shared-dqn": {"train_freq": "4"}}
    )
    """Config overrides per algorithm (`--set` values): the shared DQN learns every 4th drone
    step (SB3's default), as its K·copies transitions a step would otherwise cost K·copies
    gradient steps."""

    def __post_init__(self) -> None:
        unknown = [a for a in self.algos if a not in ALGOS]
        if unknown:
            raise ValueError(
                f"unknown multi-drone algorithm {unknown[0]!r} (known: shared-dqn, iql)"
            )
        missing = [a for a in self.algos if a not in self.episodes]
        if missing:
            raise ValueError(f"no episode budget for {missing[0]!r}")
        for k in self.agents:
            if isinstance(k, bool) or not isinstance(k, int) or k < 1:
                raise ValueError(f"agents must be positive integers, got {k!r}")


def multi_text(section: MultiSection) -> str:
    """What a multi-drone section runs, in a few words."""
    ks = "/".join(str(k) for k in section.agents)
    return f"K = {ks} drones on {', '.join(section.maps)}, {section.seeds} seeds"


def trial_specs(section: MultiSection) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """(name, run, tags) of every trial of the section."""
    from dronenav_mj.multi_run import MultiRunConfig

    out = []
    for m in section.maps:
        for k in section.agents:
            for algo in section.algos:
                name, shared = ALGOS[algo]
                for s in range(section.seeds):
                    cfg = MultiRunConfig(
                        map=m,
                        agents=k,
                        scen=f"random:{s}",
                        algo=name,
                        shared=shared,
                        episodes=section.episodes[algo],
                        copies=section.copies,
                        obs_mode=section.obs_mode,
                        max_episode_steps=section.max_episode_steps,
                        seed=s,
                        agent=dict(section.agent.get(algo, {})),
                    )
                    run = {
                        "task": "multi",
                        "algo": name,
                        "episodes": cfg.episodes,
                        "multi": cfg.to_dict(),
                    }
                    tags = {"group": "multi", "map": m, "agents": k, "algo": algo, "seed": s}
                    out.append((f"multi-{m}-k{k}-{algo}-s{s}", run, tags))
    return out


def run_multi_trial(
    name: str, run: dict[str, Any], tags: dict[str, Any], run_dir: Path
) -> dict[str, Any]:
    """Train (unless trained) and evaluate one trial; its result."""
    from dronenav_mj.mapf import solve
    from dronenav_mj.multi_run import CONFIG, MultiRunConfig, load_multi_run, multi_env, train_multi
    from dronenav_mj.multi_train import evaluate_multi

    cfg = MultiRunConfig.from_dict(run["multi"])
    if not (run_dir / CONFIG).is_file():
        if run_dir.exists():
            shutil.rmtree(run_dir)
        train_multi(cfg, run_dir)
    cfg, agents = load_multi_run(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    env = multi_env(cfg, "grid")
    sc = env.task.scenario
    plan = solve(sc.grid, sc.starts, sc.goals, cfg.allow_wait)
    evals = {}
    for world in WORLDS:
        world_env = env if world == "grid" else multi_env(cfg, world)
        try:
            (evals[world],) = evaluate_multi(agents, world_env, seed=cfg.seed)
        finally:
            world_env.close()
    return {
        "name": name,
        "tags": tags,
        "config": cfg.to_dict(),
        "summary": summary,
        "optimum": {
            "sum_of_costs": plan.sum_of_costs,
            "makespan": plan.makespan,
            "solver": plan.solver,
            "optimal": plan.optimal,
        },
        "evals": evals,
    }


# ---------------------------------------------------------------- the table


def _rate(values: list[float]) -> float | None:
    return statistics.mean(values) if values else None


def aggregate_multi(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (map, K, algorithm): success, ratios over the optimum, collisions, agreement."""
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        tags = r.get("tags", {})
        if tags.get("group") == "multi" and "error" not in r:
            groups.setdefault((tags["map"], tags["agents"], tags["algo"]), []).append(r)
    rows = []
    for (m, k, algo), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2])):
        row: dict[str, Any] = {"map": m, "agents": k, "algo": algo, "seeds": len(rs)}
        for w in WORLDS:
            ok = [r for r in rs if r["evals"][w]["success"]]
            row[f"{w}_success"] = len(ok) / len(rs)
            row[f"{w}_soc_ratio"] = _rate(
                [r["evals"][w]["sum_of_costs"] / r["optimum"]["sum_of_costs"] for r in ok]
            )
            row[f"{w}_makespan_ratio"] = _rate(
                [r["evals"][w]["makespan"] / r["optimum"]["makespan"] for r in ok]
            )
            row[f"{w}_drone_collisions"] = _rate(
                [r["evals"][w]["drone_collisions"] / k for r in rs]
            )
            row[f"{w}_pillar_collisions"] = _rate(
                [r["evals"][w]["pillar_collisions"] / k for r in rs]
            )
        row["agree"] = _rate([float(_same(r["evals"]["grid"], r["evals"]["physics"])) for r in rs])
        row["optimal"] = sum(r["optimum"]["optimal"] for r in rs)
        rows.append(row)
    return rows


OUTCOME_KEYS = (
    "success",
    "goals",
    "sum_of_costs",
    "makespan",
    "drone_collisions",
    "pillar_collisions",
)


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two worlds' episodes of one policy end alike (every summary figure equal)."""
    return all(a[key] == b[key] for key in OUTCOME_KEYS)


def _f(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def report_lines(out: Path, payload: dict[str, Any], video: bool) -> list[str]:
    """The section of report.md (empty when the profile has no multi-drone section)."""
    section = payload["profile"].get("multi")
    rows = payload.get("multi") or []
    if not section:
        return []
    lines = [
        "",
        "## Several drones: learned policies against the CBS optimum",
        "",
        f"Scenario `random:SEED` of each map and K; {section['seeds']} seeds; trained in the grid "
        f"vector env ({section['copies']} copies, `{section['obs_mode']}` observation, time limit "
        f"{section['max_episode_steps']} steps; episodes: "
        + ", ".join(f"{a} {n}" for a, n in section["episodes"].items())
        + "), then one greedy episode in the grid and one in MuJoCo. Success: every drone at its "
        "goal. Ratios over the CBS optimum (sum of costs, makespan) are over the successful "
        "episodes; collisions are per drone per episode; *agree*: the two worlds' episodes end "
        "alike (success, goals, sum of costs, makespan, collisions).",
        "",
        "| map | K | algorithm | seeds | success grid / physics | sum of costs / optimum "
        "grid / physics | makespan / optimum grid / physics | drone–drone collisions grid / "
        "physics | drone–pillar collisions grid / physics | agree |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cols = [
            f"`{r['map']}`",
            str(r["agents"]),
            r["algo"],
            str(r["seeds"]),
            *(
                f"{_f(r[f'grid_{key}'])} / {_f(r[f'physics_{key}'])}"
                for key in (
                    "success",
                    "soc_ratio",
                    "makespan_ratio",
                    "drone_collisions",
                    "pillar_collisions",
                )
            ),
            _f(r["agree"]),
        ]
        lines.append("| " + " | ".join(cols) + " |")
    not_optimal = sum(r["seeds"] - r["optimal"] for r in rows)
    if not_optimal:
        lines += [
            "",
            f"({not_optimal} trial optima are prioritized plans: CBS passed its node limit.)",
        ]
    if video:
        lines += _video_lines(out, payload)
    return lines


def _video_lines(out: Path, payload: dict[str, Any]) -> list[str]:
    """Record the K = 4 flight (a shared DQN that succeeds in physics, else the CBS plan)."""
    picks = [
        t
        for t in payload["trials"]
        if t.get("tags", {}).get("group") == "multi"
        and "error" not in t
        and t["tags"]["agents"] == VIDEO_AGENTS
    ]
    if not picks:
        return []
    maps = payload["profile"]["multi"]["maps"]
    picks.sort(
        key=lambda t: (
            -maps.index(t["tags"]["map"]),
            t["tags"]["algo"] != "shared-dqn",
            t["tags"]["seed"],
        )
    )
    flown = [t for t in picks if t["evals"]["physics"]["success"]]
    target = out / VIDEO
    try:
        what = _record(out, flown[0] if flown else picks[0], target, plan=not flown)
    except Exception as exc:  # the video is an extra: the table stands without it
        return ["", f"(video could not be recorded: {type(exc).__name__}: {exc})"]
    return ["", f"Video, {what}: [{VIDEO}]({VIDEO})"]


def _record(out: Path, trial: dict[str, Any], target: Path, plan: bool) -> str:
    from dronenav_mj.mapf import solve
    from dronenav_mj.multi_rollout import plan_joint_actions
    from dronenav_mj.multi_run import MultiRunConfig, load_multi_run, multi_env
    from dronenav_mj.multi_video import record_flight

    cfg = MultiRunConfig.from_dict(trial["config"])
    env = multi_env(cfg, "physics")
    tags = trial["tags"]
    where = f"`{tags['map']}`, K = {tags['agents']}, `random:{tags['seed']}`, in MuJoCo"
    if plan:
        sc = env.task.scenario
        joint = plan_joint_actions(env, solve(sc.grid, sc.starts, sc.goals, cfg.allow_wait))
        what = f"the CBS optimum of {where} (no learned K = {VIDEO_AGENTS} policy succeeded in physics)"
        policy = None
    else:
        _, agents = load_multi_run(out / "runs" / trial["name"])
        joint, policy = [], agents
        what = f"the greedy {tags['algo']} policy of `{trial['name']}` on {where}"
    if not target.exists():
        record_flight(env, joint, target, size=(480, 360), seed=cfg.seed, policy=policy)
    env.close()
    return what
