"""One training loop for every agent and world: config, episode loop, logs and checkpoints."""

from __future__ import annotations

import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dronenav_mj.agents.base import Agent, EnvSpec
from dronenav_mj.config import (
    GRID_ENV_KEYS,
    PHYSICS_ENV_KEYS,
    WORLDS,
    RunConfig,
    load_run_config,
    split_overrides,
)
from dronenav_mj.io import atomic_write_bytes, save_checkpoint, write_json
from dronenav_mj.maps import Cell, load_map
from dronenav_mj.runlog import METRIC_COLUMNS, RunLog, metrics_csv

__all__ = [  # the metrics format lives in runlog, the run config in config
    "GRID_ENV_KEYS",
    "METRIC_COLUMNS",
    "PHYSICS_ENV_KEYS",
    "WORLDS",
    "RunConfig",
    "load_run_config",
    "metrics_csv",
    "split_overrides",
]


def make_env(
    world: str,
    map_spec: Any,
    obs_mode: str = "paper",
    reward: dict | None = None,
    env_kwargs: dict | None = None,
    start_goal: str = "fixed",
    start: Cell | None = None,
    goal: Cell | None = None,
    render_mode: str | None = None,
    exclude_pairs: Any = None,
) -> gym.Env:
    """Build a GridNavEnv or QuadNavEnv from plain config values."""
    kwargs = dict(env_kwargs or {})
    if kwargs.get("max_episode_steps") in (0, None):
        kwargs.pop("max_episode_steps", None)
    common = dict(
        map=map_spec,
        obs_mode=obs_mode,
        reward=reward or None,
        start_goal=start_goal,
        start=start,
        goal=goal,
        render_mode=render_mode,
        **kwargs,
    )
    if exclude_pairs:
        common["exclude_pairs"] = exclude_pairs
    if world == "grid":
        from dronenav_mj.envs.grid import GridNavEnv

        return GridNavEnv(**common)
    if world == "physics":
        from dronenav_mj.envs.physics import QuadNavEnv

        return QuadNavEnv(**common)
    raise ValueError(f"unknown world {world!r} (choose from grid, physics)")


def env_from_config(cfg: RunConfig, world: str | None = None, **overrides: Any) -> gym.Env:
    """The env a run config describes (optionally in another world)."""
    world = world or cfg.world
    env_kwargs = {k: v for k, v in cfg.env.items() if world == "physics" or k in GRID_ENV_KEYS}
    kwargs = dict(
        obs_mode=cfg.obs_mode,
        reward=cfg.reward,
        env_kwargs=env_kwargs,
        start_goal=cfg.start_goal,
        start=cfg.start,
        goal=cfg.goal,
        exclude_pairs=cfg.exclude_pairs,
    )
    kwargs.update(overrides)
    map_spec = kwargs.pop("map", cfg.map)
    return make_env(world, map_spec, **kwargs)


def vector_env_from_config(
    cfg: RunConfig,
    autoreset_mode: str = "SameStep",
    *,
    num_envs: int | None = None,
    world: str | None = None,
    extra: dict[str, Any] | None = None,
    **overrides: Any,
) -> gym.vector.VectorEnv:
    """cfg.num_envs (or `num_envs`) copies of the run's env as one VectorEnv (SAME_STEP
    autoreset by default): of env_from_config(cfg, world, **overrides)'s env, with the vector
    env's own keyword arguments `extra`."""
    from gymnasium.vector import AutoresetMode

    world = world or cfg.world
    kwargs = {k: v for k, v in cfg.env.items() if world == "physics" or k in GRID_ENV_KEYS}
    if kwargs.get("max_episode_steps") in (0, None):
        kwargs.pop("max_episode_steps", None)
    common: dict[str, Any] = dict(
        map=cfg.map,
        obs_mode=cfg.obs_mode,
        reward=cfg.reward or None,
        start_goal=cfg.start_goal,
        start=cfg.start,
        goal=cfg.goal,
        exclude_pairs=cfg.exclude_pairs,
        autoreset_mode=AutoresetMode(autoreset_mode),
    )
    common.update(overrides)
    common.update(kwargs, **(extra or {}))
    n = cfg.num_envs if num_envs is None else num_envs
    if world == "physics":
        from dronenav_mj.envs.physics_vector import QuadNavVectorEnv

        return QuadNavVectorEnv(n, **common)
    if world != "grid":
        raise ValueError(f"unknown world {world!r} (choose from grid, physics)")
    from dronenav_mj.envs.grid_vector import GridNavVectorEnv

    return GridNavVectorEnv(n, **common)


EpisodeHook = Callable[[dict[str, Any]], None]


