"""CPU time of physics evaluation: episode by episode on one QuadNavEnv (the runner's way
before, still `runner._evaluate`) against the copies of one QuadNavVectorEnv
(`runner._physics_together`, its way now), for one run or a group of runs.

    .venv/bin/python scripts/bench_physics_eval.py [--map paper10] [--slip 0.1] [--episodes 5]
        [--runs 1] [--run DIR] [--rounds 3] [--json FILE]

`--runs K` evaluates K runs (the lanes of a lockstep group): every run's `--episodes` seeded
episodes (seeds 0, 1, …, as the stochastic section flies them) with a policy of its own: a
trained run's greedy one (`--run`, a run directory, the same for all K) or, without it, A* from
the copy's cell to the map's goal with run k's own deterministic deviations (a function of the
observation and the step's info, so both ways fly the same). Each round times both ways once,
interleaved, in this process's CPU time (`time.process_time`, threads included); the figures are
the medians over the rounds, and every round checks that both ways give the same evaluation,
number for number.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.experiments.runner import EvalSpec, _evaluate, _physics_together, _trained
from dronenav_mj.maps import astar_path, load_map, path_actions
from dronenav_mj.train import RunConfig


def astar_to_goal(map_spec: str, run: int) -> Any:
    """A policy of (obs, info): the first move of a shortest path from info's cell to the goal,
    but on one observation in eight (by a hash of it and `run`) a move of the hash."""
    grid = load_map(map_spec)

    def policy(obs: Any, info: dict[str, Any]) -> int:
        h = zlib.crc32(bytes([run]) + np.asarray(obs, dtype=np.float32).tobytes())
        if h % 8 == 0:
            return (h >> 3) % 4
        cell = tuple(int(v) for v in info["cell"])
        path = astar_path(grid, cell, grid.goal)
        return path_actions(path[:2], grid.size)[0] if path and len(path) > 1 else 0

    return policy


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b and type(a) is type(b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="paper10")
    parser.add_argument("--slip", type=float, default=0.1)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--max-steps", type=int, default=100)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--run", type=Path, default=None)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    env = {"max_episode_steps": args.max_steps, "slip": args.slip}
    if args.run is not None:
        cfg = RunConfig.from_dict(json.loads((args.run / "config.json").read_text()))
        factory = _trained(args.run)[0]
        factories, policy_name = [factory] * args.runs, str(args.run)
    else:
        cfg = RunConfig(map=args.map, obs_mode="relative")
        policies = [astar_to_goal(args.map, k) for k in range(args.runs)]
        factories = [lambda e, p=p: p for p in policies]
        policy_name = "astar with deviations"
    cfg = RunConfig.from_dict({**cfg.to_dict(), "env": {**cfg.env, **env}})
    spec = EvalSpec("physics", world="physics", episodes=args.episodes, seeded=True)
    jobs = [
        (RunConfig.from_dict({**cfg.to_dict(), "seed": k}), spec, f)
        for k, f in enumerate(factories)
    ]
    before, after = [], []
    for _ in range(args.rounds):
        t0 = time.process_time()
        old = [_evaluate(*job) for job in jobs]
        t1 = time.process_time()
        new = _physics_together(jobs, min_copies=2)
        t2 = time.process_time()
        if not all(_equal(a, b) for a, b in zip(old, new, strict=True)):
            raise SystemExit("bench_physics_eval: the two evaluations differ")
        before.append(t1 - t0)
        after.append(t2 - t1)
    result = {
        "map": cfg.map,
        "slip": args.slip,
        "runs": args.runs,
        "episodes": args.episodes,
        "policy": policy_name,
        "actions": sum(r["length"] for o in old for r in o["rollouts"]),
        "outcomes": [[[r["outcome"], r["length"]] for r in o["rollouts"]] for o in old],
        "per_episode_cpu_s": before,
        "vector_cpu_s": after,
        "per_episode_cpu_s_median": statistics.median(before),
        "vector_cpu_s_median": statistics.median(after),
        "speedup": statistics.median(b / a for b, a in zip(before, after, strict=True)),
    }
    print(json.dumps({k: v for k, v in result.items() if k != "outcomes"}))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
