#!/usr/bin/env python
"""Soak the physics world: many random grid actions in gusty wind, watching memory and stability.

One QuadNavEnv flies `--actions` uniformly random grid actions (default 100,000), resetting at
every episode end. Memory is read from /proc/self/status: VmRSS after the first reset (start),
after the first 10% of the actions (warm: caches and allocators have settled), at the end, and
VmHWM (peak). `growth_after_warmup_mib` = end − warm is the figure to watch for a leak. Rates are
per wall-clock second and per CPU second of this process (the latter is robust to a shared
machine). Not part of CI: `scripts/soak.py --actions 5000` takes about a minute.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.envs.physics import QuadNavEnv


def proc_status_kib(field: str) -> int:
    """A `kB` field (VmRSS, VmHWM, ...) of /proc/self/status, in KiB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def mib(kib: int) -> float:
    """KiB to MiB, rounded for the report."""
    return round(kib / 1024.0, 1)


def soak(
    actions: int, map_spec: str, wind: float, gust: float, seed: int, progress: bool
) -> dict[str, Any]:
    """Fly `actions` random grid actions and return the figures of the report."""
    env = QuadNavEnv(map_spec, wind=wind, gust=gust)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    rss_start = proc_status_kib("VmRSS")
    warm_at = max(1, actions // 10)
    rss_warm = rss_start
    episodes = unstable = successes = collisions = timeouts = 0
    physics_steps = 0
    sim_time = 0.0
    non_finite = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for i in range(1, actions + 1):
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
        physics_steps += info["physics_steps"]
        sim_time += info["action_time"]
        if not (np.all(np.isfinite(obs)) and math.isfinite(reward)):
            non_finite += 1
        if terminated or truncated:
            episodes += 1
            unstable += bool(info["unstable"])
            successes += bool(info["is_success"])
            collisions += bool(info["collision"])
            timeouts += bool(info["TimeLimit.truncated"])
            env.reset()
        if i == warm_at:
            rss_warm = proc_status_kib("VmRSS")
        if progress and i % max(1, actions // 20) == 0:
            print(f"  {i}/{actions} actions, RSS {mib(proc_status_kib('VmRSS'))} MiB", flush=True)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    rss_end = proc_status_kib("VmRSS")
    env.close()
    return {
        "map": map_spec,
        "wind_n": wind,
        "gust_n": gust,
        "seed": seed,
        "actions": actions,
        "episodes": episodes,
        "unstable_episodes": unstable,
        "successes": successes,
        "collisions": collisions,
        "timeouts": timeouts,
        "non_finite_steps": non_finite,
        "physics_steps": physics_steps,
        "sim_time_s": round(sim_time, 1),
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "actions_per_s": round(actions / wall, 1),
        "physics_steps_per_s": round(physics_steps / wall),
        "actions_per_cpu_s": round(actions / cpu, 1),
        "physics_steps_per_cpu_s": round(physics_steps / cpu),
        "rss_start_mib": mib(rss_start),
        "rss_warm_mib": mib(rss_warm),
        "rss_end_mib": mib(rss_end),
        "rss_peak_mib": mib(proc_status_kib("VmHWM")),
        "growth_mib": mib(rss_end - rss_start),
        "growth_after_warmup_mib": mib(rss_end - rss_warm),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Parse the flags, run the soak, print the table and optionally write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--actions", type=int, default=100_000, help="grid actions to fly")
    parser.add_argument("--map", default="paper10", help="map spec (default paper10)")
    parser.add_argument("--wind", type=float, default=0.5, help="steady wind force (N)")
    parser.add_argument("--gust", type=float, default=0.3, help="gust std (N)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--progress", action="store_true", help="print RSS every 5%%")
    args = parser.parse_args(argv)
    if args.actions < 1:
        parser.error("--actions must be >= 1")
    result = soak(args.actions, args.map, args.wind, args.gust, args.seed, args.progress)
    width = max(len(k) for k in result)
    for key, value in result.items():
        print(f"{key:<{width}}  {value}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
