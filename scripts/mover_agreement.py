#!/usr/bin/env python
"""Grid ≡ physics on mover maps: the same random action sequences in both worlds, step by step.

Each of `--maps` random mover maps (`random:N:DENSITY:SEED:MOVERS`, seeds 0, 1, ...) gets
`--sequences` random action sequences of `--length` actions (seeded), replayed in GridNavEnv
and QuadNavEnv from reset(seed=k) until the episode ends. A sequence agrees when every step
has the same outcome, cell, reward and `collision_with` in both worlds. With `--slip p` both
worlds draw the same slips (the slip is the only draw of a step without disturbances).
Prints the agreement rate and the first disagreements; `--json FILE` writes every figure.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.agents.base import atomic_write_bytes
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.maps import load_map
from dronenav_mj.sim.movers import MOVER_TIME


def replay(env: Any, actions: list[int], seed: int) -> list[tuple]:
    """(outcome, cell, reward, collision_with, slipped) of every step until the episode ends."""
    env.reset(seed=seed)
    steps = []
    for a in actions:
        _, reward, terminated, truncated, info = env.step(a)
        cell = tuple(int(v) for v in info["cell"])
        steps.append(
            (info["outcome"], cell, round(reward, 6), info.get("collision_with"), info["slipped"])
        )
        if terminated or truncated:
            break
    return steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=20)
    parser.add_argument("--sequences", type=int, default=20)
    parser.add_argument("--length", type=int, default=30)
    parser.add_argument("--size", type=int, default=8)
    parser.add_argument("--density", type=float, default=0.15)
    parser.add_argument("--movers", type=int, default=3)
    parser.add_argument("--slip", type=float, default=0.0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    t0 = time.perf_counter()
    agree = total = steps = mover_hits = 0
    outcomes: dict[str, int] = {}
    disagreements = []
    for m in range(args.maps):
        grid = load_map(f"random:{args.size}:{args.density:g}:{m}:{args.movers}")
        worlds = (GridNavEnv(grid, slip=args.slip), QuadNavEnv(grid, slip=args.slip))
        rng = np.random.default_rng(m)
        for k in range(args.sequences):
            actions = rng.integers(0, 4, size=args.length).tolist()
            a, b = (replay(env, actions, k) for env in worlds)
            total += 1
            steps += len(a)
            agree += a == b
            last = a[-1]
            kind = "mover collision" if str(last[3]).startswith("mover") else last[0]
            outcomes[kind] = outcomes.get(kind, 0) + 1
            mover_hits += kind == "mover collision"
            if a != b:
                i = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
                disagreements.append(
                    {
                        "map": grid.name,
                        "sequence": k,
                        "step": i,
                        "grid": a[i : i + 1],
                        "physics": b[i : i + 1],
                    }
                )
        worlds[1].close()
    rate = agree / total
    wall = time.perf_counter() - t0
    print("| maps | sequences | steps | mover collisions | agreement | wall (s) |")
    print("|---|---|---|---|---|---|")
    print(
        f"| {args.maps} | {total} | {steps} | {mover_hits} | {rate:.3f} ({agree}/{total}) | {wall:.1f} |"
    )
    print("episode ends (grid):", ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())))
    for d in disagreements[:5]:
        print("disagreement:", d)
    if args.json:
        payload = {
            "maps": args.maps,
            "sequences": total,
            "steps": steps,
            "length": args.length,
            "map_spec": f"random:{args.size}:{args.density:g}:SEED:{args.movers}",
            "slip": args.slip,
            "mover_time_s": MOVER_TIME,
            "agreement": rate,
            "agreed": agree,
            "episode_ends": outcomes,
            "disagreements": disagreements,
            "wall_s": wall,
        }
        atomic_write_bytes(args.json, (json.dumps(payload, indent=2, default=str) + "\n").encode())


if __name__ == "__main__":
    main()