def fit(
    agent: Agent,
    env: gym.Env,
    episodes: int,
    seed: int,
    on_episode: EpisodeHook | None = None,
    progress: bool = False,
    rows: list[dict[str, Any]] | None = None,
    wall_offset: float = 0.0,
    max_env_steps: int = 0,
) -> list[dict[str, Any]]:
    """Train `agent` up to `episodes` episodes; one metrics row per episode.

    `max_env_steps` (0: none) ends training after that many env steps: the step that spends
    the budget truncates its episode (the agent sees truncated=True), which is the last row.
    `rows` continues an interrupted run: its episodes are taken as done (the env's RNG must
    already be where that run left it).
    """
    from tqdm import tqdm

    rows = [] if rows is None else rows
    start_episode = len(rows)
    env_steps = rows[-1]["env_steps"] if rows else 0
    t0 = time.perf_counter() - wall_offset
    bar = tqdm(
        total=episodes, initial=start_episode, disable=not progress, desc=agent.algo, unit="ep"
    )
    for episode in range(start_episode, episodes):
        if max_env_steps and env_steps >= max_env_steps:
            break
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        ep_return, length, off_grid = 0.0, 0, 0
        success = collision = False
        while True:
            action = agent.act(obs, explore=True)
            next_obs, reward, terminated, truncated, info = env.step(action)
            if max_env_steps and env_steps + length + 1 >= max_env_steps:
                truncated = True  # the budget is spent
            agent.observe(obs, action, float(reward), next_obs, terminated, truncated)
            ep_return += float(reward)
            length += 1
            off_grid += bool(info.get("off_grid"))
            obs = next_obs
            if terminated or truncated:
                success = bool(info.get("is_success"))
                collision = bool(info.get("collision"))
                break
        env_steps += length
        stats = agent.end_episode()
        wall = time.perf_counter() - t0
        row = metrics_row(
            episode + 1, env_steps, ep_return, length, success, collision, off_grid, stats, wall
        )
        rows.append(row)
        if on_episode is not None:
            on_episode(row)
        bar.update(1)
        if progress and (episode + 1) % 25 == 0:
            recent = rows[-100:]
            bar.set_postfix(
                ret=f"{np.mean([r['return'] for r in recent]):.2f}",
                succ=f"{np.mean([r['success'] for r in recent]):.2f}",
            )
    bar.close()
    return rows


