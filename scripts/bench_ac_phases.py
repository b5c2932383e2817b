"""Where one stochastic-section actor-critic trial spends its CPU time: each phase's process
time (exclusive of the phases it calls), calls and microseconds a call and a training step.

.venv/bin/python scripts/bench_ac_phases.py --algo anidvn --setting movers --episodes 400 \
    [--eval-every 50] [--json FILE]

The trial is the section's own (build_trials: time limit 100, 20 seeded greedy grid episodes at
the end, a one-episode greedy curve evaluation every --eval-every episodes), trained through
runner._train_and_evaluate on one torch thread as a worker trains it. `trial(rest)` is mostly
the first optimizer's one-time import of torch._dynamo (once per worker process, not per run).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from dronenav_mj import runlog, train
from dronenav_mj.agents.anidvn import ANIDVNAgent
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.experiments import runner
from dronenav_mj.experiments.stochastic import SETTINGS, StochasticSpec, build_trials

AC_ALGOS = ("anidvn", "ac", "ac-ani", "ac-dvn")


class Phases:
    """Exclusive CPU seconds and calls per phase name (a phase's callees are not its own)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.stack: list[str] = []
        self.where = "train"

    def wrap(self, fn: Callable, name_of: Callable[..., str]) -> Callable:
        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            name = name_of(*args, **kwargs)
            start = time.process_time()
            if self.stack:
                self.seconds[self.stack[-1]] += start
            self.stack.append(name)
            self.seconds.setdefault(name, 0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                end = time.process_time()
                self.seconds[name] += end - start
                self.calls[name] = self.calls.get(name, 0) + 1
                self.stack.pop()
                if self.stack:
                    self.seconds[self.stack[-1]] -= end

        return timed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="anidvn", choices=AC_ALGOS)
    parser.add_argument("--setting", default="movers", choices=[s.name for s in SETTINGS])
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    try:
        spec = StochasticSpec(
            seeds=1,
            episodes=args.episodes,
            eval_every=args.eval_every,
            eval_episodes=20,
            physics_episodes=0,
            max_steps=100,
            settings=tuple(s for s in SETTINGS if s.name == args.setting),
            algos=(args.algo,),
        )
    except ValueError as exc:
        print(f"bench_ac_phases: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    trial = build_trials(spec)[0]
    ph = Phases()

    def explore_name(agent: Any, obs: Any, explore: bool = True) -> str:
        return f"{ph.where}:act" + ("" if explore else "(greedy)")

    def update_name(agent: Any) -> str:
        return "update" if agent._buffer else "update(empty)"

    patches = [
        (ANIDVNAgent, "act", explore_name),
        (ANIDVNAgent, "observe", lambda *a, **k: "observe"),
        (ANIDVNAgent, "update", update_name),
        (ANIDVNAgent, "end_episode", lambda *a, **k: "end_episode"),
        (GridNavEnv, "step", lambda *a, **k: f"{ph.where}:env.step"),
        (GridNavEnv, "reset", lambda *a, **k: f"{ph.where}:env.reset"),
        (runlog.RunLog, "episode", lambda *a, **k: "log.episode"),
        (train, "save_checkpoint", lambda *a, **k: "save_checkpoint"),
        (train, "fit", lambda *a, **k: "fit(loop rest)"),
        (runner, "_trained", lambda *a, **k: "load trained agent"),
    ]
    saved = [(obj, attr, getattr(obj, attr)) for obj, attr, _ in patches]
    greedy_hook, evaluated = runner._greedy_hook, runner._evaluated

    def hook(*a: Any, **k: Any) -> Any:
        on_episode, close = greedy_hook(*a, **k)
        return ph.wrap(on_episode, lambda *a, **k: "curve_eval(hook)"), close

    def final(*a: Any, **k: Any) -> Any:
        ph.where = "final_eval"
        return ph.wrap(evaluated, lambda *a, **k: "final_eval(rest)")(*a, **k)

    for obj, attr, name_of in patches:
        setattr(obj, attr, ph.wrap(getattr(obj, attr), name_of))
    runner._greedy_hook, runner._evaluated = hook, final
    try:
        with tempfile.TemporaryDirectory() as tmp:
            c0, t0 = time.process_time(), time.perf_counter()
            run = ph.wrap(runner._train_and_evaluate, lambda *a, **k: "trial(rest)")
            result = run(trial, Path(tmp) / trial.name)
            cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    finally:
        for obj, attr, fn in saved:
            setattr(obj, attr, fn)
        runner._greedy_hook, runner._evaluated = greedy_hook, evaluated
    steps = result["summary"]["env_steps"]
    phases = {
        name: {
            "cpu_s": round(sec, 4),
            "calls": ph.calls[name],
            "us_per_call": round(sec / ph.calls[name] * 1e6, 1),
            "us_per_train_step": round(sec / steps * 1e6, 1),
        }
        for name, sec in sorted(ph.seconds.items(), key=lambda kv: -kv[1])
    }
    figures = {
        "algo": args.algo,
        "setting": args.setting,
        "episodes": args.episodes,
        "env_steps": steps,
        "cpu_s": round(cpu, 3),
        "wall_s": round(wall, 3),
        "load": round(os.getloadavg()[0], 2),
        "phases": phases,
    }
    print(json.dumps({k: v for k, v in figures.items() if k != "phases"}))
    for name, p in phases.items():
        print(
            f"  {name:22s} {p['cpu_s']:8.3f} s {p['calls']:7d} calls "
            f"{p['us_per_call']:10.1f} us/call {p['us_per_train_step']:7.1f} us/step"
        )
    if args.json:
        train.write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
