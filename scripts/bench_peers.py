#!/usr/bin/env python
"""Side by side with peer simulators: real-time factor of this env, PyFlyt's QuadX, crazyflow.

    .venv/bin/python scripts/bench_peers.py [--seconds 5] [--json FILE] [--pyflyt-python PATH]
        [--crazyflow-python PATH]

Each simulator flies a drone to waypoints with its own controller, in one run on this machine:

- this env: `QuadNavEnv` flies paper10's A* path (grid actions: fly to the next cell centre and
  settle), the default `quadrotor` and the `cf2` airframe, at its own rates (500 Hz physics,
  100 Hz control) and at the peer's (240 / 120 Hz);
- PyFlyt (PyPI `PyFlyt`, PyBullet): `Aviary` with one `quadx` (its cf2x Crazyflie model) in
  position mode 7, flying to a new waypoint 1 m away every 2 s, at its defaults (240 / 120 Hz)
  and at this env's rates (500 / 100 Hz);
- crazyflow (PyPI `crazyflow`, JAX + MuJoCo, on the CPU): one world, one cf21B drone in state
  control (position setpoints, its firmware-style controller), the same waypoints, at its
  defaults (500 Hz physics, 100 Hz state control, as this env's) and at PyFlyt's rates.

Real-time factor = simulated seconds / wall seconds of the flying loop (set-up and a warm-up
excluded: PyFlyt compiles numba kernels on first use). PyFlyt
pins numpy < 2, so it cannot share this project's environment: it runs in the Python given by
`--pyflyt-python` (a virtual environment with `pip install PyFlyt`), or in this one if PyFlyt
imports here; crazyflow likewise (`--crazyflow-python`); a peer that does not import is skipped.
Ratios are this env over the peer at the same rates, measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.evaluate import astar_policy

PYFLYT_LOOP = r"""
import json, sys, time
import numpy as np
from PyFlyt.core import Aviary
physics_hz, control_hz, seconds = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
env = Aviary(
    start_pos=np.array([[0.0, 0.0, 1.0]]), start_orn=np.zeros((1, 3)), drone_type="quadx",
    drone_options={"control_hz": control_hz}, physics_hz=physics_hz, render=False,
)
env.set_mode(7)
for _ in range(2 * control_hz):  # warm-up: PyFlyt compiles its numba kernels on first use
    env.step()
