#!/usr/bin/env python
"""What a grid-perfect policy is worth on the rigid-body drone: the A* oracle flown in MuJoCo
under growing disturbances.

The policy replans A* from the drone's current cell after every action, so it is optimal in
the grid world; every failure here is the physics world's (the PD controller, wind, noise,
contacts). Each condition runs `--episodes` seeded episodes on `--map`; the table gives the
success, collision and timeout rates, the minimum clearance to a pillar surface (drone
centre) and the mean flight time of successful episodes. Writes JSON with `--json FILE`.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.agents.base import atomic_write_bytes
from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.evaluate import astar_policy, evaluate

CONDITIONS: list[tuple[str, dict[str, float]]] = [
    ("nominal", {}),
    *[(f"wind {w:g} N", {"wind": w}) for w in (0.5, 1.0, 1.5, 2.0, 3.0)],
    *[(f"gust {g:g} N", {"gust": g}) for g in (0.3, 1.0, 2.0)],
    *[(f"sensor noise {s:g} m", {"sensor_noise": s}) for s in (0.05, 0.1, 0.2, 0.3)],
    *[(f"mass ±{int(m * 100)}%", {"mass_jitter": m}) for m in (0.2, 0.5)],
    ("wind 0.5 N + gust 0.3 N", {"wind": 0.5, "gust": 0.3}),
]


def run_condition(map_name: str, settings: dict[str, float], episodes: int, seed: int) -> dict:
    """Greedy A* episodes in the physics world under one set of disturbances."""
    env = QuadNavEnv(map_name, **settings)
    try:
        t0 = time.perf_counter()
        result = evaluate(env, astar_policy(env), episodes, seed)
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
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")

    rows: list[dict[str, Any]] = []
    header = "| condition | success | collision | timeout | min clearance (m) | flight time (s) |"
    print(header)
    print("|---|---|---|---|---|---|")
    for name, settings in CONDITIONS:
        row = {"condition": name, "settings": settings}
        row.update(run_condition(args.map, settings, args.episodes, args.seed))
        rows.append(row)
        print(
            f"| {name} | {row['success_rate']:.2f} | {row['collision_rate']:.2f} | "
            f"{row['timeout_rate']:.2f} | {row['min_clearance']:.2f} | "
            f"{row['flight_time_success']:.1f} |",
            flush=True,
        )
    if args.json is not None:
        payload = {"map": args.map, "episodes": args.episodes, "seed": args.seed, "rows": rows}
        text = json.dumps(payload, indent=2, default=lambda v: None)
        atomic_write_bytes(args.json, (text.replace("NaN", "null") + "\n").encode())


if __name__ == "__main__":
    main()
