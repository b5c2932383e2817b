#!/usr/bin/env python
"""The multi-drone experiment: learned drones against the CBS optimum, in the grid and in physics.

For each map, K and seed the scenario is `random:SEED` (K seeded, solvable start/goal pairs);
each algorithm trains on it in the grid vector env (`--copies` copies, `--episodes` episodes)
and its greedy policy is flown once in the grid and once in MuJoCo. Per trial: success (every
drone at its goal), sum of costs and makespan over the CBS optimum (successful episodes),
drone–drone and drone–pillar collisions (per drone). Finished trials are kept as
`OUT/trials/*.json` and skipped on rerun; `OUT/results.json` and `OUT/report.md` hold the table.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch

import dronenav_mj
from dronenav_mj.envs.multi_grid import MultiGridVectorEnv
from dronenav_mj.mapf import solve
from dronenav_mj.multi_train import evaluate_multi, fit_multi, make_multi_agents

ALGOS = {"shared-dqn": ("dqn", True), "iql": ("qlearning", False)}


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def trial(
    map_name: str, k: int, seed: int, algo: str, episodes: int, copies: int, obs: str
) -> dict:
    t0 = time.perf_counter()
    kw = dict(map=map_name, agents=k, scen=f"random:{seed}", obs_mode=obs)
    env = MultiGridVectorEnv(copies, **kw)
    sc = env.task.scenario
    plan = solve(sc.grid, sc.starts, sc.goals)
    name, shared = ALGOS[algo]
    agents = make_multi_agents(name, env.task, shared=shared, seed=seed)
    rows = fit_multi(agents, env, episodes, seed=seed)
    out = {
        "map": map_name,
        "agents": k,
        "seed": seed,
        "algo": algo,
        "episodes": episodes,
        "optimum_soc": plan.sum_of_costs,
        "optimum_makespan": plan.makespan,
        "optimal": plan.optimal,
        "train_success_last100": statistics.mean(r["success"] for r in rows[-100:]),
    }
    for world in ("grid", "physics"):
        (res,) = evaluate_multi(agents, dronenav_mj.parallel_env(world=world, **kw), seed=seed)
        out[world] = res
    out["wall_s"] = time.perf_counter() - t0
    return out


def summarise(trials: list[dict]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for t in trials:
        groups.setdefault((t["map"], t["agents"], t["algo"]), []).append(t)
    rows = []
    for (m, k, algo), ts in sorted(groups.items()):
        row = {"map": m, "agents": k, "algo": algo, "seeds": len(ts)}
        for world in ("grid", "physics"):
            ok = [t for t in ts if t[world]["success"]]
            row[f"{world}_success"] = len(ok) / len(ts)
            row[f"{world}_soc_ratio"] = (
                statistics.mean(t[world]["sum_of_costs"] / t["optimum_soc"] for t in ok)
                if ok
                else None
            )
            row[f"{world}_makespan_ratio"] = (
                statistics.mean(t[world]["makespan"] / t["optimum_makespan"] for t in ok)
                if ok
                else None
            )
            row[f"{world}_drone_collisions"] = statistics.mean(
                t[world]["drone_collisions"] / k for t in ts
            )
            row[f"{world}_pillar_collisions"] = statistics.mean(
                t[world]["pillar_collisions"] / k for t in ts
            )
        row["grid_physics_agree"] = statistics.mean(
            t["grid"]["success"] == t["physics"]["success"] for t in ts
        )
        rows.append(row)
    return rows


def _fmt(v: object) -> str:
    return "–" if v is None else f"{v:.2f}" if isinstance(v, float) else str(v)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", nargs="+", default=["open10", "paper10"])
    p.add_argument("--agents", type=int, nargs="+", default=[2, 4, 8])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--copies", type=int, default=4)
    p.add_argument("--obs", default="relative")
    p.add_argument("--out", type=Path, default=Path("runs/multi"))
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    (args.out / "trials").mkdir(parents=True, exist_ok=True)
    trials = []
    for m in args.maps:
        for k in args.agents:
            for seed in range(args.seeds):
                for algo in args.algos:
                    path = args.out / "trials" / f"{m}-k{k}-s{seed}-{algo}.json"
                    if path.exists():
                        trials.append(json.loads(path.read_text()))
                        continue
                    t = trial(m, k, seed, algo, args.episodes, args.copies, args.obs)
                    _write(path, json.dumps(t))
                    trials.append(t)
                    print(
                        f"{m} K={k} seed {seed} {algo}: grid {t['grid']['success']} "
                        f"physics {t['physics']['success']} ({t['wall_s']:.0f} s)",
                        flush=True,
                    )
    rows = summarise(trials)
    keys = list(rows[0])
    table = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    table += ["| " + " | ".join(_fmt(r[key]) for key in keys) + " |" for r in rows]
    print("\n".join(table))
    result = {"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows, "trials": trials}
    _write(args.out / "results.json", json.dumps(result, indent=1))
    _write(args.out / "report.md", "\n".join(table) + "\n")
    if args.json:
        _write(args.json, json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
