"""Agents by name: build one from a spec and `--set` overrides, or load one from a checkpoint.

To add an algorithm, add one entry to REGISTRY: `name -> (config class, agent class, preset
overrides)`. The agent class is called as `cls(spec, config, seed=seed, algo=name)` and must
offer `state_dict()` / `load_state_dict(state)` with "algo", "spec", "config" and "seed" keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dronenav_mj.agents.anidvn import ANIDVNAgent, ANIDVNConfig
from dronenav_mj.agents.base import (
    Agent,
    CheckpointError,
    EnvSpec,
    config_from_dict,
    load_checkpoint,
)
from dronenav_mj.agents.dqn import DQNAgent, DQNConfig
from dronenav_mj.agents.qlearning import QLearningAgent, QLearningConfig

REGISTRY: dict[str, tuple[type, type, dict[str, object]]] = {
    "qlearning": (QLearningConfig, QLearningAgent, {}),
    "dqn": (DQNConfig, DQNAgent, {}),
    "double-dqn": (DQNConfig, DQNAgent, {"double": True}),
    "dueling-dqn": (DQNConfig, DQNAgent, {"dueling": True}),
    "anidvn": (ANIDVNConfig, ANIDVNAgent, {}),
    "ac": (ANIDVNConfig, ANIDVNAgent, {"ani": False, "dvn": False}),
    "ac-ani": (ANIDVNConfig, ANIDVNAgent, {"dvn": False}),
    "ac-dvn": (ANIDVNConfig, ANIDVNAgent, {"ani": False}),
}

ALGOS: tuple[str, ...] = tuple(REGISTRY)


def _entry(algo: str) -> tuple[type, type, dict[str, object]]:
    try:
        return REGISTRY[algo]
    except KeyError:
        raise ValueError(f"unknown algo {algo!r} (known: {', '.join(REGISTRY)})") from None


def agent_config_class(algo: str) -> type:
    """The config dataclass of an algorithm."""
    return _entry(algo)[0]


def agent_config(algo: str, overrides: dict[str, object] | None = None) -> Any:
    """The config of `algo`: its preset, then `overrides` (strings are coerced by field type)."""
    config_cls, _, preset = _entry(algo)
    return config_from_dict(config_cls, {**preset, **(overrides or {})}, where=algo)


def make_agent(
    algo: str, spec: EnvSpec, overrides: dict[str, object] | None = None, seed: int = 0
) -> Agent:
    """A fresh agent of `algo` for envs of `spec`."""
    _, agent_cls, _ = _entry(algo)
    return agent_cls(spec, agent_config(algo, overrides), seed=seed, algo=algo)


def load_agent(path: str | Path, spec: EnvSpec | None = None) -> Agent:
    """The agent saved at `path`; with `spec`, checked against that env (CheckpointError)."""
    payload = load_checkpoint(path)
    algo = payload["algo"]
    if algo not in REGISTRY:
        raise CheckpointError(f"{path}: unknown algo {algo!r} (known: {', '.join(REGISTRY)})")
    config_cls, agent_cls, _ = REGISTRY[algo]
    try:
        config = config_from_dict(config_cls, dict(payload["config"]), where="config")
        saved_spec = EnvSpec.from_dict(payload["spec"])
        agent = agent_cls(spec or saved_spec, config, seed=int(payload["seed"]), algo=algo)
        agent.load_state_dict(payload)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: incompatible {algo} checkpoint ({exc})") from None
    return agent
