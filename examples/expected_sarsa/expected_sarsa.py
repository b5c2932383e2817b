"""Expected SARSA as a dronenav-mj plugin: the worked example of docs/agents.md.

It keeps everything of the built-in tabular Q-learning (the table keyed on mdp.obs_key, the
ε schedule, checkpoints) and changes the one thing that makes it another algorithm: the
target bootstraps from the ε-greedy policy's expected next value instead of the maximum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dronenav_mj.agents.qlearning import QLearningAgent, QLearningConfig
from dronenav_mj.agents.registry import register_agent
from dronenav_mj.mdp import obs_key

ALGO = "expected-sarsa"


@dataclass(frozen=True)
class ExpectedSarsaConfig(QLearningConfig):
    """Q-learning's settings (each a `--set key=value`), with a shorter ε decay."""

    epsilon_decay_episodes: int = 300


class ExpectedSarsaAgent(QLearningAgent):
    """Q(s,a) += α·(r + γ·E_π[Q(s',·)] − Q(s,a)) with π the agent's own ε-greedy policy."""

    def observe(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> None:
        """One Expected SARSA update; only a terminated step drops the bootstrap."""
        key = obs_key(obs, self._scale)
        q = self.table.setdefault(key, self._unseen.copy())
        target = reward
        if not terminated:
            nq, eps = self.q_values(next_obs), self.epsilon
            target += self.config.gamma * ((1.0 - eps) * nq.max() + eps * nq.mean())
        q[action] += self.config.alpha * (target - q[action])
        self.steps += 1


def register() -> None:
    """The plugin's entry point (pyproject.toml, group `dronenav_mj.agents`)."""
    register_agent(ALGO, ExpectedSarsaConfig, ExpectedSarsaAgent)
