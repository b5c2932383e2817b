"""DQN training throughput: one run's `fit` against K runs in lockstep, measured in one process.

    python scripts/bench_train.py --json bench_train.json

Every run is DQN on paper10 with the `relative` observation, the default (64, 64) network,
batch 64 and train_freq 1, with learning from step `--learning-starts` on (so nearly every
step is an update). The baseline is today's single-run `fit`, measured in the same
invocation; the lockstep figures are aggregate env steps/s over K runs (seeds 0..K-1) and
their ratio to it. The phase table says where a lockstep step's time goes (with T > 1
torch threads BatchedDQN updates its lanes in T shards at once, and an update's parts are
summed over the shards' threads). The DQN update overhead study times one update alone, at
one thread and at --threads, with its phases at one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import defaultdict
from typing import Any

import torch

from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.registry import make_agent
from dronenav_mj.lockstep import LaneEnvs, fit_lockstep, make_learner
from dronenav_mj.train import RunConfig, env_from_config, fit


def _cfg(seed: int, episodes: int, learning_starts: int, clip: bool = True) -> RunConfig:
    agent = {"learning_starts": str(learning_starts)}
    if not clip:
        agent["max_grad_norm"] = "0"
    return RunConfig(
        algo="dqn", map="paper10", episodes=episodes, seed=seed, obs_mode="relative", agent=agent
    )


def single(episodes: int, learning_starts: int) -> tuple[int, float]:
    """Env steps and wall seconds of one `fit` run (seed 0)."""
    cfg = _cfg(0, episodes, learning_starts)
    env = env_from_config(cfg)
    agent = make_agent("dqn", EnvSpec.of_env(env), cfg.agent, seed=0)
    t0 = time.perf_counter()
    rows = fit(agent, env, episodes, 0)
    return rows[-1]["env_steps"], time.perf_counter() - t0


class _Timer:
    """Wraps methods to add up their wall time by name."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)

    def wrap(self, obj: Any, name: str, label: str) -> Any:
        """Time obj.name from now on; returns the original attribute."""
        fn = getattr(obj, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[label] += time.perf_counter() - t0

        setattr(obj, name, timed)
        return fn


def lockstep(
    k: int, episodes: int, learning_starts: int, clip: bool = True, phases: bool = False
) -> tuple[int, float, dict[str, float], int]:
    """Total env steps, wall seconds, seconds per phase and updates of K runs in lockstep."""
    cfgs = [_cfg(s, episodes, learning_starts, clip) for s in range(k)]
    learner = make_learner(cfgs)
    timer = _Timer()
    originals = {}
    if phases:
        timer.wrap(learner, "act", "act (greedy + ε draws)")
        timer.wrap(learner, "_store", "replay store")
        timer.wrap(learner, "_learn", "update (all of it)")
        timer.wrap(learner, "_sample", "  of it: replay sample")
        timer.wrap(learner, "_forward", "  of it: forward passes")
        timer.wrap(learner, "_backward", "  of it: backward pass")
        timer.wrap(learner, "_clip", "  of it: per-run clipping")
        timer.wrap(learner, "_adam", "  of it: fused Adam")
        originals["env"] = timer.wrap(LaneEnvs, "step", "env step")
    t0 = time.perf_counter()
    try:
        rows, _ = fit_lockstep(cfgs, learner)
    finally:
        if phases:
            LaneEnvs.step = originals["env"]
    wall = time.perf_counter() - t0
    return sum(r[-1]["env_steps"] for r in rows), wall, dict(timer.total), learner.updates


UPDATE_PHASES = {
    "_sample": "sample",
    "_forward": "forward",
    "_backward": "backward",
    "_clip": "clip",
    "_adam": "adam",
}
"""BatchedDQN methods an update is made of, timed one by one in the overhead study."""


def update_only(ks: list[int], reps: int = 5, calls: int = 50) -> dict[str, dict[str, float]]:
    """Median µs of one DQN update (single DQNAgent vs BatchedDQN at each K), interleaved,
    and for BatchedDQN at one torch thread the µs of each of its phases (the rest: TD target,
    loss, bookkeeping; with more threads the lanes' shards run their phases at once)."""
    phases = torch.get_num_threads() == 1
    import numpy as np

    from dronenav_mj.agents.batched_dqn import BatchedDQN
    from dronenav_mj.agents.dqn import DQNAgent, DQNConfig

    spec = EnvSpec.of_env(env_from_config(_cfg(0, 1, 0)))
    cfg = DQNConfig(learning_starts=10**9)  # fill the replay without learning
    rng = np.random.default_rng(0)

    def fill(observe: Any, k: int) -> None:
        for _ in range(1000):
            o = rng.random((k, spec.obs_dim), dtype=np.float32)
            n = rng.random((k, spec.obs_dim), dtype=np.float32)
            observe(o, rng.integers(0, 4, k), rng.standard_normal(k), n, rng.random(k) < 0.1)

    one = DQNAgent(spec, cfg, seed=0)
    fill(
        lambda o, a, r, n, d: one.observe(o[0], int(a[0]), float(r[0]), n[0], bool(d[0]), False), 1
    )
    learners: dict[str, Any] = {"single": one}
    timers = {}
    for k in ks:
        learners[str(k)] = learner = BatchedDQN([spec] * k, cfg, list(range(k)))
        fill(lambda o, a, r, n, d, b=learner: b.observe(o, a, r, n, d, d & False), k)
        if phases:
            timers[str(k)] = timer = _Timer()
            for method, label in UPDATE_PHASES.items():
                timer.wrap(learner, method, label)
    times: dict[str, list[float]] = defaultdict(list)
    for _ in range(reps):
        for name, learner in learners.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                learner._learn()
            times[name].append((time.perf_counter() - t0) / calls * 1e6)
    out = {}
    for name, v in times.items():
        row = {"update": float(np.median(v))}
        if name in timers:
            n_calls = reps * calls
            for label in UPDATE_PHASES.values():
                row[label] = timers[name].total[label] / n_calls * 1e6
            row["rest"] = float(np.mean(v)) - sum(row[lb] for lb in UPDATE_PHASES.values())
        out[name] = row
    return out


def print_update_study(study: dict[str, dict[str, dict[str, float]]]) -> None:
    """The DQN update overhead study: µs of one update and of its phases, per thread count."""
    labels = ["sample", "forward", "backward", "clip", "adam", "rest"]
    print("\nDQN update overhead study: µs per update (median) and per phase (mean)")
    print(f"{'threads':>7} {'learner':>8} {'update':>8} " + " ".join(f"{lb:>8}" for lb in labels))
    for threads, rows in study.items():
        single_us = rows["single"]["update"]
        for name, row in rows.items():
            k = 1 if name == "single" else int(name)
            cells = " ".join(f"{row[lb]:>8.0f}" if lb in row else f"{'':>8}" for lb in labels)
            gain = k * single_us / row["update"]
            print(f"{threads:>7} {name:>8} {row['update']:>8.0f} {cells}  ({gain:.2f}x single)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40, help="episodes per run")
    parser.add_argument("--ks", default="1,10,30", help="group sizes to measure")
    parser.add_argument("--learning-starts", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (2: both cores)")
    parser.add_argument("--json", default=None, help="write the figures here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    ks = [int(k) for k in args.ks.split(",")]

    single(2, 0)  # warm-up: torch's lazy imports and MKL's setup, once per process, untimed
    steps, wall = single(args.episodes, args.learning_starts)
    base = steps / wall
    print(f"load {os.getloadavg()[0]:.1f}, torch threads {args.threads}")
    print(f"{'runs':>12} {'env steps':>10} {'wall s':>8} {'steps/s':>9} {'vs single':>9}")
    print(f"{'single fit':>12} {steps:>10} {wall:>8.2f} {base:>9.0f} {1.0:>9.2f}")
    result: dict[str, Any] = {
        "single_steps_per_s": base,
        "single_env_steps": steps,
        "lockstep_steps_per_s": {},
        "lockstep_env_steps": {},
        "episodes_per_run": args.episodes,
        "learning_starts": args.learning_starts,
        "threads": args.threads,
        "load_1min": os.getloadavg()[0],
    }
    phase_rows = {}
    for k in ks:
        steps_k, wall_k, phases, updates = lockstep(
            k, args.episodes, args.learning_starts, phases=True
        )
        rate = steps_k / wall_k
        result["lockstep_steps_per_s"][str(k)] = rate
        result["lockstep_env_steps"][str(k)] = steps_k
        phase_rows[k] = (wall_k, updates, phases)
        print(
            f"{f'lockstep K={k}':>12} {steps_k:>10} {wall_k:>8.2f} {rate:>9.0f} {rate / base:>9.2f}"
        )
    for k in (10, 30):
        if str(k) in result["lockstep_steps_per_s"]:
            result[f"speedup_k{k}"] = result["lockstep_steps_per_s"][str(k)] / base
    print("\nwhere a lockstep run's time goes (seconds; µs per update in brackets)")
    result["phases_s"] = {}
    for k, (wall_k, updates, phases) in phase_rows.items():
        print(f"K={k}: wall {wall_k:.2f} s, {updates} updates")
        if "update (all of it)" in phases:  # no update in a very short run
            parts = sum(s for label, s in phases.items() if label.startswith("  of it"))
            phases["  of it: the rest (TD, loss)"] = phases["update (all of it)"] - parts
        for label, seconds in phases.items():
            per = f" [{seconds / updates * 1e6:.0f} µs/update]" if updates else ""
            print(f"  {label:<28} {seconds:>7.2f}{per}")
        result["phases_s"][str(k)] = {**phases, "wall": wall_k, "updates": updates}
    big = max(ks)
    steps_nc, wall_nc, _, _ = lockstep(big, args.episodes, args.learning_starts, clip=False)
    result["no_clip_steps_per_s"] = {str(big): steps_nc / wall_nc}
    print(
        f"\nK={big} without gradient clipping: {steps_nc / wall_nc:.0f} steps/s "
        f"({steps_nc / wall_nc / result['lockstep_steps_per_s'][str(big)]:.2f}x with clipping)"
    )
    study = {}
    for threads in sorted({1, args.threads}):
        torch.set_num_threads(threads)
        study[str(threads)] = update_only(ks)
    torch.set_num_threads(args.threads)
    result["update_us"] = {name: row["update"] for name, row in study[str(args.threads)].items()}
    result["update_study_us"] = study
    print_update_study(study)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
        print(f"-> {args.json}")


if __name__ == "__main__":
    main()
