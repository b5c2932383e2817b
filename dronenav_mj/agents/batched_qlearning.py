"""K tabular Q-learners in lockstep: one (K, states, actions) array, vectorised updates.

States are indexed once for all lanes (an obs_key → row map); each lane's table is its row of
the array, initialised to `init_value` (what QLearningAgent returns for an unseen state), and
remembers which states it has updated, in order, so it exports as an ordinary QLearningAgent.
"""

from __future__ import annotations

import math

import numpy as np

from dronenav_mj.agents.base import EnvSpec, linear_schedule
from dronenav_mj.agents.qlearning import QLearningAgent, QLearningConfig


class BatchedQLearning:
    """K QLearningAgents (one per seed) whose tables live in one array."""

    def __init__(
        self,
        specs: list[EnvSpec],
        config: QLearningConfig,
        seeds: list[int],
        algo: str = "qlearning",
    ) -> None:
        self.algo = algo
        self.specs = list(specs)
        self.spec = spec = specs[0]
        self.config = config
        self.seeds = [int(s) for s in seeds]
        k = len(self.seeds)
        self.rngs = [np.random.default_rng(s) for s in self.seeds]
        if any((s.obs_dim, s.n_actions) != (spec.obs_dim, spec.n_actions) for s in specs):
            raise ValueError("the runs of a lockstep group need one observation and action size")
        self._scale = np.array([s.obs_scale for s in specs], dtype=np.float64)
        self._sizes = [s.map_size.to_bytes(2, "little") for s in specs]
        self.index: dict[bytes, int] = {}
        """Cell features of each lane's map (its obs_scale) with the map size → state row."""
        self.table = np.full((k, 64, spec.n_actions), config.init_value, dtype=np.float64)
        self.visited = np.zeros((k, 64), dtype=bool)
        self.order: list[list[int]] = [[] for _ in range(k)]
        self.episodes = np.zeros(k, dtype=np.int64)
        self.steps = 0
        self._abs_td = np.zeros(k)
        self._updates = np.zeros(k, dtype=np.int64)

    @property
    def k(self) -> int:
        """Number of lanes (runs) still trained."""
        return len(self.seeds)

    def _rows(self, obs: np.ndarray) -> np.ndarray:
        """State row of each lane's observation (new states get a fresh row)."""
        keys = np.rint(np.asarray(obs, dtype=np.float64) * self._scale).astype(np.int16)
        rows = np.empty(len(keys), dtype=np.int64)
        index = self.index
        for j, key in enumerate(keys):
            b = key.tobytes() + self._sizes[j]
            r = index.get(b)
            if r is None:
                r = index[b] = len(index)
            rows[j] = r
        if len(index) > self.table.shape[1]:
            grow = max(len(index), 2 * self.table.shape[1]) - self.table.shape[1]
            pad = np.full((self.k, grow, self.spec.n_actions), self.config.init_value)
            self.table = np.concatenate([self.table, pad], axis=1)
            self.visited = np.concatenate([self.visited, np.zeros((self.k, grow), bool)], axis=1)
        return rows

    def epsilons(self) -> np.ndarray:
        """Exploration rate of each lane's current episode."""
        c = self.config
        return np.array(
            [
                linear_schedule(c.epsilon_start, c.epsilon_end, c.epsilon_decay_episodes, int(e))
                for e in self.episodes
            ]
        )

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """ε-greedy actions with random tie-breaking, each lane drawing from its own RNG."""
        rows = self._rows(obs)
        q = self.table[np.arange(self.k), rows]
        if not explore:
            return np.argmax(q, axis=1)
        actions = np.empty(self.k, dtype=np.int64)
        n = self.spec.n_actions
        for j, (rng, eps) in enumerate(zip(self.rngs, self.epsilons())):
            if rng.random() < eps:
                actions[j] = rng.integers(n)
                continue
            best = np.flatnonzero(q[j] == q[j].max())
            actions[j] = best[0] if len(best) == 1 else rng.choice(best)
        return actions

    def observe(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """One Q-learning update per lane (a termination does not bootstrap)."""
        lanes = np.arange(self.k)
        s = self._rows(obs)
        fresh = ~self.visited[lanes, s]
        if fresh.any():
            for j in np.flatnonzero(fresh):
                self.order[j].append(int(s[j]))
            self.visited[lanes, s] = True
        s_next = self._rows(next_obs)
        best_next = self.table[lanes, s_next].max(axis=1)
        r = np.asarray(rewards, dtype=np.float64)
        target = np.where(terminated, r, r + self.config.gamma * best_next)
        td = target - self.table[lanes, s, actions]
        self.table[lanes, s, actions] += self.config.alpha * td
        self.steps += 1
        self._abs_td += np.abs(td)
        self._updates += 1

    def end_episode(self, lanes: np.ndarray) -> list[dict[str, float]]:
        """Close the episodes of `lanes`: ε, mean |TD error| and table size of each."""
        eps = self.epsilons()
        out = []
        for j in lanes:
            n = self._updates[j]
            out.append(
                {
                    "epsilon": float(eps[j]),
                    "td_error": float(self._abs_td[j] / n) if n else math.nan,
                    "states": float(len(self.order[j])),
                }
            )
            self.episodes[j] += 1
            self._abs_td[j] = 0.0
            self._updates[j] = 0
        return out

    def keep(self, lanes: np.ndarray) -> None:
        """Go on with only `lanes` (indices into the current lanes, in order)."""
        lanes = np.asarray(lanes, dtype=np.int64)
        self.seeds = [self.seeds[j] for j in lanes]
        self.specs = [self.specs[j] for j in lanes]
        self._sizes = [self._sizes[j] for j in lanes]
        self.rngs = [self.rngs[j] for j in lanes]
        self.order = [self.order[j] for j in lanes]
        for name in ("table", "visited", "episodes", "_abs_td", "_updates", "_scale"):
            setattr(self, name, getattr(self, name)[lanes])

    def lane_agent(self, j: int) -> QLearningAgent:
        """An ordinary QLearningAgent holding lane j's table, counters and RNG."""
        agent = QLearningAgent(self.specs[j], self.config, seed=self.seeds[j], algo=self.algo)
        keys = list(self.index)
        agent.table = {keys[r][:-2]: self.table[j, r].copy() for r in self.order[j]}
        agent.episodes, agent.steps = int(self.episodes[j]), self.steps
        agent.rng.bit_generator.state = self.rngs[j].bit_generator.state
        return agent
