"""Scaling benchmarks: the vectorized grid world and the batched physics world vs their single envs.

    .venv/bin/python scripts/bench_scale.py [--seconds S] [--json FILE] [--sections NAME ...]

Each section is a function returning a dict of figures; main() merges the dicts of the sections
it runs into one result (printed, and written with --json). Env steps = B × vector steps; random
actions are generated before timing, so the policy costs nothing. Figures are wall-clock rates
(best of three repeats); the `_cpu_` twins divide by this process's CPU time instead, which stays
meaningful when other jobs share the cores.

Section `batched_physics`: physics steps/s (summed over the copies: every copy's
`info["physics_steps"]`) of QuadNavVectorEnv(B) on paper10 under random actions against one
QuadNavEnv under the same policy (`batched_physics_vs_single`: wall-clock ratio per B, the vector
env stepping its models on every core; `batched_physics_1thread_vs_single`: on one thread), and
against raw `mj_step` (5 substeps per call, constant hover controls) on the vector env's own
batch models in this thread, and on the largest B's models split over every CPU
(`raw_mj_step_threads_vs_one`: what a second core gives bare MuJoCo, the ceiling of the vector
env's threads). Its measurements run interleaved, `--seconds` each, once per round
(`--rounds`, default 5), and its figures are medians over the rounds, the ratios medians of each
round's ratio to that round's single env (`batched_physics_vs_single_per_round` lists them).
`--mute-timers` runs every section with MuJoCo's stage timers muted (`sim.mjc.mute_timers`).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable

import numpy as np

from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.envs.grid_vector import GridNavVectorEnv

VECTOR_SIZES = (1, 64, 4096)
PHYSICS_SIZES = (8, 32, 64)
PHYSICS_MAP = "paper10"


def _timed(run_chunk: Callable[[], int], seconds: float, repeats: int = 3) -> tuple[float, float]:
    """(best wall-clock rate, best CPU-time rate) of `run_chunk` (returns env steps) over repeats."""
    run_chunk()  # warm-up
    best_wall = best_cpu = 0.0
    for _ in range(repeats):
        steps = 0
        w0, c0 = time.perf_counter(), time.process_time()
        while True:
            steps += run_chunk()
            wall = time.perf_counter() - w0
            if wall >= seconds / repeats:
                break
        cpu = max(time.process_time() - c0, 1e-9)
        best_wall = max(best_wall, steps / wall)
        best_cpu = max(best_cpu, steps / cpu)
    return best_wall, best_cpu


def vector_steps_per_s(
    num_envs: int, seconds: float, map: str = "paper10", obs_mode: str = "paper", **kw: object
) -> tuple[float, float]:
    """Env steps/s (wall, CPU) of GridNavVectorEnv(num_envs) under random actions."""
    env = GridNavVectorEnv(num_envs, map, obs_mode, **kw)
    env.reset(seed=0)
    chunk = max(16, min(1024, (1 << 20) // num_envs))
    actions = np.random.default_rng(0).integers(0, 4, size=(chunk, num_envs)).astype(np.intp)

    def run_chunk() -> int:
        for a in actions:
            env.step(a)
        return chunk * num_envs

    return _timed(run_chunk, seconds)


def single_steps_per_s(seconds: float, map: str = "paper10", obs_mode: str = "paper") -> tuple:
    """Env steps/s (wall, CPU) of one GridNavEnv under random actions, resetting on episode end."""
    env = GridNavEnv(map, obs_mode)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 4, size=10_000).tolist()

    def run_chunk() -> int:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return len(actions)

    return _timed(run_chunk, seconds)


def bench_vector_grid(seconds: float = 1.0, sizes: tuple[int, ...] = VECTOR_SIZES) -> dict:
    """GridNavVectorEnv steps/s for each B (fixed and random start/goal) vs the single env."""
    single, single_cpu = single_steps_per_s(seconds)
    vec, vec_cpu, rnd, rnd_cpu = {}, {}, {}, {}
    for b in sizes:
        vec[str(b)], vec_cpu[str(b)] = vector_steps_per_s(b, seconds)
    big = str(max(sizes))
    rnd[big], rnd_cpu[big] = vector_steps_per_s(max(sizes), seconds, start_goal="random")
    return {
        "single_grid_steps_per_s": single,
        "vector_grid_steps_per_s": vec,
        "vector_grid_random_steps_per_s": rnd,
        "single_grid_cpu_steps_per_s": single_cpu,
        "vector_grid_cpu_steps_per_s": vec_cpu,
        "vector_grid_random_cpu_steps_per_s": rnd_cpu,
    }


def print_vector_grid(result: dict) -> None:
    """The vector-grid table: env steps/s (wall and CPU) and the speed-up over the single env."""
    single = result["single_grid_steps_per_s"]
    rows = [("GridNavEnv (single)", single, result["single_grid_cpu_steps_per_s"])]
    for b, rate in result["vector_grid_steps_per_s"].items():
        rows.append((f"GridNavVectorEnv B={b}", rate, result["vector_grid_cpu_steps_per_s"][b]))
    for b, rate in result["vector_grid_random_steps_per_s"].items():
        cpu = result["vector_grid_random_cpu_steps_per_s"][b]
        rows.append((f"GridNavVectorEnv B={b} random s/g", rate, cpu))
    print(f"{'paper10, paper obs':<36} {'env steps/s':>14} {'CPU steps/s':>14} {'vs single':>10}")
    for name, rate, cpu in rows:
        print(f"{name:<36} {rate:>14,.0f} {cpu:>14,.0f} {rate / single:>9.1f}x")
    big = max(result["vector_grid_steps_per_s"], key=int)
    goal = "met" if result["vector_grid_steps_per_s"][big] >= 10e6 else "NOT met"
    print(f"goal >= 10 M env steps/s at B={big}: {goal}")


ROUNDS = 5
"""Rounds of the batched-physics section: every measurement once a round, interleaved."""


def _slice(run_chunk: Callable[[], int], seconds: float) -> tuple[float, float]:
    """(wall-clock rate, CPU-time rate) of `run_chunk` (returns steps) over about `seconds`."""
    steps = 0
    w0, c0 = time.perf_counter(), time.process_time()
    while True:
        steps += run_chunk()
        wall = time.perf_counter() - w0
        if wall >= seconds:
            break
    return steps / wall, steps / max(time.process_time() - c0, 1e-9)


def batched_physics_chunk(
    num_envs: int, map: str = PHYSICS_MAP, threads: int | None = None
) -> tuple[Callable[[], int], int]:
    """One vector step of QuadNavVectorEnv(num_envs) under random actions (returns its physics
    steps), and the threads (lanes) the env flies them on."""
    from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

    env = QuadNavVectorEnv(num_envs, map, threads=threads)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def run_chunk() -> int:
        _, _, _, _, info = env.step(rng.integers(0, 4, size=num_envs))
        return int(info["physics_steps"].sum())

    return run_chunk, env.threads


def single_physics_chunk(map: str = PHYSICS_MAP) -> Callable[[], int]:
    """16 random actions of one QuadNavEnv, resetting at episode ends (returns physics steps)."""
    from dronenav_mj.envs.physics import QuadNavEnv

    env = QuadNavEnv(map)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 4, size=16).tolist()

    def run_chunk() -> int:
        steps = 0
        for a in actions:
            _, _, terminated, truncated, info = env.step(a)
            steps += info["physics_steps"]
            if terminated or truncated:
                env.reset()
        return steps

    return run_chunk


def raw_mj_step_chunk(num_envs: int, map: str = PHYSICS_MAP) -> Callable[[], int]:
    """20 ticks of bare mj_step on QuadNavVectorEnv(num_envs)'s models (returns drone steps)."""
    import mujoco

    from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

    env = QuadNavVectorEnv(num_envs, map)
    env.reset(seed=0)
    models = env.batch_models
    for model, data in models:  # every world's drone hovering at the start cell
        data.qpos[:] = np.tile(env.qpos[0], model.nu // 4)
        data.qvel[:] = 0.0
        data.ctrl[:] = np.tile(env.controller.hover_forces(), model.nu // 4)
    drones = sum(model.nu // 4 for model, _ in models)
    ticks, substeps = 20, env.substeps

    def run_chunk() -> int:
        for _ in range(ticks):
            for model, data in models:
                mujoco.mj_step(model, data, substeps)
        return ticks * substeps * drones

    return run_chunk


def raw_threads_chunk(num_envs: int, map: str = PHYSICS_MAP) -> tuple[Callable[[], int], int]:
    """raw_mj_step_chunk's ticks with the models split over every CPU, one thread each, mj_step
    called without the GIL (sim.mjc.MJ_STEP): what the cores give bare MuJoCo at once."""
    from concurrent.futures import ThreadPoolExecutor

    from numba import njit

    from dronenav_mj.envs.physics_vector import QuadNavVectorEnv
    from dronenav_mj.sim.mjc import MJ_STEP

    @njit(nogil=True)
    def step_models(models: np.ndarray, datas: np.ndarray, steps: int) -> None:
        for _ in range(steps):
            for c in range(models.size):
                MJ_STEP(models[c], datas[c])

    env = QuadNavVectorEnv(num_envs, map)
    env.reset(seed=0)
    pairs = env.batch_models
    for model, data in pairs:
        data.qpos[:] = np.tile(env.qpos[0], model.nu // 4)
        data.qvel[:] = 0.0
        data.ctrl[:] = np.tile(env.controller.hover_forces(), model.nu // 4)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    threads = max(1, min(cpus, len(pairs)))
    shares = [pairs[i::threads] for i in range(threads)]
    addresses = [
        (
            np.array([m._address for m, _ in share], dtype=np.int64),
            np.array([d._address for _, d in share], dtype=np.int64),
        )
        for share in shares
    ]
    drones = sum(model.nu // 4 for model, _ in pairs)
    ticks, substeps = 20, env.substeps
    pool = ThreadPoolExecutor(threads)

    def run_chunk(keep: object = (env, pairs)) -> int:  # the models live as long as their addresses
        futures = [pool.submit(step_models, m, d, ticks * substeps) for m, d in addresses]
        for future in futures:
            future.result()
        return ticks * substeps * drones

    return run_chunk, threads


def bench_batched_physics(
    seconds: float = 1.0, sizes: tuple[int, ...] = PHYSICS_SIZES, rounds: int = ROUNDS
) -> dict:
    """QuadNavVectorEnv physics steps/s per B vs one QuadNavEnv and vs raw mj_step.

    Every measurement runs once a round for `seconds`, the rounds interleaved, and each figure is
    the median over the rounds; a ratio to the single env is the median of the rounds' ratios
    (each against the single env measured in the same round), so a burst of other load on a
    shared machine moves one round, not the figure.
    """
    chunks: dict[str, Callable[[], int]] = {"single": single_physics_chunk()}
    lanes = {}
    for b in sizes:
        chunks[f"batched {b}"], lanes[str(b)] = batched_physics_chunk(b)
        chunks[f"1thread {b}"], _ = batched_physics_chunk(b, threads=1)
        chunks[f"raw {b}"] = raw_mj_step_chunk(b)
    chunks[f"raw threads {max(sizes)}"], raw_threads = raw_threads_chunk(max(sizes))
    for run_chunk in chunks.values():
        run_chunk()  # warm-up (and compilation)
    walls: dict[str, list[float]] = {name: [] for name in chunks}
    cpus: dict[str, list[float]] = {name: [] for name in chunks}
    for _ in range(rounds):
        for name, run_chunk in chunks.items():
            wall, cpu = _slice(run_chunk, seconds)
            walls[name].append(wall)
            cpus[name].append(cpu)

    def median(name: str, clock: dict[str, list[float]] = walls) -> float:
        return float(np.median(clock[name]))

    def vs_single(kind: str) -> dict[str, float]:
        ratios = {str(b): np.divide(walls[f"{kind} {b}"], walls["single"]) for b in sizes}
        return {b: float(np.median(r)) for b, r in ratios.items()}

    return {
        "batched_physics_vs_single": vs_single("batched"),
        "batched_physics_threads": len(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else 1,
        "batched_physics_lanes": lanes,
        "batched_physics_1thread_vs_single": vs_single("1thread"),
        "batched_physics_rounds": rounds,
        "batched_physics_vs_single_per_round": {
            str(b): np.divide(walls[f"batched {b}"], walls["single"]).round(3).tolist()
            for b in sizes
        },
        "physics_map": PHYSICS_MAP,
        "batched_physics_B": list(sizes),
        "single_physics_steps_per_s": median("single"),
        "batched_physics_steps_per_s": {str(b): median(f"batched {b}") for b in sizes},
        "raw_mj_step_per_s": {str(b): median(f"raw {b}") for b in sizes},
        "single_physics_cpu_steps_per_s": median("single", cpus),
        "batched_physics_cpu_steps_per_s": {str(b): median(f"batched {b}", cpus) for b in sizes},
        "raw_mj_step_cpu_per_s": {str(b): median(f"raw {b}", cpus) for b in sizes},
        "raw_mj_step_threads": raw_threads,
        "raw_mj_step_threads_per_s": {str(max(sizes)): median(f"raw threads {max(sizes)}")},
        "raw_mj_step_threads_vs_one": {
            str(max(sizes)): float(
                np.median(np.divide(walls[f"raw threads {max(sizes)}"], walls[f"raw {max(sizes)}"]))
            )
        },
        "batched_physics_1thread_steps_per_s": {str(b): median(f"1thread {b}") for b in sizes},
        "batched_physics_1thread_cpu_steps_per_s": {
            str(b): median(f"1thread {b}", cpus) for b in sizes
        },
    }


def print_batched_physics(result: dict) -> None:
    """The batched-physics table: physics steps/s (wall and CPU), vs the single env and raw."""
    single, single_cpu = (
        result["single_physics_steps_per_s"],
        result["single_physics_cpu_steps_per_s"],
    )
    print(
        f"{result['physics_map'] + ', physics steps/s':<30} {'wall':>12} {'CPU':>12} "
        f"{'CPU vs single':>14} {'CPU vs raw':>11}"
    )
    print(f"{'QuadNavEnv (single)':<30} {single:>12,.0f} {single_cpu:>12,.0f} {1.0:>13.2f}x")
    for b, rate in result["batched_physics_steps_per_s"].items():
        cpu = result["batched_physics_cpu_steps_per_s"][b]
        raw = result["raw_mj_step_cpu_per_s"][b]
        print(
            f"{f'QuadNavVectorEnv B={b}':<30} {rate:>12,.0f} {cpu:>12,.0f} "
            f"{cpu / single_cpu:>13.2f}x {cpu / raw:>10.2f}x"
        )
    for b, rate in result["batched_physics_1thread_steps_per_s"].items():
        cpu = result["batched_physics_1thread_cpu_steps_per_s"][b]
        print(
            f"{f'  the same, 1 thread, B={b}':<30} {rate:>12,.0f} {cpu:>12,.0f} "
            f"{cpu / single_cpu:>13.2f}x"
        )
    threads = result["batched_physics_threads"]
    walls = ", ".join(f"B={b}: {r:.2f}x" for b, r in result["batched_physics_vs_single"].items())
    lanes = ", ".join(f"B={b}: {n}" for b, n in result["batched_physics_lanes"].items())
    print(f"batched physics vs single env, wall clock, {threads} CPUs ({lanes} threads): {walls}")
    for b, rate in result["raw_mj_step_per_s"].items():
        cpu = result["raw_mj_step_cpu_per_s"][b]
        print(
            f"{f'raw mj_step, B={b} models':<30} {rate:>12,.0f} {cpu:>12,.0f} {cpu / single_cpu:>13.2f}x"
        )
    n = result["raw_mj_step_threads"]
    for b, rate in result["raw_mj_step_threads_per_s"].items():
        ratio = result["raw_mj_step_threads_vs_one"][b]
        print(f"{f'  the same on {n} threads':<30} {rate:>12,.0f} (wall: {ratio:.2f}x one thread)")


SWEEP_TOML = """\
algos = ["qlearning"]
maps = ["paper10"]
obs = ["paper", "relative"]
seeds = [0, 1, 2, 3]
episodes = 1500
heldout = 10
"""


def bench_sweep(seconds: float = 1.0) -> dict:
    """Wall time of one 8-trial sweep with 1 and with 2 local workers (parallel efficiency)."""
    import tempfile
    from pathlib import Path

    from dronenav_mj.experiments.sweep import run_sweep

    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "sweep.toml"
        spec.write_text(SWEEP_TOML)
        for workers in (1, 2):
            t0 = time.perf_counter()
            run_sweep(spec, Path(tmp) / f"w{workers}", "local", workers, progress=False)
            walls[workers] = time.perf_counter() - t0
    return {
        "sweep_trials": 8,
        "sweep_wall_s": {str(k): v for k, v in walls.items()},
        "sweep_parallel_efficiency": walls[1] / (2 * walls[2]),
    }


def print_sweep(result: dict) -> None:
    """Table of the sweep section."""
    w = result["sweep_wall_s"]
    print(
        f"sweep of {result['sweep_trials']} trials: 1 worker {w['1']:.1f} s, 2 workers {w['2']:.1f} s"
    )
    print(f"parallel efficiency (t1 / (2·t2))      {result['sweep_parallel_efficiency']:.2f}")


SECTIONS: dict[str, tuple[Callable[[float, int], dict], Callable[[dict], None]]] = {
    "vector_grid": (lambda seconds, rounds: bench_vector_grid(seconds), print_vector_grid),
    "batched_physics": (
        lambda seconds, rounds: bench_batched_physics(seconds, rounds=rounds),
        print_batched_physics,
    ),
    "sweep": (lambda seconds, rounds: bench_sweep(seconds), print_sweep),
}
"""Section name -> (run(seconds, rounds) returning figures, print of those figures)."""


def main() -> None:
    """Run the chosen sections, print their tables, write the merged figures as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    parser.add_argument("--json", default=None, help="write the merged figures to this file")
    parser.add_argument("--sections", nargs="+", choices=sorted(SECTIONS), default=list(SECTIONS))
    parser.add_argument(
        "--rounds", type=int, default=ROUNDS, help="interleaved rounds of batched_physics"
    )
    parser.add_argument(
        "--mute-timers", action="store_true", help="MuJoCo's stage timers off (sim.mjc.mute_timers)"
    )
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    if args.mute_timers:
        from dronenav_mj.sim.mjc import mute_timers

        mute_timers()
    result: dict = {
        "load_average_1m": os.getloadavg()[0],
        "cpu_count": os.cpu_count(),
        "mute_timers": args.mute_timers,
    }
    for name in args.sections:
        run, show = SECTIONS[name]
        figures = run(args.seconds, args.rounds)
        show(figures)
        result.update(figures)
    print(
        f"load average (1 min) at start: {result['load_average_1m']:.2f} on {os.cpu_count()} CPUs"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")


if __name__ == "__main__":
    main()
