#!/usr/bin/env python
"""Rendering benchmark: offscreen frames per second, and what a video costs over the flight.

    .venv/bin/python scripts/bench_render.py [--frames 60] [--json FILE] [--flight-png docs/flight.png]

1. Frames per second of `MujocoFrames` at 640×480 on paper10 for the overview and chase cameras,
   with shadows and reflections off (the default) and on, and with 4× multisampling (the
   default has none).
2. The cost of a video: wall time of `make_video` recording the A* flight of paper10 (MP4,
   overview, 640×480, 30 fps) against the wall time of flying it without rendering, and the CPU
   time the recording took (this process's threads, and ffmpeg's).
3. A still frame of that flight, mid-flight, from the overview camera with the trail flown so
   far (for the README).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import dronenav_mj  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)
from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.evaluate import astar_policy, rollout
from dronenav_mj.render import MujocoFrames
from dronenav_mj.video import make_video

ROOT = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 640, 480
MAP = "paper10"


def frame_rate(env: QuadNavEnv, camera: str, frames: int, **options: Any) -> float:
    """Frames per second rendering the drone mid-air (after one warm-up frame)."""
    renderer = MujocoFrames(env.model, env.data, WIDTH, HEIGHT, camera, **options)
    try:
        renderer.render()
        t0 = time.perf_counter()
        for _ in range(frames):
            renderer.render()
        return frames / (time.perf_counter() - t0)
    finally:
        renderer.close()


def flight_wall_time(repeats: int = 3) -> tuple[float, dict[str, Any]]:
    """Best wall time of flying paper10's A* path without rendering, and that rollout."""
    env = QuadNavEnv(MAP)
    best, result = float("inf"), {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = rollout(env, astar_policy(env), seed=0)
        best = min(best, time.perf_counter() - t0)
    env.close()
    return best, result


def video_wall_time(fps: int) -> tuple[float, dict[str, Any]]:
    """Wall time of recording the same flight to an MP4 (written to a temp folder); the result
    has the CPU seconds it took this process (`cpu_s`, every thread) and ffmpeg (`ffmpeg_cpu_s`)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    ffmpeg0 = children.ru_utime + children.ru_stime
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        result = make_video(
            Path(tmp) / "flight.mp4",
            policy="astar",
            world="physics",
            map_spec=MAP,
            size=(WIDTH, HEIGHT),
            fps=fps,
        )
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    result["cpu_s"], result["ffmpeg_cpu_s"] = cpu, children.ru_utime + children.ru_stime - ffmpeg0
    return wall, result


def save_still(path: Path, fraction: float = 0.5) -> float:
    """Save the overview frame at `fraction` of the A* flight's sim time; returns that time."""
    import imageio.v2 as iio

    env = QuadNavEnv(MAP)
    total = rollout(env, astar_policy(env), seed=0)["flight_time"]
    renderer = MujocoFrames(env.model, env.data, WIDTH, HEIGHT, "overview")
    shot: dict[str, Any] = {}
    trail: list[tuple[float, ...]] = []

    def hook(_env: Any) -> None:
        trail.append(tuple(env.data.xpos[env.scene.drone_body]))
        if "frame" not in shot and env.data.time >= fraction * total:
            shot["frame"] = renderer.render(trail=trail[::2])
            shot["t"] = float(env.data.time)

    env.on_tick = hook
    rollout(env, astar_policy(env), seed=0)
    env.on_tick = None
    renderer.close()
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.png")
    try:
        iio.imwrite(tmp, shot["frame"])
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return shot["t"]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table, optionally write JSON and the still frame."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per fps measurement")
    parser.add_argument("--fps", type=int, default=30, help="video frame rate")
    parser.add_argument("--json", type=Path, default=None, help="write the numbers here")
    parser.add_argument(
        "--flight-png",
        type=Path,
        default=ROOT / "docs" / "flight.png",
        help="still frame of the flight (default docs/flight.png)",
    )
    parser.add_argument("--no-flight-png", action="store_true")
    args = parser.parse_args(argv)

    env = QuadNavEnv(MAP)
    env.reset(seed=0)
    env.step(3)  # off the start pad, in the air between pillars
    variants = {
        "default (no shadows, no reflections)": {},
        "shadows + reflections": {"shadows": True, "reflections": True},
        "default + 4x multisampling": {"samples": 4},
    }
    rates: dict[str, dict[str, float]] = {}
    for camera in ("overview", "chase"):
        rates[camera] = {
            name: frame_rate(env, camera, args.frames, **opts) for name, opts in variants.items()
        }
    env.close()

    fly_s, flight = flight_wall_time()
    video_s, video = video_wall_time(args.fps)
    numbers: dict[str, Any] = {
        "size": [WIDTH, HEIGHT],
        "map": MAP,
        "fps": rates,
        "flight": {
            "steps": flight["length"],
            "sim_s": flight["flight_time"],
            "wall_s_no_render": fly_s,
        },
        "video": {
            "fps": args.fps,
            "frames": video["frames"],
            "wall_s": video_s,
            "cost_ratio": video_s / fly_s,
            "wall_s_per_sim_s": video_s / flight["flight_time"],
            "cpu_s": video["cpu_s"],
            "ffmpeg_cpu_s": video["ffmpeg_cpu_s"],
        },
        "machine": {
            "cpus": os.cpu_count(),
            "load_avg_1m": os.getloadavg()[0],
            "python": platform.python_version(),
            "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
        },
    }

    print(f"offscreen rendering, {WIDTH}x{HEIGHT}, {MAP}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}")
    print(f"{'variant':<40} {'overview fps':>13} {'chase fps':>10}")
    for name in variants:
        print(f"{name:<40} {rates['overview'][name]:>13.1f} {rates['chase'][name]:>10.1f}")
    print()
    print(f"A* flight of {MAP}: {flight['length']} grid actions, {flight['flight_time']:.2f} s sim")
    print(f"{'flying, no rendering':<40} {fly_s:>9.3f} s wall")
    label = f"recording MP4 ({video['frames']} frames @ {args.fps} fps)"
    print(
        f"{label:<40} {video_s:>9.3f} s wall  = {video_s / fly_s:.0f}x the flight, "
        f"{video_s / flight['flight_time']:.2f} s per sim s"
    )
    print(
        f"{'  CPU: this process, ffmpeg':<40} {video['cpu_s']:>9.3f} s, {video['ffmpeg_cpu_s']:.3f} s"
    )
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")

    if not args.no_flight_png:
        t = save_still(args.flight_png)
        numbers["flight_png"] = {"path": str(args.flight_png), "sim_time": t}
        print(f"still frame at t = {t:.2f} s -> {args.flight_png}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(numbers, indent=2) + "\n")
        print(f"-> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
