#!/usr/bin/env python
"""Do the multi-drone grid and physics worlds agree? Random scenarios x random joint actions.

For each of `--scenarios` seeded random scenarios (K drones on each map) and `--sequences`
random joint action sequences, both worlds replay the same actions; an episode agrees when every
drone's outcome (goal, collision, off_grid, move), cell and collision partners match at every
step. Also flies the CBS optimum of each scenario in physics (arrivals and contacts), and counts
the grid episodes' collisions by what was hit (drone, pillar, mover). Prints a table and writes
JSON with `--json FILE`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import dronenav_mj
from dronenav_mj.mapf import solve
from dronenav_mj.multi_rollout import (
    compare,
    plan_joint_actions,
    plan_outcome,
    random_joint,
    replay,
)


def _collisions(trace: list[dict[str, tuple]]) -> list[str]:
    """What each collision of a trace hit: drone, pillar or mover."""
    out = []
    for step in trace:
        for outcome, _, hit in step.values():
            if outcome == "collision":
                kind = "drone" if hit[0].startswith("drone_") else hit[0].rstrip("0123456789")
                out.append(kind if kind in ("drone", "mover") else "pillar")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--maps", nargs="+", default=["open10", "paper10"])
    p.add_argument("--agents", type=int, nargs="+", default=[2, 4])
    p.add_argument("--scenarios", type=int, default=5)
    p.add_argument("--sequences", type=int, default=4)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    rows = []
    for map_name in args.maps:
        for k in args.agents:
            t0 = time.perf_counter()
            episodes = agree_eps = agree_steps = steps = 0
            plans_ok = plans = 0
            hits = {"drone": 0, "pillar": 0, "mover": 0}
            rng = np.random.default_rng(0)
            for s in range(args.scenarios):
                kw = dict(map=map_name, agents=k, scen=f"random:{s}")
                grid_env = dronenav_mj.parallel_env(world="grid", **kw)
                phys_env = dronenav_mj.parallel_env(world="physics", **kw)
                for _ in range(args.sequences):
                    joint = random_joint(rng, args.steps, k)
                    a, b = replay(grid_env, joint), replay(phys_env, joint)
                    for kind in _collisions(a):
                        hits[kind] += 1
                    ok, total = compare(a, b)
                    episodes += 1
                    agree_eps += ok == total
                    agree_steps += ok
                    steps += total
                sc = grid_env.task.scenario
                plan = solve(sc.grid, sc.starts, sc.goals)
                flown = plan_outcome(replay(phys_env, plan_joint_actions(phys_env, plan)))
                plans += 1
                plans_ok += len(flown["arrived"]) == k and not flown["collided"]
            rows.append(
                {
                    "map": map_name,
                    "agents": k,
                    "episodes": episodes,
                    "episode_agreement": agree_eps / episodes,
                    "drone_step_agreement": agree_steps / max(steps, 1),
                    "plans_flown_to_every_goal": plans_ok / plans,
                    "collisions": hits,
                    "wall_s": time.perf_counter() - t0,
                }
            )
            r = rows[-1]
            print(
                f"{map_name:<10} K={k}  episodes {episodes}  agreement {r['episode_agreement']:.3f} "
                f"(drone-steps {r['drone_step_agreement']:.4f})  CBS plans flown "
                f"{r['plans_flown_to_every_goal']:.2f}  collisions {hits}  {r['wall_s']:.1f} s",
                flush=True,
            )
    if args.json:
        args.json.write_text(
            json.dumps({"rows": rows, "args": vars(args) | {"json": str(args.json)}}, indent=1)
        )


if __name__ == "__main__":
    main()
