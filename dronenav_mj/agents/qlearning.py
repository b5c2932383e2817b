"""Tabular Q-learning keyed on the discrete cell features behind an observation (mdp.obs_key)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from dronenav_mj.agents.base import (
    CheckpointError,
    EnvSpec,
    check_spec,
    config_to_dict,
    linear_schedule,
)
from dronenav_mj.mdp import obs_key


@dataclass(frozen=True)
class QLearningConfig:
    """Tabular Q-learning hyperparameters.

    - `alpha`: step size of the update Q(s,a) += α·(r + γ·max Q(s',·) − Q(s,a)). The grid
      world is deterministic, so a large α converges fast without averaging noise away.
    - `gamma`: discount; 0.95 like DQNConfig, so both agents optimise the same objective.
    - ε-greedy exploration decays LINEARLY per episode from `epsilon_start` to `epsilon_end`
      over `epsilon_decay_episodes` episodes, then stays at `epsilon_end`.
    - `init_value`: Q of every action of a state never updated. With the default step cost
      (−0.1) the default 0 is optimistic: visited actions drop below untried ones, which
      drives systematic exploration of the whole map.
    """

    alpha: float = 0.5
    """Step size α of Q(s,a) += α·(r + γ·max Q(s',·) − Q(s,a))."""
    gamma: float = 0.95
    """Discount factor."""
    epsilon_start: float = 1.0
    """ε of the ε-greedy policy in the first episode."""
    epsilon_end: float = 0.01
    """ε after the decay (held from then on)."""
    epsilon_decay_episodes: int = 500
    """Episodes over which ε decays linearly from epsilon_start to epsilon_end."""
    init_value: float = 0.0
    """Q-value of every action of a state never updated (0 is optimistic under the step cost)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        for name in ("epsilon_start", "epsilon_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.epsilon_decay_episodes < 0:
            raise ValueError(
                f"epsilon_decay_episodes must be ≥ 0, got {self.epsilon_decay_episodes}"
            )


class QLearningAgent:
    """Q-learning over a dict `cell features -> Q-values`, ε-greedy with random tie-breaking."""

    def __init__(
        self,
        spec: EnvSpec,
        config: QLearningConfig | None = None,
        seed: int = 0,
        algo: str = "qlearning",
    ) -> None:
        self.algo = algo
        self.spec = spec
        self.config = config or QLearningConfig()
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.table: dict[bytes, np.ndarray] = {}
        self.episodes = 0
        self.steps = 0
        self._scale = np.asarray(spec.obs_scale, dtype=np.float64)
        self._unseen = np.full(spec.n_actions, self.config.init_value, dtype=np.float64)
        self._abs_td = 0.0
        self._updates = 0

    @property
    def epsilon(self) -> float:
        """Exploration rate of the current episode."""
        c = self.config
        return linear_schedule(
            c.epsilon_start, c.epsilon_end, c.epsilon_decay_episodes, self.episodes
        )

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q-values of one observation (init_value for a state never updated)."""
        return self.table.get(obs_key(obs, self._scale), self._unseen)

    def act(self, obs: np.ndarray, explore: bool = True) -> int:
        """ε-greedy action with ties broken at random; explore=False is the deterministic
        greedy policy (first maximum) and draws nothing, so evaluating never changes training."""
        q = self.q_values(obs)
        if not explore:
            return int(np.argmax(q))
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.spec.n_actions))
        best = np.flatnonzero(q == q.max())
        return int(best[0] if len(best) == 1 else self.rng.choice(best))

    def observe(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> None:
        """One Q-learning update; a terminated step does not bootstrap, a truncated one does."""
        key = obs_key(obs, self._scale)
        q = self.table.get(key)
        if q is None:
            q = self.table[key] = self._unseen.copy()
        target = reward
        if not terminated:
            target += self.config.gamma * float(self.q_values(next_obs).max())
        td = target - q[action]
        q[action] += self.config.alpha * td
        self.steps += 1
        self._abs_td += abs(td)
        self._updates += 1

    def end_episode(self) -> dict[str, float]:
        """Close the episode: its ε, mean |TD error| and the table size."""
        stats = {
            "epsilon": self.epsilon,
            "td_error": self._abs_td / self._updates if self._updates else math.nan,
            "states": float(len(self.table)),
        }
        self.episodes += 1
        self._abs_td = 0.0
        self._updates = 0
        return stats

    def state_dict(self, full: bool = False) -> dict[str, Any]:
        """Config, spec, counters and the table (keys: int16 features, values: float64).

        `full=True` adds the numpy RNG state so training resumes bit-identically.
        """
        state: dict[str, Any] = {
            "algo": self.algo,
            "spec": self.spec.to_dict(),
            "config": config_to_dict(self.config),
            "seed": self.seed,
            "episodes": self.episodes,
            "steps": self.steps,
            **table_state(self.table, self.spec),
        }
        if full:
            state["rng"] = self.rng.bit_generator.state
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from state_dict(); CheckpointError if it is for other cell features."""
        check_spec(state.get("spec"), self.spec, same_cells=True)
        try:
            self.table = table_from_state(state, self.spec)
            self.episodes = int(state["episodes"])
            self.steps = int(state["steps"])
            if "rng" in state:
                self.rng.bit_generator.state = state["rng"]
        except (KeyError, AttributeError, TypeError, ValueError) as exc:
            raise CheckpointError(f"bad Q-table checkpoint ({exc})") from None


def table_state(table: dict[bytes, np.ndarray], spec: EnvSpec) -> dict[str, torch.Tensor]:
    """A Q-table keyed by obs_key as "keys" (int16 features) and "values" (float64) tensors."""
    keys = np.frombuffer(b"".join(table), dtype=np.int16).reshape(len(table), spec.obs_dim)
    values = np.stack(list(table.values())) if table else np.zeros((0, spec.n_actions))
    return {"keys": torch.from_numpy(keys.copy()), "values": torch.from_numpy(values)}


def table_from_state(state: dict[str, Any], spec: EnvSpec) -> dict[bytes, np.ndarray]:
    """Inverse of table_state (KeyError, AttributeError or ValueError on a broken state)."""
    keys = state["keys"].numpy().astype(np.int16)
    values = state["values"].numpy().astype(np.float64)
    if keys.shape != (len(values), spec.obs_dim) or values.shape[1:] != (spec.n_actions,):
        raise ValueError(f"table of shape {keys.shape} / {values.shape}")
    return {k.tobytes(): v.copy() for k, v in zip(keys, values)}