env.reset()
env.set_mode(7)
waypoints = [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
per_waypoint = 2 * control_hz
steps = 0
t0 = time.perf_counter()
while True:
    x, y = waypoints[(steps // per_waypoint) % 4]
    if steps % per_waypoint == 0:
        env.set_setpoint(0, np.array([x, y, 0.0, 1.0]))
    env.step()
    steps += 1
    wall = time.perf_counter() - t0
    if wall >= seconds:
        break
err = float(np.linalg.norm(env.state(0)[3][:2] - np.array([x, y])))
print(json.dumps({"sim_s": steps / control_hz, "wall_s": wall, "last_error_m": err}))
"""


CRAZYFLOW_LOOP = r"""
import json, sys, time
import numpy as np
from crazyflow.sim import Sim
physics_hz, control_hz, seconds = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
sim = Sim(n_worlds=1, n_drones=1, control="state", freq=physics_hz, state_freq=control_hz, attitude_freq=physics_hz, device="cpu")
sim.reset()
ratio = physics_hz // control_hz
cmd = np.zeros((1, 1, 16), dtype=np.float32)
cmd[..., 12] = 1.0  # qw
cmd[..., 2] = 1.0
for _ in range(2 * control_hz):  # warm-up: JAX compiles the step on first use
    sim.state_control(cmd)
    sim.step(ratio)
sim.reset()
waypoints = [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
per = 2 * control_hz
steps = 0
t0 = time.perf_counter()
while True:
    x, y = waypoints[(steps // per) % 4]
    cmd[..., 0], cmd[..., 1] = x, y
    sim.state_control(cmd)
    sim.step(ratio)
    steps += 1
    if steps % 10 == 0:
        sim.data.states.pos.block_until_ready()
        wall = time.perf_counter() - t0
        if wall >= seconds:
            break
pos = np.asarray(sim.data.states.pos)[0, 0]
print(json.dumps({"sim_s": steps / control_hz, "wall_s": wall, "last_error_m": float(np.hypot(pos[0] - x, pos[1] - y))}))
"""


def our_rate(airframe: str, physics_hz: int, control_hz: int, seconds: float) -> dict:
    """Real-time factor of QuadNavEnv flying paper10's A* path again and again."""
    env = QuadNavEnv("paper10", airframe=airframe, physics_hz=physics_hz, control_hz=control_hz)
    policy = astar_policy(env)
    obs, info = env.reset(seed=0)
    sim = 0.0
    t0 = time.perf_counter()
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        sim += info["action_time"]
        if terminated or truncated:
            obs, info = env.reset()
        wall = time.perf_counter() - t0
        if wall >= seconds:
            break
    env.close()
    return {"sim_s": sim, "wall_s": wall, "realtime_factor": sim / wall}


def peer_rate(
    loop: str, python: str, physics_hz: int, control_hz: int, seconds: float
) -> dict | None:
    """Real-time factor of a peer's flying loop run by `python` (None: the peer does not import)."""
    proc = subprocess.run(
        [python, "-c", loop, str(physics_hz), str(control_hz), str(seconds)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        return None
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["realtime_factor"] = row["sim_s"] / row["wall_s"]
    return row


def main(argv: list[str] | None = None) -> dict:
    """Run the comparison, print a table, optionally write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="wall time per measurement")
    parser.add_argument("--pyflyt-python", default=sys.executable, help="a Python with PyFlyt")
    parser.add_argument(
        "--crazyflow-python", default=sys.executable, help="a Python with crazyflow (JAX, CPU)"
    )
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args(argv)
    if args.seconds <= 0:
        parser.error("--seconds must be > 0")
    rates = ((500, 100), (240, 120))  # this env's and crazyflow's defaults; PyFlyt's defaults
    peers = {
        "pyflyt quadx": (PYFLYT_LOOP, args.pyflyt_python),
        "crazyflow cf21B": (CRAZYFLOW_LOOP, args.crazyflow_python),
    }
    result: dict = {"load_average_1m": os.getloadavg()[0], "cpu_count": os.cpu_count()}
    rows: dict[str, dict | None] = {}
    for ph, ch in rates:
        for airframe in ("quadrotor", "cf2"):
            rows[f"dronenav {airframe} {ph}/{ch} Hz"] = our_rate(airframe, ph, ch, args.seconds)
        for name, (loop, python) in peers.items():
            rows[f"{name} {ph}/{ch} Hz"] = peer_rate(loop, python, ph, ch, args.seconds)
    result["rows"] = rows
    ratios = {}
    for ph, ch in rates:
        for name in peers:
            peer = rows[f"{name} {ph}/{ch} Hz"]
            if peer is None:
                continue
            for airframe in ("quadrotor", "cf2"):
                ours = rows[f"dronenav {airframe} {ph}/{ch} Hz"]
                ratios[f"{airframe} vs {name} at {ph}/{ch} Hz"] = (
                    ours["realtime_factor"] / peer["realtime_factor"]  # type: ignore[index]
                )
    result["ratios"] = ratios
    print(f"{'simulator, physics/control rate':<44} {'sim s':>8} {'wall s':>8} {'x real time':>12}")
    for name, row in rows.items():
        if row is None:
            print(f"{name:<44}   (not importable: see --pyflyt-python, --crazyflow-python)")
        else:
            print(
                f"{name:<44} {row['sim_s']:>8.1f} {row['wall_s']:>8.2f} "
                f"{row['realtime_factor']:>12.1f}"
            )
    for name, ratio in ratios.items():
        print(f"{name:<44} {ratio:>8.1f}x")
    print(f"(load average {result['load_average_1m']:.1f} on {os.cpu_count()} CPUs)")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