def fit_vector(
    agent: Agent,
    envs: gym.vector.VectorEnv,
    episodes: int,
    seed: int,
    progress: bool = False,
    on_episode: EpisodeHook | None = None,
    checkpoint: Callable[[list[dict[str, Any]], dict[str, Any]], None] | None = None,
    checkpoint_every: int = 0,
    resume: tuple[list[dict[str, Any]], dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Train from B env copies per step (SAME_STEP autoreset); one row per finished episode.

    Each copy's transition is handed to the agent as it happens, so updates per env step
    (the replay ratio, gradient_steps / train_freq for DQN) are the agent's own config.
    After the step in which the episode count passes a multiple of `checkpoint_every`,
    `checkpoint(rows, loop)` receives the loop state (env snapshot, current observations,
    running episode sums); `resume=(rows, loop)` continues from it.
    """
    from gymnasium.vector import AutoresetMode
    from tqdm import tqdm

    if envs.metadata.get("autoreset_mode") != AutoresetMode.SAME_STEP:
        raise ValueError("fit_vector needs a vector env with autoreset_mode=SAME_STEP")
    if envs.num_envs > 1 and getattr(agent, "single_stream", False):
        raise ValueError(f"{agent.algo} learns from one stream of transitions; use a single env")
    b = envs.num_envs
    ret, length, off = np.zeros(b), np.zeros(b, dtype=np.int64), np.zeros(b, dtype=np.int64)
    if resume is None:
        rows: list[dict[str, Any]] = []
        obs, _ = envs.reset(seed=seed)
        env_steps, wall_offset = 0, 0.0
    else:
        rows, loop = [dict(r) for r in resume[0]], resume[1]
        envs.unwrapped.load_state_dict(loop["env"])
        obs = np.array(loop["obs"], dtype=envs.single_observation_space.dtype)
        ret[:], length[:], off[:] = loop["return"], loop["length"], loop["off_grid"]
        env_steps, wall_offset = int(loop["env_steps"]), float(loop["wall_s"])
    t0 = time.perf_counter() - wall_offset
    bar = tqdm(
        total=episodes,
        initial=len(rows),
        disable=not progress,
        desc=f"{agent.algo} x{b}",
        unit="ep",
    )
    while len(rows) < episodes:
        before = len(rows)
        actions = np.array([agent.act(o, explore=True) for o in obs], dtype=np.int64)
        nxt, reward, terminated, truncated, info = envs.step(actions)
        done = terminated | truncated
        for i in range(b):
            real_next = info["final_obs"][i] if done[i] else nxt[i]
            agent.observe(
                obs[i],
                int(actions[i]),
                float(reward[i]),
                real_next,
                bool(terminated[i]),
                bool(truncated[i]),
            )
        ret += reward
        length += 1
        env_steps += b
        final = info.get("final_info", {})
        off += np.where(done, final.get("off_grid", False), info.get("off_grid", False))
        for i in np.flatnonzero(done):
            stats = agent.end_episode()
            row = metrics_row(
                len(rows) + 1,
                env_steps,
                ret[i],
                length[i],
                final["is_success"][i],
                final["collision"][i],
                off[i],
                stats,
                time.perf_counter() - t0,
                extras=False,
            )
            rows.append(row)
            if on_episode is not None:
                on_episode(row)
            ret[i], length[i], off[i] = 0.0, 0, 0
            bar.update(1)
            if len(rows) == episodes:
                break
        obs = nxt
        every = checkpoint_every
        if checkpoint and every and before // every < len(rows) // every and len(rows) < episodes:
            loop = {
                "env": envs.unwrapped.state_dict(),
                "obs": obs.tolist(),
                "return": ret.tolist(),
                "length": length.tolist(),
                "off_grid": off.tolist(),
                "env_steps": env_steps,
                "wall_s": time.perf_counter() - t0,
            }
            checkpoint(rows, loop)
    bar.close()
    return rows


def _plain(value: Any) -> Any:
    """Numpy scalars as Python numbers (checkpoints must load with weights_only=True)."""
    return value.item() if isinstance(value, np.generic) else value


def metrics_row(
    episode: int,
    env_steps: int,
    ret: float,
    length: int,
    success: bool,
    collision: bool,
    off_grid: int,
    stats: dict[str, Any],
    wall_s: float,
    extras: bool = True,
) -> dict[str, Any]:
    """One metrics.csv row of a finished episode (METRIC_COLUMNS, then with `extras` the
    agent's other stats); every training loop builds its rows here."""
    row = {
        "episode": int(episode),
        "env_steps": int(env_steps),
        "return": round(float(ret), 6),
        "length": int(length),
        "success": int(bool(success)),
        "collision": int(bool(collision)),
        "off_grid": int(off_grid),
        "epsilon": _plain(stats.get("epsilon", math.nan)),
        "loss": _plain(stats.get("loss", math.nan)),
        "wall_s": round(wall_s, 4),
    }
    if extras:
        for key, value in stats.items():
            if key not in row:
                row[key] = _plain(value)
    return row


CHECKPOINT = "checkpoint.pt"
DEFAULT_CHECKPOINT_EVERY = 100
"""Episodes between resume checkpoints (agent, optimizer, replay, RNGs, metrics so far)."""


def partial_dir(out: str | Path) -> Path:
    """The hidden sibling a run is written into until it is complete."""
    out = Path(out)
    return out.parent / f".{out.name}.partial"


def prepare_out_dir(out: str | Path) -> Path:
    """Check that `out` can become a new run directory; returns its temp sibling to write into."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        raise ValueError(
            f"{out}: run directory already exists and is not empty (choose another --out)"
        )
    parent = out.parent if str(out.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise ValueError(f"{parent}: exists and is not a directory")
    if not parent.exists():
        parent.mkdir(parents=True, exist_ok=True)
    if not os.access(parent, os.W_OK):
        raise ValueError(f"{parent}: directory is not writable")
    tmp = partial_dir(out)
    if (tmp / CHECKPOINT).is_file():
        raise ValueError(
            f"{out}: an interrupted run is waiting in {tmp}; continue it with "
            f"`dronenav-mj train --resume {out}` or delete that folder"
        )
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    return tmp


def train_run(
    cfg: RunConfig | None,
    out: str | Path,
    progress: bool = True,
    on_episode: Callable[[dict[str, Any], Agent], None] | None = None,
    resume: bool = False,
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY,
    tensorboard: bool | None = None,
) -> dict[str, Any]:
    """Train as `cfg` says and write config.json, metrics.csv, agent.pt, summary.json into `out`.

    metrics.csv grows by a row every episode and, with `tensorboard` (default: when it is
    installed), TensorBoard event files hold the same scalars (runlog.RunLog).

    The run lives in a hidden `.NAME.partial` sibling until it is complete, with a resume
    checkpoint every `checkpoint_every` episodes; `resume=True` continues it from there (the
    saved config wins) and ends with the same metrics and policy as an uninterrupted run.
    """
    from dronenav_mj import __version__
    from dronenav_mj.agents.registry import make_agent
    from dronenav_mj.io import CheckpointError, load_checkpoint

    out = Path(out)
    tmp = partial_dir(out)
    if resume:
        if (out / "agent.pt").is_file():
            raise ValueError(f"{out}: training already finished; nothing to resume")
        if not (tmp / CHECKPOINT).is_file():
            raise ValueError(f"{out}: no interrupted run to resume ({tmp / CHECKPOINT} not found)")
        cfg = load_run_config(tmp)
    assert cfg is not None
    cfg.validate()
    grid = load_map(cfg.map, cfg.start, cfg.goal)
    env = env_from_config(cfg)
    agent = make_agent(cfg.algo, EnvSpec.of_env(env), cfg.agent, seed=cfg.seed)
    rows: list[dict[str, Any]] = []
    wall_offset = 0.0
    if resume:
        state = load_checkpoint(tmp / CHECKPOINT)
        if (cfg.num_envs > 1) != ("vector" in state):
            raise CheckpointError(f"{tmp / CHECKPOINT}: checkpoint does not match num_envs")
        agent.load_state_dict(state["agent"])
        rows = [dict(r) for r in state["rows"]]
        wall_offset = float(state["wall_s"])
        generator = np.random.Generator(np.random.PCG64())
        generator.bit_generator.state = state["env_rng"]
        env.unwrapped.np_random = generator
    else:
        tmp = prepare_out_dir(out)
    log: RunLog | None = None
    try:
        if not resume:
            config = cfg.to_dict()
            config["agent_config"] = asdict(agent.config)
            config["map_text"] = grid.to_text()
            config["version"] = __version__
            write_json(tmp / "config.json", config)
        log = RunLog(tmp, rows, tensorboard)

        def finished(row: dict[str, Any]) -> None:
            if on_episode is not None:
                on_episode(row, agent)
            log.episode(row)

        def save(done: list[dict[str, Any]], wall_s: float, **extra: Any) -> None:
            payload = {
                "algo": agent.algo,
                "agent": agent.state_dict(full=True),
                "rows": done,
                "env_rng": env.unwrapped.np_random.bit_generator.state,
                "wall_s": wall_s,
                **extra,
            }
            save_checkpoint(tmp / CHECKPOINT, payload)

        def hook(row: dict[str, Any]) -> None:
            finished(row)
            episode = row["episode"]
            if checkpoint_every and episode % checkpoint_every == 0 and episode < cfg.episodes:
                save(rows, row["wall_s"])

        t0 = time.perf_counter()
        if cfg.num_envs > 1:
            venv = vector_env_from_config(cfg)
            try:
                rows = fit_vector(
                    agent,
                    venv,
                    cfg.episodes,
                    cfg.seed,
                    progress,
                    on_episode=finished,
                    checkpoint=lambda done, loop: save(done, loop["wall_s"], vector=loop),
                    checkpoint_every=checkpoint_every,
                    resume=(rows, state["vector"]) if resume else None,
                )
            finally:
                venv.close()
        else:
            fit(
                agent,
                env,
                cfg.episodes,
                cfg.seed,
                hook,
                progress,
                rows,
                wall_offset,
                cfg.max_env_steps,
            )
        wall = time.perf_counter() - t0 + wall_offset
        atomic_write_bytes(tmp / "metrics.csv", metrics_csv(rows).encode())
        save_checkpoint(tmp / "agent.pt", agent.state_dict())
        summary = training_summary(rows, wall)
        write_json(tmp / "summary.json", summary)
        log.close()
        if out.is_dir():
            out.rmdir()
        os.replace(tmp, out)  # then drop the checkpoint: an interruption in between loses nothing
        (out / CHECKPOINT).unlink(missing_ok=True)
    except Exception:
        if not (tmp / CHECKPOINT).is_file():
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if log is not None:
            log.close()
        env.close()
    return summary


def training_summary(
    rows: list[dict[str, Any]], wall_s: float, window: int = 100
) -> dict[str, Any]:
    """Headline numbers of a training run (totals and last-window rates), and its machine (`cpu`)."""
    from dronenav_mj.numerics import environment

    last = rows[-window:]
    return {
        "episodes": len(rows),
        "env_steps": rows[-1]["env_steps"] if rows else 0,
        "wall_s": round(wall_s, 3),
        "steps_per_s": (rows[-1]["env_steps"] / wall_s) if rows and wall_s > 0 else None,
        "mean_return": float(np.mean([r["return"] for r in rows])) if rows else None,
        "return_std": float(np.std([r["return"] for r in rows])) if rows else None,
        "success_rate": float(np.mean([r["success"] for r in rows])) if rows else None,
        "collision_rate": float(np.mean([r["collision"] for r in rows])) if rows else None,
        "final_window": len(last),
        "final_mean_return": float(np.mean([r["return"] for r in last])) if last else None,
        "final_success_rate": float(np.mean([r["success"] for r in last])) if last else None,
        "final_collision_rate": float(np.mean([r["collision"] for r in last])) if last else None,
        "total_collisions": int(sum(r["collision"] for r in rows)),
        "total_successes": int(sum(r["success"] for r in rows)),
        "cpu": environment(),
    }
