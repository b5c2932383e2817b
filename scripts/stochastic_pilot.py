"""A budget pilot of the stochastic section: its trials of one algorithm and setting, trained for
EPISODES (a lockstep group where the algorithm has one, else one run after another), evaluated
greedily as the section does (20 seeded grid episodes) at the episodes named by --at, with the
CPU seconds and wall time spent so far.

.venv/bin/python scripts/stochastic_pilot.py --algo dqn --setting slip0.1 --seeds 2 \
    --episodes 1000 --at 250,500,750,1000 [--out DIR] [--json FILE]

Settings: the section's (movers, slip0.1, slip0.2, movers+slip0.1) and `static` (paper10).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from dronenav_mj.agents.registry import agent_config
from dronenav_mj.evaluate import agent_policy
from dronenav_mj.experiments.runner import EvalSpec, _evaluate, _trial_config
from dronenav_mj.experiments.stochastic import SETTINGS, Setting, StochasticSpec, build_trials
from dronenav_mj.lockstep import lockstep_problem, train_group
from dronenav_mj.train import train_run, write_json

PILOT_SETTINGS = (*SETTINGS, Setting("static", "paper10"))
"""The section's settings and, for comparison, the static map under the same time limit."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True)
    parser.add_argument("--setting", required=True, choices=[s.name for s in PILOT_SETTINGS])
    parser.add_argument("--seeds", type=int, default=2, help="seeds 0 … N−1")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--at", default="", help="episodes to evaluate at (default: the last)")
    parser.add_argument("--max-steps", type=int, default=100, help="the section's time limit")
    parser.add_argument("--out", help="run directories (default: a temporary directory)")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    try:
        at = {int(x) for x in args.at.split(",") if x.strip()} or {args.episodes}
        setting = next(s for s in PILOT_SETTINGS if s.name == args.setting)
        spec = StochasticSpec(
            seeds=args.seeds,
            episodes=args.episodes,
            eval_every=args.episodes,
            eval_episodes=20,
            physics_episodes=0,
            max_steps=args.max_steps,
            settings=(setting,),
            algos=(args.algo,),
        )
        trials = build_trials(spec)
        cfgs = [_trial_config(t) for t in trials]
        agent_config(args.algo)  # an unknown algorithm is one line too
    except ValueError as exc:
        print(f"stochastic_pilot: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # as reproduce's workers train
    with tempfile.TemporaryDirectory() as tmp:
        figures = run(trials, cfgs, at, Path(args.out or tmp))
    print(json.dumps({k: v for k, v in figures.items() if k != "evals"}))
    if args.json:
        write_json(args.json, figures)
    return 0


def run(trials: list, cfgs: list, at: set[int], out: Path) -> dict[str, Any]:
    """Train the trials, evaluating each at the episodes `at`; the figures as a dict."""
    grid_eval = EvalSpec("grid", episodes=20, seeded=True)
    evals: list[dict[str, Any]] = []
    t0, c0 = time.perf_counter(), time.process_time()

    def hook(i: int, row: dict[str, Any], agent: Any) -> None:
        if row["episode"] not in at:
            return
        if callable(agent) and not hasattr(agent, "act"):
            agent = agent()  # a lockstep lane hands over a factory
        result = _evaluate(cfgs[i], grid_eval, lambda env: agent_policy(agent))
        point = {
            "trial": trials[i].name,
            "episode": row["episode"],
            "success": result["success_rate"],
            "return": round(result["mean_return"], 2),
            "env_steps": row["env_steps"],
            "wall_s": round(time.perf_counter() - t0, 1),
            "cpu_s": round(time.process_time() - c0, 1),
            "load": round(os.getloadavg()[0], 2),
        }
        evals.append(point)
        print(json.dumps(point), flush=True)

    out.mkdir(parents=True, exist_ok=True)
    if lockstep_problem(cfgs[0]) is None:
        train_group(cfgs, [out / t.name for t in trials], progress=False, on_episode=hook)
    else:
        for i, (cfg, trial) in enumerate(zip(cfgs, trials)):
            train_run(
                cfg,
                out / trial.name,
                progress=False,
                on_episode=lambda row, agent, i=i: hook(i, row, agent),
                tensorboard=False,
            )
    return {
        "algo": cfgs[0].algo,
        "setting": trials[0].tags["setting"],
        "seeds": len(trials),
        "episodes": cfgs[0].episodes,
        "wall_s": round(time.perf_counter() - t0, 1),
        "cpu_s": round(time.process_time() - c0, 1),
        "load": round(os.getloadavg()[0], 2),
        "evals": evals,
    }


if __name__ == "__main__":
    raise SystemExit(main())
