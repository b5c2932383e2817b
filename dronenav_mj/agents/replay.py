"""Replay memory for DQN: n-step windows, a uniform buffer and a proportional prioritized one.

Every stored transition is `(obs, action, R, next_obs, done, discount)` with the n-step
return `R = r_0 + γ r_1 + … + γ^(k-1) r_(k-1)`, `discount = γ^k` for the `k` rewards actually
summed, and `done` = the window ended in a termination. The TD target of any stored
transition is then `R + discount · (1 − done) · V(next_obs)`, for plain DQN (n = 1) as well.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

Transition = tuple[np.ndarray, int, float, np.ndarray, bool, float]
"""(obs, action, R, next_obs, done, discount) as the n-step accumulator emits it."""


class Batch(NamedTuple):
    """A sampled mini-batch as numpy arrays (turn into tensors with torch.from_numpy)."""

    obs: np.ndarray  # (B, obs_dim) float32
    actions: np.ndarray  # (B,) int64
    rewards: np.ndarray  # (B,) float32, the n-step return R
    next_obs: np.ndarray  # (B, obs_dim) float32
    dones: np.ndarray  # (B,) float32, 1.0 where the window ended in a termination
    discounts: np.ndarray  # (B,) float32, γ^k
    indices: np.ndarray  # (B,) int64 buffer slots (for priority updates)
    weights: np.ndarray  # (B,) float32 importance weights (ones when uniform)


# ---------------------------------------------------------------- n-step returns


class NStepAccumulator:
    """Turns one episode's 1-step transitions into n-step ones, cut at the episode's end."""

    def __init__(self, n: int, gamma: float) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n_step must be a positive integer, got {n!r}")
        self.n = n
        self.gamma = float(gamma)
        self._obs: list[np.ndarray] = []
        self._actions: list[int] = []
        self._rewards: list[float] = []
        self._last_next_obs: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self._rewards)

    def push(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        explored: bool = False,
    ) -> list[Transition]:
        """Add a step; return the transitions it completes (all pending ones at an episode end).

        `explored` says the step's action was not the greedy one: the open windows then end
        before it and bootstrap from `obs` (Watkins's cut), so that no stored return carries
        the rewards of an exploratory action that the greedy policy would not take.
        """
        if self.n == 1:
            return [(obs, action, reward, next_obs, bool(terminated), self.gamma)]
        out = self._drain(obs, False) if explored and self._rewards else []
        self._obs.append(np.array(obs, dtype=np.float32))
        self._actions.append(int(action))
        self._rewards.append(float(reward))
        self._last_next_obs = next_obs
        if terminated or truncated:
            return out + self._drain(next_obs, bool(terminated))
        if len(self._rewards) < self.n:
            return out
        ret = 0.0
        for r in reversed(self._rewards):
            ret = r + self.gamma * ret
        out.append((self._obs[0], self._actions[0], ret, next_obs, False, self.gamma**self.n))
        del self._obs[0], self._actions[0], self._rewards[0]
        return out

    def flush(self) -> list[Transition]:
        """Windows still open when an episode stops without a flag: bootstrap like a truncation."""
        if not self._rewards or self._last_next_obs is None:
            self.clear()
            return []
        return self._drain(self._last_next_obs, False)

    def clear(self) -> None:
        """Drop the open windows."""
        self._obs.clear()
        self._actions.clear()
        self._rewards.clear()
        self._last_next_obs = None

    def _drain(self, next_obs: np.ndarray, done: bool) -> list[Transition]:
        out: list[Transition] = []
        ret = 0.0
        for j in range(len(self._rewards) - 1, -1, -1):
            ret = self._rewards[j] + self.gamma * ret
            k = len(self._rewards) - j
            out.append((self._obs[j], self._actions[j], ret, next_obs, done, self.gamma**k))
        out.reverse()
        self.clear()
        return out

    def state_dict(self) -> dict[str, Any]:
        """The open windows (checkpoint-safe)."""
        if not self._rewards:
            return {"obs": None, "actions": [], "rewards": [], "last_next_obs": None}
        return {
            "obs": torch.from_numpy(np.stack(self._obs)),
            "actions": list(self._actions),
            "rewards": list(self._rewards),
            "last_next_obs": torch.from_numpy(np.array(self._last_next_obs, dtype=np.float32)),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from state_dict()."""
        self.clear()
        if not state["rewards"]:
            return
        self._obs = [row.copy() for row in state["obs"].numpy()]
        self._actions = [int(a) for a in state["actions"]]
        self._rewards = [float(r) for r in state["rewards"]]
        self._last_next_obs = state["last_next_obs"].numpy().copy()


# ---------------------------------------------------------------- uniform replay


class ReplayBuffer:
    """A ring buffer of transitions in preallocated numpy arrays, sampled uniformly."""

    _FIELDS = ("obs", "actions", "rewards", "next_obs", "dones", "discounts")

    def __init__(self, capacity: int, obs_dim: int, rng: np.random.Generator) -> None:
        if capacity < 1:
            raise ValueError(f"buffer capacity must be positive, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.rng = rng
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.dones = np.zeros(capacity, dtype=np.float32)
        self.discounts = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0
        self._ones: np.ndarray = np.ones(0, dtype=np.float32)

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        done: bool,
        discount: float,
    ) -> int:
        """Store one transition, overwriting the oldest when full; return its slot."""
        i = self.pos
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.next_obs[i] = next_obs
        self.dones[i] = done
        self.discounts[i] = discount
        self.pos = (i + 1) % self.capacity
        if self.size < self.capacity:
            self.size += 1
        return i

    def sample(self, batch_size: int) -> Batch:
        """`batch_size` transitions drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, size=batch_size)
        if len(self._ones) != batch_size:
            self._ones = np.ones(batch_size, dtype=np.float32)
        return self._gather(idx, self._ones)

    def _gather(self, idx: np.ndarray, weights: np.ndarray) -> Batch:
        return Batch(
            self.obs[idx],
            self.actions[idx],
            self.rewards[idx],
            self.next_obs[idx],
            self.dones[idx],
            self.discounts[idx],
            idx,
            weights,
        )

    def state_dict(self) -> dict[str, Any]:
        """The stored transitions as tensors plus the ring position (checkpoint-safe)."""
        state: dict[str, Any] = {
            name: torch.from_numpy(getattr(self, name)[: self.size].copy()) for name in self._FIELDS
        }
        state.update(capacity=self.capacity, pos=self.pos, size=self.size)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from state_dict() of a buffer of the same capacity and obs size."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(
                f"replay buffer capacity {state['capacity']} in the checkpoint, {self.capacity} here"
            )
        size = int(state["size"])
        for name in self._FIELDS:
            values = state[name].numpy()
            if values.shape[0] != size or values.shape[1:] != getattr(self, name).shape[1:]:
                raise ValueError(f"replay buffer field {name!r} has shape {tuple(values.shape)}")
            getattr(self, name)[:size] = values
        self.size = size
        self.pos = int(state["pos"])


# ---------------------------------------------------------------- prioritized replay


class SumTree:
    """Binary tree over `capacity` non-negative priorities: O(log n) update and prefix search."""

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.leaves = 1 << max(0, (self.capacity - 1).bit_length())  # a power of two ≥ capacity
        self.depth = self.leaves.bit_length() - 1
        self.tree = np.zeros(2 * self.leaves, dtype=np.float64)  # root at 1, leaves at leaves..

    @property
    def total(self) -> float:
        """Sum of all priorities."""
        return float(self.tree[1])

    def get(self, indices: np.ndarray) -> np.ndarray:
        """Priorities at `indices`."""
        return self.tree[np.asarray(indices) + self.leaves]

    def set(self, index: int, priority: float) -> None:
        """Set one priority and the sums above it."""
        tree = self.tree
        node = index + self.leaves
        tree[node] = priority
        node //= 2
        while node >= 1:
            tree[node] = tree[2 * node] + tree[2 * node + 1]
            node //= 2

    def update(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Set many priorities (a repeated index keeps its last value) and the sums above them."""
        nodes = np.asarray(indices, dtype=np.int64) + self.leaves
        self.tree[nodes] = priorities
        for _ in range(self.depth):
            nodes //= 2  # repeated parents recompute the same sum, so duplicates are harmless
            self.tree[nodes] = self.tree[2 * nodes] + self.tree[2 * nodes + 1]

    def find(self, values: np.ndarray) -> np.ndarray:
        """For each v in [0, total): the leaf i with prefix(i) ≤ v < prefix(i) + p_i."""
        v = np.array(values, dtype=np.float64)
        nodes = np.ones(len(v), dtype=np.int64)
        for _ in range(self.depth):
            left = 2 * nodes
            left_sum = self.tree[left]
            right = v >= left_sum
            v -= left_sum * right
            nodes = left + right
        return nodes - self.leaves


class PrioritizedReplayBuffer(ReplayBuffer):
    """Proportional prioritized replay (Schaul et al. 2016): P(i) ∝ p_i^α, weights (N·P(i))^-β.

    New transitions get the largest priority seen so far; importance weights are divided by
    their maximum within the batch, so they lie in (0, 1].
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        rng: np.random.Generator,
        alpha: float = 0.6,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(capacity, obs_dim, rng)
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.tree = SumTree(capacity)
        self.max_priority = 1.0

    def add(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        done: bool,
        discount: float,
    ) -> int:
        """Store a transition with the maximum priority so far; return its slot."""
        i = super().add(obs, action, reward, next_obs, done, discount)
        self.tree.set(i, self.max_priority**self.alpha)
        return i

    def sample(self, batch_size: int, beta: float = 1.0) -> Batch:  # type: ignore[override]
        """A stratified proportional sample with importance weights for exponent `beta`."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        total = self.tree.total
        segment = total / batch_size
        values = (np.arange(batch_size) + self.rng.random(batch_size)) * segment
        idx = np.minimum(self.tree.find(values), self.size - 1)  # float round-off at the edge
        probs = self.tree.get(idx) / total
        weights = (self.size * probs) ** -beta
        weights /= weights.max()
        return self._gather(idx, weights.astype(np.float32))

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Set the priorities of sampled slots to (|δ| + eps)."""
        priorities = np.abs(np.asarray(td_errors, dtype=np.float64)) + self.eps
        self.tree.update(indices, priorities**self.alpha)
        self.max_priority = max(self.max_priority, float(priorities.max()))

    def state_dict(self) -> dict[str, Any]:
        """Transitions, their priorities and the running maximum."""
        state = super().state_dict()
        state["priorities"] = torch.from_numpy(self.tree.get(np.arange(self.size)))
        state["max_priority"] = self.max_priority
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from state_dict()."""
        super().load_state_dict(state)
        self.tree = SumTree(self.capacity)
        self.tree.update(np.arange(self.size), state["priorities"].numpy())
        self.max_priority = float(state["max_priority"])
