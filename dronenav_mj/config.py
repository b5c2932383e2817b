"""Run configuration: RunConfig, the env keys of each world and the `--set key=value` routing."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dronenav_mj import mdp
from dronenav_mj.agents.base import coerce
from dronenav_mj.maps import Cell
from dronenav_mj.sim.airframe import get_airframe
from dronenav_mj.sim.rules import PhysicsParams

WORLDS = ("grid", "physics")

GRID_ENV_KEYS: dict[str, Any] = {
    "max_episode_steps": 0,
    "patch_size": mdp.DEFAULT_PATCH,
    "slip": 0.0,
    "allow_wait": False,
}
PHYSICS_ENV_KEYS: dict[str, Any] = {
    key: getattr(get_airframe(PhysicsParams.airframe), key) if value is None else value
    for key, value in asdict(PhysicsParams()).items()
}
"""Env keys of the physics world only: the fields of sim.rules.PhysicsParams and their defaults
(cell size and altitude: the default airframe's)."""


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a training run (written to config.json); a changed run is a
    `dataclasses.replace` of it."""

    algo: str = "qlearning"
    """Agent name in the registry (`dronenav-mj algos`)."""
    world: str = "grid"
    """grid or physics."""
    map: str = "paper10"
    """Built-in map name, map file or generator spec (a GridMap once loaded from a run)."""
    episodes: int = 2000
    """Training episodes."""
    seed: int = 0
    """Seed of the agent and of the env's first reset."""
    obs_mode: str = "paper"
    """paper, relative or patch (mdp.OBS_MODES)."""
    start_goal: str = "fixed"
    """fixed (the map's pair, or start/goal) or random (sampled every episode)."""
    start: Cell | None = None
    """Start cell overriding the map's."""
    goal: Cell | None = None
    """Goal cell overriding the map's."""
    agent: dict[str, Any] = field(default_factory=dict)
    """Agent config overrides (strings are coerced by field type)."""
    reward: dict[str, Any] = field(default_factory=dict)
    """mdp.RewardConfig overrides."""
    env: dict[str, Any] = field(default_factory=dict)
    """Env keys: GRID_ENV_KEYS, and PHYSICS_ENV_KEYS in the physics world."""
    exclude_pairs: list[list[list[int]]] | None = None
    """Start/goal pairs never sampled in training (held out for generalization tests)."""
    num_envs: int = 1
    """Env copies stepped together in training (a vector env; 1 = the plain env)."""
    max_env_steps: int = 0
    """Env-step budget: training stops after this many env steps, truncating the episode that
    spends it (0 = no budget; the episode budget applies either way, whichever ends first)."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        if self.world not in WORLDS:
            raise ValueError(f"unknown world {self.world!r} (choose from grid, physics)")
        if (
            isinstance(self.episodes, bool)
            or not isinstance(self.episodes, int)
            or self.episodes < 1
        ):
            raise ValueError(f"episodes must be a positive integer, got {self.episodes!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        n = self.num_envs
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 4096:
            raise ValueError(f"num_envs must be an integer in [1, 4096], got {n!r}")
        budget = self.max_env_steps
        if isinstance(budget, bool) or not isinstance(budget, int) or budget < 0:
            raise ValueError(f"max_env_steps must be a non-negative integer, got {budget!r}")
        if budget and n != 1:
            raise ValueError("max_env_steps needs one env per run (num_envs 1)")
        mdp.check_obs_mode(self.obs_mode, int(self.env.get("patch_size", mdp.DEFAULT_PATCH)))
        if self.start_goal not in mdp.START_GOAL_MODES:
            raise ValueError(f"unknown start_goal {self.start_goal!r} (choose from fixed, random)")
        mdp.RewardConfig.from_dict(self.reward)
        allowed = dict(GRID_ENV_KEYS)
        if self.world == "physics":
            allowed.update(PHYSICS_ENV_KEYS)
        for key in self.env:
            if key not in allowed:
                if key in PHYSICS_ENV_KEYS:
                    raise ValueError(f"env key {key!r} applies only to --world physics")
                raise ValueError(f"unknown env key {key!r} (known: {', '.join(sorted(allowed))})")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        d = asdict(self)
        d["start"] = list(self.start) if self.start else None
        d["goal"] = list(self.goal) if self.goal else None
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        """Inverse of to_dict (unknown keys are an error)."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known - {"map_text", "version", "agent_config"})
        if unknown:
            raise ValueError(f"unknown config key {unknown[0]!r}")
        kwargs = {k: v for k, v in d.items() if k in known}
        for k in ("start", "goal"):
            if kwargs.get(k) is not None:
                kwargs[k] = tuple(kwargs[k])
        return cls(**kwargs)


def split_overrides(pairs: list[str], world: str) -> tuple[dict, dict, dict]:
    """Route `--set key=value` strings to (agent, reward, env) dicts; values stay strings for agents."""
    agent: dict[str, Any] = {}
    reward: dict[str, Any] = {}
    env: dict[str, Any] = {}
    env_keys = dict(GRID_ENV_KEYS)
    env_keys.update(PHYSICS_ENV_KEYS)
    reward_defaults = mdp.RewardConfig().to_dict()
    for item in pairs:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected key=value")
        if key.startswith("reward."):
            name = key[len("reward.") :]
            if name not in reward_defaults:
                known = ", ".join(f"reward.{k}" for k in reward_defaults)
                raise ValueError(f"--set {key}: unknown reward key (known: {known})")
            reward[name] = coerce(value, reward_defaults[name], f"--set {key}")
        elif key in env_keys:
            if key in PHYSICS_ENV_KEYS and world != "physics":
                raise ValueError(f"--set {key}: applies only to --world physics")
            env[key] = coerce(value, env_keys[key], f"--set {key}")
        else:
            agent[key] = value
    return agent, reward, env


def load_run_config(run_dir: str | Path) -> RunConfig:
    """The RunConfig of a finished run directory (clear error when it is missing or broken)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir}: run directory not found")
    path = run_dir / "config.json"
    if not path.is_file():
        raise ValueError(f"{path}: missing (not a training run directory)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    if "map_text" in data:
        from dronenav_mj.maps import parse_text

        data = dict(data)
        grid = parse_text(data["map_text"], str(path), str(data.get("map", "")))
        data["map"] = grid
    try:
        return RunConfig.from_dict(data)
    except TypeError as exc:
        raise ValueError(f"{path}: {exc}") from None
