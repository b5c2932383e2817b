"""The one small interface every agent implements, and the helpers the agents share."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Protocol, runtime_checkable

import numpy as np

# checkpoint files are io's; agents and their callers import them from here too
from dronenav_mj.io import (  # noqa: F401
    CheckpointError,
    atomic_write_bytes,
    load_checkpoint,
    save_checkpoint,
)


@dataclass(frozen=True)
class EnvSpec:
    """What an agent needs to know of its env: observation size and mode, map size, action count."""

    obs_dim: int
    n_actions: int
    obs_mode: str
    map_size: int
    obs_scale: tuple[float, ...]
    """Factors turning an observation into integer cell features (mdp.obs_scale)."""

    def to_dict(self) -> dict:
        """Checkpoint-safe dict."""
        return {
            "obs_dim": self.obs_dim,
            "n_actions": self.n_actions,
            "obs_mode": self.obs_mode,
            "map_size": self.map_size,
            "obs_scale": list(self.obs_scale),
        }

    @classmethod
    def from_dict(cls, d: dict) -> EnvSpec:
        """Inverse of to_dict."""
        return cls(
            int(d["obs_dim"]),
            int(d["n_actions"]),
            str(d["obs_mode"]),
            int(d["map_size"]),
            tuple(float(v) for v in d["obs_scale"]),
        )

    @classmethod
    def of_env(cls, env: Any) -> EnvSpec:
        """The spec of a GridNavEnv or QuadNavEnv (wrapped or not)."""
        base = env.unwrapped
        return cls(
            int(base.observation_space.shape[0]),
            int(base.action_space.n),
            str(base.obs_mode),
            int(base.grid.size),
            tuple(float(v) for v in base.obs_scale),
        )


@runtime_checkable
class Agent(Protocol):
    """Act (greedy or exploring), learn from a transition, report per-episode stats, save/load.

    Optional: a true `single_stream` attribute says the agent needs one env's consecutive
    transitions (on-policy rollouts, n-step windows), so vector training refuses it.
    """

    algo: str
    spec: EnvSpec

    def act(self, obs: np.ndarray, explore: bool = True) -> int:
        """An action for one observation; `explore=False` is the greedy policy."""
        ...

    def observe(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> None:
        """Learn from one transition (terminated: no bootstrap; truncated: bootstrap)."""
        ...

    def end_episode(self) -> dict[str, float]:
        """Close an episode; return per-episode stats for metrics.csv (epsilon, loss, ...)."""
        ...

    def state_dict(self, full: bool = False) -> dict[str, Any]:
        """Everything needed to rebuild the agent (`full`: also to resume training bit-exactly),
        loadable with weights_only=True."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from state_dict()."""
        ...


def config_from_dict(cls: type, values: dict[str, Any], where: str = "config") -> Any:
    """Build a config dataclass from a dict, rejecting unknown keys and wrong types by name."""
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    defaults = cls()
    out = {}
    for key, value in values.items():
        default = getattr(defaults, key)
        out[key] = coerce(value, default, f"{where}.{key}")
    return cls(**out)


def coerce(value: Any, default: Any, where: str) -> Any:
    """Convert a value (possibly a --set string) to the type of `default`, or ValueError."""
    import math

    kind = type(default)
    if isinstance(value, str) and kind is not str:
        text = value.strip()
        if kind is bool:
            low = text.lower()
            if low in ("true", "1", "yes", "on"):
                return True
            if low in ("false", "0", "no", "off"):
                return False
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        if kind is tuple:
            parts = [p for p in text.strip("()[]").split(",") if p.strip()]
            value = tuple(parts)
        else:
            try:
                value = kind(text) if kind is not int else int(text, 10)
            except ValueError:
                raise ValueError(f"{where}: expected {kind.__name__}, got {value!r}") from None
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if kind is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        inner = type(default[0]) if default else int
        return tuple(coerce(v, inner(), where) for v in value)
    if kind is str and not isinstance(value, str):
        raise ValueError(f"{where}: expected a string, got {value!r}")
    return value


# ---------------------------------------------------------------- helpers shared by the agents


def config_to_dict(config: Any) -> dict[str, Any]:
    """A config dataclass as a checkpoint-safe dict (tuples become lists)."""
    return {
        f.name: list(v) if isinstance(v := getattr(config, f.name), tuple) else v
        for f in fields(config)
    }


def check_spec(saved: Any, spec: EnvSpec, same_cells: bool = False) -> None:
    """CheckpointError unless a checkpoint's spec dict fits `spec` (and its cell features)."""
    try:
        other = EnvSpec.from_dict(saved)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint has no valid env spec ({exc})") from None
    if other.obs_dim != spec.obs_dim:
        raise CheckpointError(f"checkpoint is for obs size {other.obs_dim}, env has {spec.obs_dim}")
    if other.n_actions != spec.n_actions:
        raise CheckpointError(
            f"checkpoint is for {other.n_actions} actions, env has {spec.n_actions}"
        )
    if same_cells and (other.obs_mode, other.obs_scale) != (spec.obs_mode, spec.obs_scale):
        raise CheckpointError(
            f"checkpoint is for obs_mode {other.obs_mode!r} on a {other.map_size}x{other.map_size}"
            f" map, env has {spec.obs_mode!r} on {spec.map_size}x{spec.map_size}"
        )


def linear_schedule(start: float, end: float, duration: int, t: int) -> float:
    """`start` moving linearly to `end` over `duration` ticks, then `end`."""
    if duration <= 0 or t >= duration:
        return end
    return start + (end - start) * (t / duration)
