"""`dronenav-mj multi train|eval|video`: several drones on one map from the command line.

`multi train` writes a multi-drone run directory (`multi_run`), `multi eval` flies its greedy
policy in the grid or in MuJoCo against the CBS optimum, `multi video` films a run or the CBS
plan with every drone in view. Scenarios are PettingZoo/MAPF style: `--agents K` drones from
the map's `agent:` lines, a Moving AI `.scen` file (`--scen FILE`, its first K agents) or
`--scen random:SEED`.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

EPILOG = """examples:
  dronenav-mj multi train --map paper10 --agents 4 --scen random:0 --algo dqn --out runs/m4
  dronenav-mj multi train --map paper10 --agents 4 --scen random:0 --algo qlearning \\
      --independent --episodes 600 --out runs/iql4
  dronenav-mj multi eval runs/m4 --world physics
  dronenav-mj multi video runs/m4 --out m4.mp4
  dronenav-mj multi video --policy cbs --map paper10 --agents 4 --scen random:0 --out cbs.mp4
"""


def add_multi_parser(
    sub: Any, positive_int: Callable, seed: Callable, size: Callable
) -> argparse.ArgumentParser:
    """The `multi` subcommand and its train, eval and video subcommands."""
    p = sub.add_parser(
        "multi",
        help="several drones on one map: train, eval, video (PettingZoo/MAPF scenarios)",
        description=__doc__.splitlines()[0],
        epilog=EPILOG,
    )
    msub = p.add_subparsers(dest="multi_command", required=True)

    t = msub.add_parser("train", help="train drones from the multi-drone vector env")
    _scenario_args(t, positive_int)
    t.add_argument("--algo", default="dqn", help="qlearning, dqn, ... (`dronenav-mj algos`)")
    t.add_argument(
        "--independent",
        action="store_true",
        help="one agent per drone (independent learners) instead of one shared agent",
    )
    t.add_argument("--episodes", type=positive_int, default=300, help="training episodes")
    t.add_argument("--copies", type=positive_int, default=4, help="env copies stepped together")
    t.add_argument(
        "--obs", choices=["paper", "relative", "patch"], default="relative", help="observation"
    )
    t.add_argument(
        "--max-steps", type=positive_int, default=None, help="episode time limit (default: 4·N²)"
    )
    t.add_argument("--allow-wait", action="store_true", help="add hover (action 4)")
    t.add_argument("--seed", type=seed, default=0, help="seed of the agents and the env")
    t.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an agent setting (repeatable; `dronenav-mj algos` lists the keys)",
    )
    t.add_argument("--out", type=Path, required=True, help="the new run directory")

    e = msub.add_parser("eval", help="greedy episodes of a run in the grid or in MuJoCo")
    e.add_argument("run_dir", type=Path, help="a multi-drone run directory")
    e.add_argument("--world", choices=["grid", "physics"], default="grid", help="world")
    e.add_argument("--episodes", type=positive_int, default=1, help="episodes (seeds seed, +1, …)")
    e.add_argument("--seed", type=seed, default=None, help="first episode's seed (the run's)")
    e.add_argument("--json", type=Path, default=None, help="write the result here too")

    v = msub.add_parser("video", help="film a run's policy or the CBS plan in MuJoCo")
    v.add_argument("run_dir", type=Path, nargs="?", default=None, help="a multi-drone run")
    v.add_argument("--policy", choices=["cbs"], default=None, help="fly the CBS optimum instead")
    _scenario_args(v, positive_int, required=False)
    v.add_argument("--out", type=Path, required=True, help="the .mp4 or .gif to write")
    v.add_argument("--size", type=size, default=(640, 480), help="WxH pixels")
    v.add_argument("--camera", default="overview", help="overview, or a camera of the scene")
    v.add_argument("--fps", type=positive_int, default=25, help="frames per second")
    return p


def _scenario_args(
    p: argparse.ArgumentParser, positive_int: Callable, required: bool = True
) -> None:
    default = "open10" if required else None
    p.add_argument("--map", default=default, help="built-in name, random:N:DENSITY:SEED or a file")
    p.add_argument(
        "--agents",
        type=positive_int,
        default=None,
        help="number of drones K (default: every agent: line of the map)",
    )
    p.add_argument(
        "--scen",
        default=None,
        help="Moving AI .scen file (its first K agents), random:SEED or random (fresh each episode)",
    )


def cmd_multi(args: argparse.Namespace) -> int:
    """`multi`: run its train, eval or video subcommand."""
    import torch

    torch.set_num_threads(1)
    return {"train": _train, "eval": _eval, "video": _video}[args.multi_command](args)


def _overrides(pairs: list[str]) -> dict[str, str]:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = value.strip()
    return out


def _train(args: argparse.Namespace) -> int:
    from dronenav_mj.multi_run import MultiRunConfig, train_multi

    cfg = MultiRunConfig(
        map=args.map,
        agents=args.agents,
        scen=args.scen,
        algo=args.algo,
        shared=not args.independent,
        episodes=args.episodes,
        copies=args.copies,
        obs_mode=args.obs,
        max_episode_steps=args.max_steps,
        allow_wait=args.allow_wait,
        seed=args.seed,
        agent=_overrides(args.overrides),
    )
    summary = train_multi(cfg, args.out)
    print(
        f"{summary['agents']} drones, {summary['episodes']} episodes: every drone home in "
        f"{summary['success_rate_last100']:.0%} of the last 100 -> {args.out}"
    )
    return 0


def _eval(args: argparse.Namespace) -> int:
    from dronenav_mj.io import write_json
    from dronenav_mj.mapf import solve
    from dronenav_mj.multi_run import load_multi_run, multi_env
    from dronenav_mj.multi_train import evaluate_multi

    cfg, agents = load_multi_run(args.run_dir)
    env = multi_env(cfg, args.world)
    try:
        seed = cfg.seed if args.seed is None else args.seed
        episodes = evaluate_multi(agents, env, args.episodes, seed)
        sc = env.task.scenario
        plan = solve(sc.grid, sc.starts, sc.goals, cfg.allow_wait)
    finally:
        env.close()
    result = {
        "world": args.world,
        "episodes": episodes,
        "success_rate": sum(e["success"] for e in episodes) / len(episodes),
        "optimum": {"sum_of_costs": plan.sum_of_costs, "makespan": plan.makespan},
    }
    if cfg.scen == "random":
        result["optimum"] = None  # a fresh scenario every episode: no single optimum
    if args.json:
        write_json(args.json, result)
    print(json.dumps(result, indent=1))
    return 0


def _video(args: argparse.Namespace) -> int:
    from dronenav_mj.mapf import solve
    from dronenav_mj.multi_rollout import plan_joint_actions
    from dronenav_mj.multi_run import MultiRunConfig, load_multi_run, multi_env
    from dronenav_mj.multi_video import record_flight

    if (args.run_dir is None) == (args.policy is None):
        raise ValueError("give either a RUN_DIR or --policy cbs")
    if args.run_dir is not None:
        if args.map or args.agents or args.scen:
            raise ValueError("a run flies its own scenario: give no --map, --agents or --scen")
        cfg, agents = load_multi_run(args.run_dir)
    else:
        cfg = MultiRunConfig(map=args.map or "open10", agents=args.agents, scen=args.scen)
        agents = None
    env = multi_env(cfg, "physics")
    try:
        joint: list = []
        if agents is None:
            sc = env.task.scenario
            joint = plan_joint_actions(env, solve(sc.grid, sc.starts, sc.goals))
        result = record_flight(
            env, joint, args.out, args.fps, args.size, args.camera, cfg.seed, agents
        )
    finally:
        env.close()
    print(f"{result['frames']} frames, {result['sim_time']:.1f} s simulated -> {result['path']}")
    return 0
