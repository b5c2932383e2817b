"""Videos of the multi-drone physics world: every drone, its goal pad in its colour."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dronenav_mj.render import MujocoFrames
from dronenav_mj.video import TickSampler, VideoWriter, check_video_args


def record_flight(
    env: Any,
    joint: Sequence[Sequence[int]],
    out: str | Path,
    fps: int = 25,
    size: tuple[int, int] = (640, 480),
    camera: str = "overview",
    seed: int = 0,
    policy: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Fly joint actions (row t, drone i) in a MultiQuadEnv and write the frames to MP4 or GIF.

    With `policy` (one agent per drone) the drones fly its greedy actions until none is left
    and `joint` is ignored.
    """
    out = Path(out)
    check_video_args(out, fps, size)
    frames = MujocoFrames(env.model, env.data, size[0], size[1], camera)
    infos: list[dict] = []
    try:
        with VideoWriter(out, fps, *size) as writer:
            sampler = TickSampler(env.data, fps, lambda t: writer.append(frames.render()))
            env.tick_hook = sampler
            obs, _ = env.reset(seed=seed)
            sampler.restart()
            writer.append(frames.render())
            rows = iter(joint) if policy is None else None
            while env.agents:
                if rows is None:
                    acts = {
                        a: int(policy[env.possible_agents.index(a)].act(obs[a], explore=False))  # type: ignore[index]
                        for a in env.agents
                    }
                else:
                    row = next(rows, None)
                    if row is None:
                        break
                    acts = {
                        a: int(row[i]) for i, a in enumerate(env.possible_agents) if a in env.agents
                    }
                obs, _, _, _, info = env.step(acts)
                infos.append(info)
            writer.append(frames.render())
            count = writer.frames
    finally:
        env.tick_hook = None
        frames.close()
    return {
        "path": str(out),
        "frames": count,
        "sim_time": float(env.data.time),
        "steps": len(infos),
    }
