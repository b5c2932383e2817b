"""What the kernel pin costs: DQN training and greedy acting, pinned against native kernels.

The pin is set when `dronenav_mj` is imported, so each measurement runs in a fresh process;
pinned and native processes alternate, `--rounds` times each, so that a change in the
machine's load falls on both sides alike. The figure is the median over rounds.

.venv/bin/python scripts/bench_pin.py [--rounds 5] [--steps 3000] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def child(steps: int) -> dict[str, float]:
    """One process's figures: DQN training env steps/s (train_freq 1) and µs per greedy act."""
    import torch

    from dronenav_mj.agents.base import EnvSpec
    from dronenav_mj.agents.registry import make_agent
    from dronenav_mj.envs.grid import GridNavEnv
    from dronenav_mj.numerics import environment

    torch.set_num_threads(1)
    env = GridNavEnv("paper10", obs_mode="relative")
    agent = make_agent("dqn", EnvSpec.of_env(env), {"learning_starts": 200}, seed=0)
    obs, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        action = agent.act(obs, explore=True)
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, float(reward), nxt, terminated, truncated)
        obs = nxt
        if terminated or truncated:
            agent.end_episode()
            obs, _ = env.reset()
    train = steps / (time.perf_counter() - t0)
    obs, _ = env.reset(seed=0)
    acts = 5000
    t0 = time.perf_counter()
    for _ in range(acts):
        agent.act(obs, explore=False)
    act_us = (time.perf_counter() - t0) / acts * 1e6
    return {"train_steps_per_s": train, "act_us": act_us, "pinned": environment()["pinned"]}


def measure(native: bool, steps: int) -> dict[str, float]:
    """Run `child` in a fresh process, pinned or with native kernels."""
    env = dict(os.environ)
    env.pop("DRONENAV_MJ_NATIVE_KERNELS", None)
    if native:
        env["DRONENAV_MJ_NATIVE_KERNELS"] = "1"
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(steps)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    """Alternate pinned and native processes, print the table, write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="processes per side")
    parser.add_argument("--steps", type=int, default=3000, help="DQN training steps per process")
    parser.add_argument("--json", default=None, help="write the figures to this file")
    parser.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(child(args.child)))
        return
    load = os.getloadavg()[0]
    runs: dict[str, list[dict[str, float]]] = {"pinned": [], "native": []}
    for _ in range(args.rounds):
        runs["pinned"].append(measure(False, args.steps))
        runs["native"].append(measure(True, args.steps))
    if not all(r["pinned"] for r in runs["pinned"]) or any(r["pinned"] for r in runs["native"]):
        sys.exit("bench_pin: the pin did not take effect as asked (see numerics.environment)")
    med = {
        side: {
            key: statistics.median(r[key] for r in rows) for key in ("train_steps_per_s", "act_us")
        }
        for side, rows in runs.items()
    }
    result = {
        **med,
        "train_pinned_vs_native": med["pinned"]["train_steps_per_s"]
        / med["native"]["train_steps_per_s"],
        "act_pinned_vs_native": med["pinned"]["act_us"] / med["native"]["act_us"],
        "rounds": args.rounds,
        "steps": args.steps,
        "load_1min": [load, os.getloadavg()[0]],
    }
    print(f"{'median of ' + str(args.rounds) + ' processes':<34} {'pinned':>10} {'native':>10}")
    for key, label in (("train_steps_per_s", "DQN training steps/s"), ("act_us", "greedy act µs")):
        print(f"{label:<34} {med['pinned'][key]:>10,.1f} {med['native'][key]:>10,.1f}")
    print(f"training speed, pinned / native     {result['train_pinned_vs_native']:.3f}")
    print(f"greedy act time, pinned / native    {result['act_pinned_vs_native']:.3f}")
    print(f"load average (1 min) at start, end: {load:.1f}, {os.getloadavg()[0]:.1f} on 2 CPUs")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
