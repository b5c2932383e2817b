"""DQN with its options in one place: double targets, dueling head, prioritized replay, n-step.

Read top to bottom: the config, the Q-network, the TD target, then the agent (act → observe →
learn → sync target). Single observations are scored in numpy through zero-copy views of the
online weights, which is far cheaper than a torch call per env step.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dronenav_mj.agents.base import (
    CheckpointError,
    EnvSpec,
    check_spec,
    config_to_dict,
    linear_schedule,
)
from dronenav_mj.agents.replay import NStepAccumulator, PrioritizedReplayBuffer, ReplayBuffer

LOSSES = ("mse", "huber")


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters; every option of the family is a field here.

    Network: `hidden` ReLU layers (the paper's two-layer MLP), trained with Adam (`lr`) on
    the `loss` between Q(s, a) and the TD target ("mse" as in the paper, or "huber"), with the
    gradient norm clipped to `max_grad_norm` (0 disables clipping).

    Schedule, all counted in env steps: no learning before `learning_starts`; then every
    `train_freq` steps, `gradient_steps` updates on `batch_size` samples. The target network
    is refreshed every `target_update_interval` steps: a hard copy when `tau` = 1, else
    θ⁻ ← (1 − τ)·θ⁻ + τ·θ. ε decays linearly from `epsilon_start` to `epsilon_end` over
    `epsilon_decay_steps` steps.

    Options: `double` (the online net picks the next action, the target net scores it),
    `dueling` (value and mean-subtracted advantage streams), `per` (proportional prioritized
    replay with exponent `per_alpha`; β anneals linearly from `per_beta_start` to
    `per_beta_end` over `per_beta_steps` steps; priorities are |δ| + `per_eps`), and
    `n_step` returns (cut at episode ends: terminations do not bootstrap, truncations do;
    with `n_step_cut` also before each exploratory action, Watkins's cut, so that a stored
    return never holds the rewards of a random move the greedy policy would not make).

    Defaults give DQN its best honest chance on 10×10 maps with 400-step episodes, chosen on
    3 seeds of paper10 (relative obs) without tuning to one. A fixed-goal map is an
    exploration problem: ε-random moves mostly end in collisions near the start, and what
    finds the goal is the greedy policy turning away from the loops it has already walked,
    whose values fall as TD updates reach them (zero-initialised outputs are optimistic
    under the −0.1 step cost). Hence a short ε decay (3,000 steps) and a target sync every
    100 steps, with one update per step on batches of 64. γ = 0.95 because with γ = 0.99
    wandering forever is worth −0.1/(1 − γ) ≈ −10, the same as a collision, and nets
    (n-step ones especially) learn to crash; at 0.95 wandering is worth −2 while a goal 22
    moves away is still worth ≈ +1.9. n-step returns are off by default; uncut ones
    (`n_step_cut=False`) carry the collisions of random moves back into the states before
    them, and on paper10 an n = 3 agent then loops and never finds the goal. With the `paper` observation
    on a map whose optimum detours from the Manhattan line, the net cannot tell blocked
    neighbours apart and exploration rarely reaches the goal at all.
    """

    hidden: tuple[int, ...] = (64, 64)
    """Widths of the ReLU hidden layers of the Q-network (the paper's two-layer MLP)."""
    lr: float = 1e-3
    """Adam step size."""
    gamma: float = 0.95
    """Discount factor of the TD target."""
    batch_size: int = 64
    """Transitions sampled from the replay buffer per gradient step."""
    buffer_size: int = 50_000
    """Capacity of the replay buffer (transitions)."""
    learning_starts: int = 1_000
    """Env steps of pure collection before the first gradient step."""
    train_freq: int = 1
    """Env steps between learning phases."""
    gradient_steps: int = 1
    """Gradient steps per learning phase."""
    target_update_interval: int = 100
    """Env steps between target-network updates."""
    tau: float = 1.0
    """Target update rate: 1 = hard copy, else θ⁻ ← (1 − τ)·θ⁻ + τ·θ."""
    epsilon_start: float = 1.0
    """ε of the ε-greedy policy at the first step."""
    epsilon_end: float = 0.05
    """ε after the decay (held from then on)."""
    epsilon_decay_steps: int = 3_000
    """Env steps over which ε decays linearly from epsilon_start to epsilon_end."""
    loss: str = "mse"
    """TD loss: "mse" (the paper) or "huber"."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip (0 disables clipping)."""
    double: bool = False
    """Double DQN: the online net picks the next action, the target net scores it."""
    dueling: bool = False
    """Dueling head: value and mean-subtracted advantage streams."""
    per: bool = False
    """Proportional prioritized replay (sum-tree) instead of uniform sampling."""
    per_alpha: float = 0.6
    """Priority exponent α of prioritized replay."""
    per_beta_start: float = 0.4
    """Importance-sampling exponent β at the first step."""
    per_beta_end: float = 1.0
    """β after its linear anneal."""
    per_beta_steps: int = 100_000
    """Env steps over which β anneals from per_beta_start to per_beta_end."""
    per_eps: float = 1e-6
    """Added to |δ| so that every priority is positive."""
    n_step: int = 1
    """n of n-step returns (cut at episode ends; terminations do not bootstrap)."""
    n_step_cut: bool = True
    """End open n-step windows before an exploratory action (Watkins's cut)."""

    def __post_init__(self) -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden must be one or more positive sizes, got {self.hidden}")
        for name in (
            "batch_size",
            "buffer_size",
            "train_freq",
            "gradient_steps",
            "target_update_interval",
            "n_step",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        for name in ("learning_starts", "epsilon_decay_steps", "per_beta_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be ≥ 0, got {getattr(self, name)}")
        if self.lr <= 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        for name in ("gamma", "epsilon_start", "epsilon_end", "per_beta_start", "per_beta_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {self.loss!r}")
        if self.max_grad_norm < 0 or self.per_alpha < 0 or self.per_eps <= 0:
            raise ValueError("max_grad_norm and per_alpha must be ≥ 0, per_eps > 0")


class QNetwork(nn.Module):
    """MLP Q(s, ·): ReLU hidden layers, then a linear head or dueling value/advantage streams."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: tuple[int, ...], dueling: bool):
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_dim
        for size in hidden:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        self.trunk = nn.Sequential(*layers)
        self.dueling = dueling
        if dueling:
            self.value = nn.Linear(width, 1)
            self.advantage = nn.Linear(width, n_actions)
        else:
            self.head = nn.Linear(width, n_actions)

    def streams(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Dueling only: V(s) of shape (B, 1) and the mean-subtracted advantages (B, A)."""
        z = self.trunk(x)
        adv = self.advantage(z)
        return self.value(z), adv - adv.mean(dim=1, keepdim=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.dueling:
            return self.head(self.trunk(x))
        value, adv = self.streams(x)
        return value + adv


class NumpyGreedy:
    """argmax_a Q(obs, a) for one observation, in numpy on zero-copy views of the weights."""

    def __init__(self, net: QNetwork) -> None:
        linears = [m for m in net.trunk if isinstance(m, nn.Linear)]
        # Q = V + A − mean(A) has the argmax of A, so a dueling net needs only its advantages.
        linears.append(net.advantage if net.dueling else net.head)
        self.layers = [(m.weight.detach().numpy(), m.bias.detach().numpy()) for m in linears]

    def __call__(self, obs: np.ndarray) -> int:
        h = np.asarray(obs, dtype=np.float32)
        for w, b in self.layers[:-1]:
            h = np.maximum(_matvec(w, h) + b, 0.0)
        w, b = self.layers[-1]
        return int(np.argmax(_matvec(w, h) + b))


def _matvec(w: np.ndarray, h: np.ndarray) -> np.ndarray:
    """w @ h in a fixed order (numpy's pairwise row sums), not by the CPU's BLAS kernel."""
    return (w * h).sum(axis=1)


def stacked_greedy(layers: list[tuple[np.ndarray, np.ndarray]], obs: np.ndarray) -> np.ndarray:
    """argmax_a Q(obs_j, a) of B nets at once: `layers` as NumpyGreedy's with a leading net
    axis (weights (B, out, in), biases (B, out)), `obs` (B, obs_dim). Row j is NumpyGreedy's
    action of net j: the same products, summed row by row in the same order."""
    h = np.asarray(obs, dtype=np.float32)
    for w, b in layers[:-1]:
        h = np.maximum((w * h[:, None, :]).sum(axis=2) + b, 0.0)
    w, b = layers[-1]
    return np.argmax((w * h[:, None, :]).sum(axis=2) + b, axis=1)


def td_target(
    q_next_target: torch.Tensor,
    rewards: torch.Tensor,
    discounts: torch.Tensor,
    dones: torch.Tensor,
    q_next_online: torch.Tensor | None = None,
) -> torch.Tensor:
    """R + γ^k·(1 − done)·Q⁻(s', a*); a* = argmax Q⁻(s') (DQN) or argmax Q(s') (double)."""
    if q_next_online is None:
        next_value = q_next_target.max(dim=1).values
    else:
        best = q_next_online.argmax(dim=1, keepdim=True)
        next_value = q_next_target.gather(1, best).squeeze(1)
    return rewards + discounts * (1.0 - dones) * next_value


def _adam(params: Any, lr: float) -> torch.optim.Adam:
    """Adam, fused (one kernel for all parameters) where this torch build supports it on CPU."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


class DQNAgent:
    """ε-greedy DQN with experience replay and a target network (options in DQNConfig)."""

    def __init__(
        self,
        spec: EnvSpec,
        config: DQNConfig | None = None,
        seed: int = 0,
        algo: str = "dqn",
    ) -> None:
        self.algo = algo
        self.spec = spec
        self.config = cfg = config or DQNConfig()
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)  # ε-greedy and replay sampling
        with torch.random.fork_rng(devices=[]):  # weight init only; global RNG untouched
            torch.manual_seed(self.seed)
            self.online = QNetwork(spec.obs_dim, spec.n_actions, cfg.hidden, cfg.dueling)
        self.target = copy.deepcopy(self.online).requires_grad_(False)
        self.optimizer = _adam(self.online.parameters(), cfg.lr)
        self._params = list(self.online.parameters())
        self._greedy = NumpyGreedy(self.online)
        if cfg.per:
            self.buffer: ReplayBuffer = PrioritizedReplayBuffer(
                cfg.buffer_size, spec.obs_dim, self.rng, cfg.per_alpha, cfg.per_eps
            )
        else:
            self.buffer = ReplayBuffer(cfg.buffer_size, spec.obs_dim, self.rng)
        self.nstep = NStepAccumulator(cfg.n_step, cfg.gamma)
        self._explored = False  # whether the last act() explored (ends open n-step windows)
        self.steps = 0
        self.updates = 0
        self.episodes = 0
        self._loss_sum = 0.0
        self._loss_count = 0

    # ------------------------------------------------------------ acting

    @property
    def single_stream(self) -> bool:
        """n-step windows assume consecutive transitions of one episode (fit_vector refuses B > 1)."""
        return self.config.n_step > 1

    @property
    def epsilon(self) -> float:
        """Exploration rate at the current env step."""
        c = self.config
        return linear_schedule(c.epsilon_start, c.epsilon_end, c.epsilon_decay_steps, self.steps)

    @property
    def beta(self) -> float:
        """Importance-sampling exponent of prioritized replay at the current env step."""
        c = self.config
        return linear_schedule(c.per_beta_start, c.per_beta_end, c.per_beta_steps, self.steps)

    def act(self, obs: np.ndarray, explore: bool = True) -> int:
        """ε-greedy action (greedy when explore=False)."""
        self._explored = explore and self.rng.random() < self.epsilon
        if self._explored:
            return int(self.rng.integers(self.spec.n_actions))
        return self._greedy(obs)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q-values of a batch (B, obs_dim) or a single observation, from the online net."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        with torch.no_grad():
            return (
                self.online(x.reshape(-1, self.spec.obs_dim))
                .numpy()
                .reshape(*x.shape[:-1], self.spec.n_actions)
            )

    # ------------------------------------------------------------ learning

    def observe(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> None:
        """Store the step (as n-step windows complete), then learn and sync on schedule."""
        explored = self._explored and self.config.n_step_cut
        self._explored = False
        for transition in self.nstep.push(
            obs, action, reward, next_obs, terminated, truncated, explored
        ):
            self.buffer.add(*transition)
        self.steps += 1
        cfg = self.config
        if (
            self.steps > cfg.learning_starts
            and self.steps % cfg.train_freq == 0
            and len(self.buffer) >= cfg.batch_size
        ):
            for _ in range(cfg.gradient_steps):
                self._learn()
        if self.steps % cfg.target_update_interval == 0:
            self._sync_target()

    def _learn(self) -> None:
        cfg = self.config
        if cfg.per:
            batch = self.buffer.sample(cfg.batch_size, self.beta)  # type: ignore[call-arg]
        else:
            batch = self.buffer.sample(cfg.batch_size)
        obs = torch.from_numpy(batch.obs)
        next_obs = torch.from_numpy(batch.next_obs)
        with torch.no_grad():
            target = td_target(
                self.target(next_obs),
                torch.from_numpy(batch.rewards),
                torch.from_numpy(batch.discounts),
                torch.from_numpy(batch.dones),
                self.online(next_obs) if cfg.double else None,
            )
        q = self.online(obs).gather(1, torch.from_numpy(batch.actions).unsqueeze(1)).squeeze(1)
        if cfg.loss == "mse":
            per_sample = F.mse_loss(q, target, reduction="none")
        else:
            per_sample = F.smooth_l1_loss(q, target, reduction="none")
        if cfg.per:
            loss = (torch.from_numpy(batch.weights) * per_sample).mean()
        else:
            loss = per_sample.mean()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm > 0:
            nn.utils.clip_grad_norm_(self._params, cfg.max_grad_norm)
        self.optimizer.step()
        if cfg.per:
            td_errors = (target - q).detach().numpy()
            self.buffer.update_priorities(batch.indices, td_errors)  # type: ignore[attr-defined]
        self.updates += 1
        self._loss_sum += loss.item()
        self._loss_count += 1

    def _sync_target(self) -> None:
        tau = self.config.tau
        with torch.no_grad():
            for t, p in zip(self.target.parameters(), self._params):
                if tau == 1.0:
                    t.copy_(p)
                else:
                    t.lerp_(p, tau)

    def end_episode(self) -> dict[str, float]:
        """Close the episode: ε, mean loss of its updates (nan if none), updates so far."""
        for transition in self.nstep.flush():
            self.buffer.add(*transition)
        stats = {
            "epsilon": self.epsilon,
            "loss": self._loss_sum / self._loss_count if self._loss_count else math.nan,
            "updates": float(self.updates),
        }
        if self.config.per:
            stats["beta"] = self.beta
        self.episodes += 1
        self._loss_sum = 0.0
        self._loss_count = 0
        return stats

    # ------------------------------------------------------------ checkpoints

    def state_dict(self, full: bool = False) -> dict[str, Any]:
        """Config, spec, counters and online weights; `full` adds all state for a bit-exact resume.

        The full state adds the target net, the optimizer, the replay buffer, open n-step
        windows, the numpy RNG state and the running loss. Torch RNG is used only for the
        weight init (under fork_rng), so there is no torch RNG state to carry.
        """
        state: dict[str, Any] = {
            "algo": self.algo,
            "spec": self.spec.to_dict(),
            "config": config_to_dict(self.config),
            "seed": self.seed,
            "steps": self.steps,
            "updates": self.updates,
            "episodes": self.episodes,
            "online": {k: v.clone() for k, v in self.online.state_dict().items()},
        }
        if full:
            state.update(
                target={k: v.clone() for k, v in self.target.state_dict().items()},
                optimizer=copy.deepcopy(self.optimizer.state_dict()),
                buffer=self.buffer.state_dict(),
                nstep=self.nstep.state_dict(),
                rng=self.rng.bit_generator.state,
                loss_sum=self._loss_sum,
                loss_count=self._loss_count,
            )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from state_dict(); CheckpointError naming what does not fit."""
        check_spec(state.get("spec"), self.spec)
        try:
            self.online.load_state_dict(state["online"])
            self.target.load_state_dict(state.get("target", state["online"]))
            self.steps = int(state["steps"])
            self.updates = int(state["updates"])
            self.episodes = int(state["episodes"])
            if "optimizer" in state:
                self.optimizer.load_state_dict(state["optimizer"])
                self.buffer.load_state_dict(state["buffer"])
                self.nstep.load_state_dict(state["nstep"])
                self.rng.bit_generator.state = state["rng"]
                self._loss_sum = float(state["loss_sum"])
                self._loss_count = int(state["loss_count"])
        except (KeyError, AttributeError, TypeError, ValueError, RuntimeError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CheckpointError(f"checkpoint does not fit this {self.algo} ({first})") from None
        self._greedy = NumpyGreedy(self.online)
