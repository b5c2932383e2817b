"""A multi-drone training run: its config, its run directory, and loading it back.

A run directory holds `config.json` (a `MultiRunConfig`), `metrics.csv` (one row per
episode, `multi_train.fit_multi`'s columns), the agents (`agent.pt` for one shared agent,
`agent_0.pt`, `agent_1.pt`, … for independent ones, each loadable with
`torch.load(weights_only=True)`) and `summary.json`. It is written into a hidden
`.NAME.partial` sibling and renamed when complete; an existing run is never overwritten.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from dronenav_mj.agents.base import Agent
from dronenav_mj.agents.registry import known_algos, load_agent
from dronenav_mj.io import save_checkpoint, write_json
from dronenav_mj.multi_train import fit_multi, make_multi_agents, multi_spec
from dronenav_mj.runlog import METRICS, metrics_csv
from dronenav_mj.train import partial_dir, prepare_out_dir

CONFIG = "config.json"
SUMMARY = "summary.json"
SHARED_AGENT = "agent.pt"


@dataclass(frozen=True)
class MultiRunConfig:
    """Everything that defines a multi-drone training run (written to config.json)."""

    map: str = "open10"
    """Built-in map name, `random:N:DENSITY:SEED` or a map file."""
    agents: int | None = None
    """Number of drones K (None: every `agent:` line of the map)."""
    scen: str | None = "random:0"
    """Moving AI `.scen` file, `random:SEED`, `random` (a fresh scenario per episode) or None."""
    algo: str = "dqn"
    """Algorithm of the registry that flies every drone."""
    shared: bool = True
    """One agent for every drone (parameter sharing) instead of one agent per drone."""
    episodes: int = 300
    """Training episodes, counted over the env copies."""
    copies: int = 4
    """Copies of the map stepped together in the vector env."""
    obs_mode: str = "relative"
    """Observation of each drone: paper, relative or patch."""
    max_episode_steps: int | None = None
    """Time limit of an episode (None: 4·N²)."""
    allow_wait: bool = False
    """Whether hover (action 4) exists."""
    seed: int = 0
    """Seed of the agents and the env's RNG."""
    agent: dict[str, Any] = field(default_factory=dict)
    """Overrides of the algorithm's config (`--set key=value`)."""

    def __post_init__(self) -> None:
        for name in ("episodes", "copies"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.algo not in known_algos() or self.algo == "sb3-dqn":
            raise ValueError(f"unknown algo {self.algo!r} for several drones")
        if not isinstance(self.shared, bool):
            raise ValueError(f"shared must be true or false, got {self.shared!r}")
        if not isinstance(self.agent, dict):
            raise ValueError(f"agent must be a table of settings, got {self.agent!r}")

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the multi-drone envs (`dronenav_mj.parallel_env` and the vector env)."""
        kw: dict[str, Any] = dict(
            map=self.map,
            agents=self.agents,
            scen=self.scen,
            obs_mode=self.obs_mode,
            allow_wait=self.allow_wait,
        )
        if self.max_episode_steps is not None:
            kw["max_episode_steps"] = self.max_episode_steps
        return kw

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MultiRunConfig:
        """Inverse of to_dict (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown multi-drone config key {unknown[0]!r}")
        return cls(**d)


def agent_files(cfg: MultiRunConfig, k: int) -> list[str]:
    """The checkpoint file names of a run's agents."""
    return [SHARED_AGENT] if cfg.shared else [f"agent_{i}.pt" for i in range(k)]


def train_multi(cfg: MultiRunConfig, out: str | Path) -> dict[str, Any]:
    """Train as `cfg` says; write config.json, metrics.csv, the agents and summary.json into `out`."""
    from dronenav_mj.envs.multi_grid import MultiGridVectorEnv

    out = Path(out)
    env = MultiGridVectorEnv(cfg.copies, **cfg.env_kwargs())
    agents = make_multi_agents(cfg.algo, env.task, cfg.shared, cfg.agent or None, cfg.seed)
    tmp = prepare_out_dir(out)
    try:
        write_json(tmp / CONFIG, cfg.to_dict())
        t0 = time.perf_counter()
        rows = fit_multi(agents, env, cfg.episodes, seed=cfg.seed)
        wall = time.perf_counter() - t0
        (tmp / METRICS).write_text(metrics_csv(rows))
        distinct = [agents[0]] if cfg.shared else agents
        for agent, name in zip(distinct, agent_files(cfg, env.task.k)):
            save_checkpoint(tmp / name, agent.state_dict())
        last = rows[-100:]
        summary = {
            "episodes": len(rows),
            "agents": env.task.k,
            "env_steps": rows[-1]["env_steps"],
            "success_rate_last100": statistics.mean(float(r["success"]) for r in last),
            "goals_per_drone_last100": statistics.mean(r["goals"] for r in last) / env.task.k,
            "wall_s": wall,
            "steps_per_s": rows[-1]["env_steps"] / wall if wall > 0 else None,
        }
        write_json(tmp / SUMMARY, summary)
        os.replace(tmp, out)  # an empty `out` directory is replaced too
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary


def multi_env(cfg: MultiRunConfig, world: str = "grid", **kwargs: Any) -> Any:
    """The run's multi-drone ParallelEnv in `world` (grid or physics), `kwargs` passed on."""
    if world == "grid":
        from dronenav_mj.envs.multi_grid import MultiGridEnv

        return MultiGridEnv(**cfg.env_kwargs(), **kwargs)
    if world == "physics":
        from dronenav_mj.envs.multi_physics import MultiQuadEnv

        return MultiQuadEnv(**cfg.env_kwargs(), **kwargs)
    raise ValueError(f"unknown world {world!r} (choose from grid, physics)")


def load_multi_run(run_dir: str | Path) -> tuple[MultiRunConfig, list[Agent]]:
    """A finished multi-drone run: its config and one agent per drone (the same one if shared)."""
    run_dir = Path(run_dir)
    path = run_dir / CONFIG
    if not path.is_file():
        hint = " (still training, or interrupted)" if partial_dir(run_dir).is_dir() else ""
        raise ValueError(f"{run_dir}: not a multi-drone run directory (no {CONFIG}){hint}")
    try:
        cfg = MultiRunConfig.from_dict(json.loads(path.read_text()))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    from dronenav_mj.envs.multi_core import MultiTask

    task = MultiTask(**cfg.env_kwargs())
    spec = multi_spec(task)
    loaded = [load_agent(run_dir / name, spec) for name in agent_files(cfg, task.k)]
    return cfg, loaded * task.k if cfg.shared else loaded
