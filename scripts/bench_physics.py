#!/usr/bin/env python
"""Benchmark the physics world: raw mj_step speed against the env with its controller in the loop.

Raw physics is `mj_step` in large batches (no Python between steps) on the compiled paper10
scene, the drone hovering on constant controls. The env flies the A* path of paper10 again and
again (resets included). Both are measured in alternating slices, by default on this process's
CPU time (`--clock cpu`) so that other load on a shared machine does not skew the figures;
`--clock wall` measures wall time. `env_vs_raw_cost` = raw steps/s ÷ env steps/s (goal: ≤ 1.2).
`--mute-timers` runs both with MuJoCo's stage timers muted (`sim.mjc.mute_timers`).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import mujoco

from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.maps import astar_path, path_actions
from dronenav_mj.sim.mjc import mute_timers

RAW_BATCH = 2000
CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}


def raw_slice(
    model: mujoco.MjModel, data: mujoco.MjData, seconds: float, clock: Callable[[], float]
) -> tuple[int, float]:
    """Physics steps and elapsed time of batched mj_step for about `seconds`."""
    steps, t0 = 0, clock()
    while True:
        mujoco.mj_step(model, data, RAW_BATCH)
        steps += RAW_BATCH
        elapsed = clock() - t0
        if elapsed >= seconds:
            return steps, elapsed


class EnvRunner:
    """Flies the A* action sequence of the env's map, resetting at the end of each episode."""

    def __init__(self, env: QuadNavEnv, clock: Callable[[], float]) -> None:
        self.env = env
        self.clock = clock
        self.actions = path_actions(astar_path(env.grid))
        self.i = 0
        env.reset(seed=0)

    def run(self, seconds: float) -> tuple[int, int, float, float]:
        """(physics steps, grid actions, simulated seconds, elapsed seconds) for about `seconds`."""
        steps = actions = 0
        sim = 0.0
        t0 = self.clock()
        while True:
            _, _, terminated, truncated, info = self.env.step(self.actions[self.i])
            steps += info["physics_steps"]
            sim += info["action_time"]
            actions += 1
            self.i += 1
            if terminated or truncated or self.i == len(self.actions):
                self.env.reset()
                self.i = 0
            elapsed = self.clock() - t0
            if elapsed >= seconds:
                return steps, actions, sim, elapsed


def main(argv: list[str] | None = None) -> dict[str, float | str]:
    """Run the benchmark, print a table and optionally write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="paper10", help="map spec (default paper10)")
    parser.add_argument("--seconds", type=float, default=10.0, help="total wall time to spend")
    parser.add_argument("--slices", type=int, default=10, help="alternations of raw and env")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="cpu", help="time base")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument(
        "--mute-timers", action="store_true", help="MuJoCo's stage timers off (sim.mjc.mute_timers)"
    )
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.slices < 1:
        parser.error("--seconds must be > 0 and --slices >= 1")
    if args.mute_timers:
        mute_timers()

    clock = CLOCKS[args.clock]
    env = QuadNavEnv(args.map)
    runner = EnvRunner(env, clock)
    model = env.model
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    data.qpos[:7] = env.data.qpos[:7]
    data.ctrl[:] = env.scene.hover_ctrl
    mujoco.mj_forward(model, data)

    per = args.seconds / (2 * args.slices)
    raw_steps = raw_wall = 0.0
    env_steps = env_actions = 0
    env_sim = env_wall = 0.0
    runner.run(min(per, 0.2))  # warm-up
    raw_slice(model, data, min(per, 0.2), clock)
    for _ in range(args.slices):
        s, w = raw_slice(model, data, per, clock)
        raw_steps += s
        raw_wall += w
        s, a, sim, w = runner.run(per)
        env_steps += s
        env_actions += a
        env_sim += sim
        env_wall += w
    env.close()

    raw_rate = raw_steps / raw_wall
    env_rate = env_steps / env_wall
    result: dict[str, float | str] = {
        "clock": args.clock,
        "raw_steps_per_s": raw_rate,
        "env_steps_per_s": env_rate,
        "env_vs_raw_cost": raw_rate / env_rate,
        "realtime_factor": env_sim / env_wall,
        "grid_actions_per_s": env_actions / env_wall,
    }
    print(
        f"physics benchmark on {args.map}: {args.seconds:g} s of {args.clock} time, {args.slices} slices"
    )
    print(f"  {'raw mj_step steps/s':28s} {raw_rate:12,.0f}")
    print(f"  {'env physics steps/s':28s} {env_rate:12,.0f}")
    print(f"  {'env cost / raw cost':28s} {result['env_vs_raw_cost']:12.3f}   (goal <= 1.2)")
    print(f"  {'simulated s per ' + args.clock + ' s':28s} {result['realtime_factor']:12.1f}")
    print(f"  {'grid actions/s':28s} {result['grid_actions_per_s']:12.1f}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
