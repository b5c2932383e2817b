#!/usr/bin/env python
"""What a grid-perfect policy is worth on the rigid-body drone: the A* oracle (and trained
runs) flown in MuJoCo under growing disturbances.

The oracle replans A* from the drone's current cell after every action, so it is optimal in
the grid world; every failure of it is the physics world's (the PD controller, wind, noise,
contacts). `--run DIR` adds the greedy policy of a trained run (repeatable): grid-perfect on
the cells it trained on, but a disturbance can put the drone in cells it never visited.
Each condition runs `--episodes` seeded episodes, the oracle on `--map`, a run on its own map;
the table gives the success, collision and timeout rates, the minimum clearance to a pillar
surface (drone centre) and the mean flight time of successful episodes. `--only TEXT` keeps
the conditions whose name contains TEXT. `--json FILE` writes {condition: {"success",
"collision", "timeout", "unstable", "min_clearance", "flight_time", "wall_s"}} for the A*
oracle, and each trained run's figures under the condition's "runs" key by run name.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.agents.base import atomic_write_bytes
from dronenav_mj.agents.registry import load_agent
from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.evaluate import agent_policy, astar_policy, evaluate
from dronenav_mj.train import env_from_config, load_run_config

CONDITIONS: list[tuple[str, dict[str, float]]] = [
    ("nominal", {}),
    *[(f"wind {w:g} N", {"wind": w}) for w in (0.5, 1.0, 1.5, 2.0, 3.0)],
    *[(f"gust {g:g} N", {"gust": g}) for g in (0.3, 1.0, 2.0)],
    *[(f"sensor noise {s:g} m", {"sensor_noise": s}) for s in (0.05, 0.1, 0.2, 0.3)],
    *[(f"mass ±{int(m * 100)}%", {"mass_jitter": m}) for m in (0.2, 0.5)],
    ("wind 0.5 N + gust 0.3 N", {"wind": 0.5, "gust": 0.3}),
]


def run_condition(
    run: Path | None, map_name: str, settings: dict[str, float], episodes: int, seed: int
) -> dict:
    """Greedy episodes of the A* oracle (run None) or a trained run, in the physics world."""
    if run is None:
        env = QuadNavEnv(map_name, **settings)
        policy = astar_policy(env)
    else:
        cfg = load_run_config(run)
        cfg = dataclasses.replace(cfg, env={**cfg.env, **settings})
        env = env_from_config(cfg, world="physics", start_goal="fixed")
        policy = agent_policy(load_agent(run / "agent.pt"))
    try:
        t0 = time.perf_counter()
        result = evaluate(env, policy, episodes, seed)
        wall = time.perf_counter() - t0
    finally:
        env.close()
    rollouts = result.pop("rollouts")
    flights = [r["flight_time"] for r in rollouts if r["success"]]
    clearances = [r["min_clearance"] for r in rollouts if r["min_clearance"] is not None]
    return {
        **{k: result[k] for k in ("success_rate", "collision_rate", "timeout_rate")},
        "unstable_rate": result["unstable_rate"],
        "min_clearance": float(min(clearances)) if clearances else math.nan,
        "flight_time_success": float(np.mean(flights)) if flights else math.nan,
        "wall_s": wall,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="paper10")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run", type=Path, action="append", default=[], metavar="DIR")
    parser.add_argument("--only", action="append", default=[], metavar="TEXT")
    parser.add_argument("--no-astar", action="store_true", help="only the --run policies")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    for run in args.run:
        if not (run / "agent.pt").is_file():
            parser.error(f"{run}: not a finished training run (no agent.pt)")
    conditions = [c for c in CONDITIONS if not args.only or any(t in c[0] for t in args.only)]
    policies: list[Path | None] = ([] if args.no_astar else [None]) + list(args.run)
    if not conditions or not policies:
        parser.error("nothing to run: no condition matches --only, or --no-astar without --run")

    rows: list[dict[str, Any]] = []
    print(
        "| policy | condition | success | collision | timeout | min clearance (m) | flight time (s) |"
    )
    print("|---|---|---|---|---|---|---|")
    for run in policies:
        label = "A* oracle" if run is None else run.name
        for name, settings in conditions:
            row = {"policy": label, "condition": name, "settings": settings}
            row.update(run_condition(run, args.map, settings, args.episodes, args.seed))
            rows.append(row)
            print(
                f"| {label} | {name} | {row['success_rate']:.2f} | {row['collision_rate']:.2f} | "
                f"{row['timeout_rate']:.2f} | {row['min_clearance']:.2f} | "
                f"{row['flight_time_success']:.1f} |",
                flush=True,
            )
    if args.json is not None:
        payload: dict[str, dict[str, Any]] = {}
        for row in rows:
            figures = {
                "success": row["success_rate"],
                "collision": row["collision_rate"],
                "timeout": row["timeout_rate"],
                "unstable": row["unstable_rate"],
                "min_clearance": row["min_clearance"],
                "flight_time": row["flight_time_success"],
                "wall_s": row["wall_s"],
                "episodes": args.episodes,
            }
            entry = payload.setdefault(row["condition"], {})
            if row["policy"] == "A* oracle":
                entry.update(figures)
            else:
                entry.setdefault("runs", {})[row["policy"]] = figures
        text = json.dumps(payload, indent=2, default=lambda v: None)
        atomic_write_bytes(args.json, (text.replace("NaN", "null") + "\n").encode())


if __name__ == "__main__":
    main()
