"""Agents by name: build one from a spec and `--set` overrides, or load one from a checkpoint.

An algorithm is `name -> (config class, agent class, preset overrides)`. The agent class is
called as `cls(spec, config, seed=seed, algo=name)` and must offer `state_dict()` /
`load_state_dict(state)` with "algo", "spec", "config" and "seed" keys. Agents from outside
this package come in through `register_agent`, called in-process or by a plugin's
`dronenav_mj.agents` entry point (docs/agents.md).
"""

from __future__ import annotations

import dataclasses
from importlib.metadata import entry_points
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
"""The built-in algorithms (known_algos() adds the plugins')."""

ENTRY_POINT_GROUP = "dronenav_mj.agents"
"""Entry-point group of agent plugins: each entry names a function that calls register_agent."""

RESERVED = ("sb3-dqn",)
_plugins_loaded = False


def register_agent(
    name: str,
    config_cls: type,
    agent_cls: type,
    preset: dict[str, object] | None = None,
    *,
    replace: bool = False,
) -> None:
    """Make `name` an algorithm for train, eval, sweep and load_agent in this process."""
    if not isinstance(name, str) or not name or any(c.isspace() for c in name):
        raise ValueError(f"agent name must be a non-empty word, got {name!r}")
    if name in RESERVED:
        raise ValueError(f"algo {name!r} is reserved for the reproduction's reference row")
    if name in REGISTRY and not replace:
        raise ValueError(f"algo {name!r} is already registered (pass replace=True to redefine it)")
    if not (isinstance(config_cls, type) and dataclasses.is_dataclass(config_cls)):
        raise ValueError(f"{name}: config class must be a dataclass, got {config_cls!r}")
    if not callable(agent_cls):
        raise ValueError(f"{name}: agent class must be callable, got {agent_cls!r}")
    try:
        config_cls()
    except TypeError as exc:
        raise ValueError(f"{name}: every config field needs a default ({exc})") from None
    preset = dict(preset or {})
    config_from_dict(config_cls, preset, where=f"{name} preset")
    REGISTRY[name] = (config_cls, agent_cls, preset)


def load_plugins() -> None:
    """Run every installed `dronenav_mj.agents` entry point once (a broken one is a ValueError)."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()()
        except Exception as exc:
            message = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise ValueError(
                f"agent plugin {ep.name!r} ({ep.value}) failed: {type(exc).__name__}: {message}"
            ) from None


def known_algos() -> tuple[str, ...]:
    """Every algorithm name: built-in, registered and from installed plugins."""
    load_plugins()
    return tuple(REGISTRY)


def _entry(algo: str) -> tuple[type, type, dict[str, object]]:
    if algo not in REGISTRY:
        load_plugins()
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
    try:
        config_cls, agent_cls, _ = _entry(algo)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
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
