#!/usr/bin/env python
"""Record the CBS optimum of a multi-drone scenario flown in MuJoCo (every drone in view).

`--map`, `--agents`, `--scen` pick the scenario (as `dronenav_mj.parallel_env`); the video is
an MP4 or GIF (`--out`). Prints what it wrote and writes JSON with `--json FILE`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import dronenav_mj
from dronenav_mj.mapf import solve
from dronenav_mj.multi_rollout import plan_joint_actions
from dronenav_mj.multi_video import record_flight


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--map", default="open10")
    p.add_argument("--agents", type=int, default=4)
    p.add_argument("--scen", default="random:0")
    p.add_argument("--out", type=Path, default=Path("multi_flight.mp4"))
    p.add_argument("--fps", type=int, default=25)
    p.add_argument("--size", default="640x480")
    p.add_argument("--camera", default="top")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    env = dronenav_mj.parallel_env(
        map=args.map, agents=args.agents, scen=args.scen, world="physics"
    )
    sc = env.task.scenario
    plan = solve(sc.grid, sc.starts, sc.goals)
    t0 = time.perf_counter()
    result = record_flight(
        env, plan_joint_actions(env, plan), args.out, args.fps, (w, h), args.camera
    )
    result.update(
        sum_of_costs=plan.sum_of_costs, makespan=plan.makespan, wall_s=time.perf_counter() - t0
    )
    print(json.dumps(result))
    if args.json:
        args.json.write_text(json.dumps(result))


if __name__ == "__main__":
    main()
