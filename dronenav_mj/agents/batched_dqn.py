"""K independent DQN learners of one architecture trained in lockstep: stacked weights, one
batched forward/backward per update, per-run Adam state, clipping, target nets, ε and replay.

Each run's numbers are those of a DQNAgent with the same seed fed the same transitions: the
batched matmuls compute every run's slice exactly as a single matmul does, every reduction is
per run, and Adam is element-wise. Fused Adam runs vector code on blocks of 16 floats and
scalar code on a tensor's tail, so a parameter whose per-run size is not a multiple of 16
(a 4-unit output bias, say) is kept as one leaf tensor per run — then every element takes the
same code path as in a single run. Lanes can be dropped (`keep`) when their runs finish.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.dqn import DQNAgent, DQNConfig, QNetwork, td_target
from dronenav_mj.agents.replay import NStepAccumulator, PrioritizedReplayBuffer, ReplayBuffer

ADAM_BLOCK = 16
"""Floats per fused-Adam work unit; per-run sizes that are multiples of it are stacked."""


def lockstep_problem(config: DQNConfig) -> str | None:
    """Why runs of this config cannot share updates (None when they can)."""
    if config.n_step > 1 and config.learning_starts + 2 - config.n_step < config.batch_size:
        return (
            "n-step windows make replay sizes differ between runs before learning starts "
            f"(needs learning_starts ≥ batch_size + n_step - 2 = "
            f"{config.batch_size + config.n_step - 2})"
        )
    return None


def _linear(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """x·wᵀ + b for stacked x (K, B, in), w (K, out, in), b (K, out), as F.linear per lane."""
    if w.shape[1] == 1:  # one-unit layers (the dueling value): bmm rounds them unlike mm
        return torch.stack([F.linear(x[j], w[j], b[j]) for j in range(len(w))])
    return torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))


class BatchedDQN:
    """K DQN learners (one per seed) with one batched update per step; lanes = runs."""

    def __init__(
        self, specs: list[EnvSpec], config: DQNConfig, seeds: list[int], algo: str = "dqn"
    ) -> None:
        problem = lockstep_problem(config)
        if problem:
            raise ValueError(f"{algo} cannot train in lockstep: {problem}")
        self.algo = algo
        self.specs = list(specs)
        self.spec = spec = specs[0]
        if any((s.obs_dim, s.n_actions) != (spec.obs_dim, spec.n_actions) for s in specs):
            raise ValueError("the runs of a lockstep group need one observation and action size")
        self.config = cfg = config
        self.seeds = [int(s) for s in seeds]
        k = len(self.seeds)
        self.rngs = [np.random.default_rng(s) for s in self.seeds]
        nets = []
        for s in self.seeds:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(s)
                nets.append(QNetwork(spec.obs_dim, spec.n_actions, cfg.hidden, cfg.dueling))
        self.names = [name for name, _ in nets[0].named_parameters()]
        self._n_hidden = len(cfg.hidden)
        stacked = [
            torch.stack([p.detach() for p in group]).contiguous()
            for group in zip(*(n.parameters() for n in nets))
        ]
        self._set_params(stacked)
        self.target = [p.clone() for p in stacked]
        self._optimizer_state(None)
        self.steps = 0
        self.updates = 0
        self.episodes = np.zeros(k, dtype=np.int64)
        self._loss_sum = np.zeros(k)
        self._loss_count = np.zeros(k, dtype=np.int64)
        self._make_replay(k)

    # ------------------------------------------------------------ parameters

    def _set_params(self, stacked: list[torch.Tensor]) -> None:
        """Weights of all lanes: `data[i]` (K, ...) holds parameter i of every lane."""
        self.data = stacked
        self._leaves: list[torch.Tensor | list[torch.Tensor]] = []
        for d in stacked:
            if d[0].numel() % ADAM_BLOCK == 0:
                self._leaves.append(d.requires_grad_(True))
            else:  # one leaf per lane, sharing the stacked storage
                self._leaves.append([d[j].detach().requires_grad_(True) for j in range(len(d))])
        self._adam_params = [
            p for leaf in self._leaves for p in (leaf if isinstance(leaf, list) else [leaf])
        ]
        self._np = [d.detach().numpy() for d in stacked]

    def _optimizer_state(self, state: list[dict[str, torch.Tensor]] | None) -> None:
        self.optimizer = torch.optim.Adam(self._adam_params, lr=self.config.lr, fused=True)
        if state is not None:
            for p, s in zip(self._adam_params, state):
                self.optimizer.state[p] = s

    def _params(self) -> list[torch.Tensor]:
        """The stacked parameters as autograd tensors (per-lane leaves stacked)."""
        return [leaf if not isinstance(leaf, list) else torch.stack(leaf) for leaf in self._leaves]

    def _forward(self, params: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """Q-values (K, B, A) of observations (K, B, obs_dim), as QNetwork.forward per lane."""
        h = x
        for i in range(self._n_hidden):
            h = _linear(h, params[2 * i], params[2 * i + 1]).relu()
        head = params[2 * self._n_hidden :]
        if not self.config.dueling:
            return _linear(h, head[0], head[1])
        value = _linear(h, head[0], head[1])
        adv = _linear(h, head[2], head[3])
        return value + (adv - adv.mean(dim=2, keepdim=True))

    @property
    def k(self) -> int:
        """Number of lanes (runs) still trained."""
        return len(self.seeds)

    # ------------------------------------------------------------ replay

    def _make_replay(self, k: int) -> None:
        cfg, dim = self.config, self.spec.obs_dim
        cap = cfg.buffer_size
        self.r_obs = np.zeros((k, cap, dim), dtype=np.float32)
        self.r_next = np.zeros((k, cap, dim), dtype=np.float32)
        self.r_actions = np.zeros((k, cap), dtype=np.int64)
        self.r_rewards = np.zeros((k, cap), dtype=np.float32)
        self.r_dones = np.zeros((k, cap), dtype=np.float32)
        self.r_discounts = np.zeros((k, cap), dtype=np.float32)
        self._rows = np.arange(k)
        """Row of the replay arrays of each current lane (rows of dropped lanes stay unused)."""
        if cfg.per:
            self.buffers: list[ReplayBuffer] = [
                PrioritizedReplayBuffer(1, dim, rng, cfg.per_alpha, cfg.per_eps)
                for rng in self.rngs
            ]
        else:
            self.buffers = [ReplayBuffer(1, dim, rng) for rng in self.rngs]
        for j, buf in enumerate(self.buffers):
            self._view(j, buf)
            if cfg.per:
                from dronenav_mj.agents.replay import SumTree

                buf.tree = SumTree(cap)  # type: ignore[attr-defined]
        self.nsteps = [NStepAccumulator(cfg.n_step, cfg.gamma) for _ in range(k)]

    def _view(self, j: int, buf: ReplayBuffer) -> None:
        """Point lane j's buffer at its row of the stacked replay arrays."""
        buf.capacity = self.config.buffer_size
        buf.obs, buf.next_obs = self.r_obs[j], self.r_next[j]
        buf.actions, buf.rewards = self.r_actions[j], self.r_rewards[j]
        buf.dones, buf.discounts = self.r_dones[j], self.r_discounts[j]

    def _store(self, obs, actions, rewards, next_obs, terminated, truncated) -> None:
        cfg = self.config
        if cfg.n_step == 1 and not cfg.per:
            pos, rows = self.buffers[0].pos, self._rows
            self.r_obs[rows, pos] = obs
            self.r_actions[rows, pos] = actions
            self.r_rewards[rows, pos] = rewards
            self.r_next[rows, pos] = next_obs
            self.r_dones[rows, pos] = terminated
            self.r_discounts[rows, pos] = cfg.gamma
            nxt, size = (pos + 1) % cfg.buffer_size, min(self.buffers[0].size + 1, cfg.buffer_size)
            for buf in self.buffers:
                buf.pos, buf.size = nxt, size
            return
        explored = getattr(self, "_explored", None)
        cut = explored is not None and cfg.n_step_cut
        self._explored = None
        for j, (buf, acc) in enumerate(zip(self.buffers, self.nsteps)):
            for tr in acc.push(
                obs[j],
                int(actions[j]),
                float(rewards[j]),
                next_obs[j],
                bool(terminated[j]),
                bool(truncated[j]),
                bool(cut and explored[j]),
            ):
                buf.add(*tr)

    def _sample(self) -> tuple[Any, ...]:
        cfg, b = self.config, self.config.batch_size
        if cfg.per:
            beta = self.beta
            batches = [buf.sample(b, beta) for buf in self.buffers]  # type: ignore[call-arg]
            return tuple(np.stack(field) for field in zip(*batches))
        idx = np.stack([buf.rng.integers(0, buf.size, size=b) for buf in self.buffers])
        rows = self._rows[:, None]
        return (
            self.r_obs[rows, idx],
            self.r_actions[rows, idx],
            self.r_rewards[rows, idx],
            self.r_next[rows, idx],
            self.r_dones[rows, idx],
            self.r_discounts[rows, idx],
            idx,
            None,
        )

    # ------------------------------------------------------------ acting

    epsilon = DQNAgent.epsilon  # the same schedules: every lane is at the same env step
    beta = DQNAgent.beta

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """argmax_a Q(obs_j, a) of every lane j (obs: (K, obs_dim)), as NumpyGreedy computes it."""
        h = np.asarray(obs, dtype=np.float32)
        layers = self._np
        n = self._n_hidden
        for i in range(n):
            h = np.maximum((layers[2 * i] * h[:, None, :]).sum(axis=2) + layers[2 * i + 1], 0.0)
        w, b = (layers[-2], layers[-1])  # head, or the advantages of a dueling net
        return np.argmax((w * h[:, None, :]).sum(axis=2) + b, axis=1)

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """ε-greedy actions of all lanes, each drawn from its own run's RNG."""
        actions = self.greedy(obs)
        self._explored = np.zeros(len(actions), dtype=bool)
        if explore:
            eps, n = self.epsilon, self.spec.n_actions
            for j, rng in enumerate(self.rngs):
                if rng.random() < eps:
                    actions[j] = rng.integers(n)
                    self._explored[j] = True
        return actions

    # ------------------------------------------------------------ learning

    def observe(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """One step of every lane: store, then learn and sync on the shared schedule."""
        self._store(obs, actions, rewards, next_obs, terminated, truncated)
        self.steps += 1
        cfg = self.config
        if self.steps > cfg.learning_starts and self.steps % cfg.train_freq == 0:
            if len(self.buffers[0]) >= cfg.batch_size:
                for _ in range(cfg.gradient_steps):
                    self._learn()
        if self.steps % cfg.target_update_interval == 0:
            self._sync_target()

    def _learn(self) -> None:
        cfg = self.config
        k, a = self.k, self.spec.n_actions
        obs, actions, rewards, next_obs, dones, discounts, idx, weights = self._sample()
        next_t = torch.from_numpy(next_obs)
        params = self._params()
        with torch.no_grad():
            online_next = self._forward(params, next_t).reshape(-1, a) if cfg.double else None
            target = td_target(
                self._forward(self.target, next_t).reshape(-1, a),
                torch.from_numpy(rewards).reshape(-1),
                torch.from_numpy(discounts).reshape(-1),
                torch.from_numpy(dones).reshape(-1),
                online_next,
            ).reshape(k, -1)
        q = self._forward(params, torch.from_numpy(obs))
        q = q.gather(2, torch.from_numpy(actions).unsqueeze(2)).squeeze(2)
        if cfg.loss == "mse":
            per_sample = F.mse_loss(q, target, reduction="none")
        else:
            per_sample = F.smooth_l1_loss(q, target, reduction="none")
        if cfg.per:
            per_sample = torch.from_numpy(weights) * per_sample
        loss = per_sample.mean(dim=1)
        for p in self._adam_params:
            p.grad = None
        loss.sum().backward()
        if cfg.max_grad_norm > 0:
            self._clip()
        self.optimizer.step()
        if cfg.per:
            td = (target - q).detach().numpy()
            for j, buf in enumerate(self.buffers):
                buf.update_priorities(idx[j], td[j])  # type: ignore[attr-defined]
        self.updates += 1
        self._loss_sum += loss.detach().numpy()
        self._loss_count += 1

    def _clip(self) -> None:
        """clip_grad_norm_ of each lane on its own gradients."""
        k = self.k
        grads = []
        for leaf in self._leaves:
            if isinstance(leaf, list):
                grads.append(torch.stack([p.grad for p in leaf]))  # type: ignore[misc]
            else:
                grads.append(leaf.grad)
        norms = torch.stack([torch.linalg.vector_norm(g.reshape(k, -1), dim=1) for g in grads], 1)
        total = torch.linalg.vector_norm(norms, dim=1)
        coef = torch.clamp(self.config.max_grad_norm / (total + 1e-6), max=1.0)
        for leaf, g in zip(self._leaves, grads):
            if isinstance(leaf, list):
                for j, p in enumerate(leaf):
                    p.grad.mul_(coef[j])  # type: ignore[union-attr]
            else:
                g.mul_(coef.view(k, *([1] * (g.dim() - 1))))

    def _sync_target(self) -> None:
        tau = self.config.tau
        with torch.no_grad():
            for t, d, leaf in zip(self.target, self.data, self._leaves):
                if tau == 1.0:
                    t.copy_(d)
                elif isinstance(leaf, list):
                    for j in range(len(leaf)):
                        t[j].lerp_(d[j], tau)
                else:
                    t.lerp_(d, tau)

    def end_episode(self, lanes: np.ndarray) -> list[dict[str, float]]:
        """Close the episodes of `lanes`: per lane ε, mean loss of its updates, updates so far."""
        out = []
        for j in lanes:
            for tr in self.nsteps[j].flush():
                self.buffers[j].add(*tr)
            count = self._loss_count[j]
            stats = {
                "epsilon": self.epsilon,
                "loss": float(self._loss_sum[j] / count) if count else math.nan,
                "updates": float(self.updates),
            }
            if self.config.per:
                stats["beta"] = self.beta
            out.append(stats)
            self.episodes[j] += 1
            self._loss_sum[j] = 0.0
            self._loss_count[j] = 0
        return out

    # ------------------------------------------------------------ lanes

    def keep(self, lanes: np.ndarray) -> None:
        """Go on with only `lanes` (indices into the current lanes, in order)."""
        lanes = np.asarray(lanes, dtype=np.int64)
        sel = torch.from_numpy(lanes)
        old_state = [self.optimizer.state[p] for p in self._adam_params]
        state = []
        i = 0
        for leaf in self._leaves:
            if isinstance(leaf, list):
                state += [old_state[i + j] for j in lanes]
                i += len(leaf)
            else:
                s = old_state[i]
                state.append(
                    {
                        "step": s["step"].clone(),
                        "exp_avg": s["exp_avg"].index_select(0, sel),
                        "exp_avg_sq": s["exp_avg_sq"].index_select(0, sel),
                    }
                    if s
                    else {}
                )
                i += 1
        with torch.no_grad():
            stacked = [d.detach().index_select(0, sel) for d in self.data]
            self.target = [t.index_select(0, sel) for t in self.target]
        self._set_params(stacked)
        self._optimizer_state(state)
        self.seeds = [self.seeds[j] for j in lanes]
        self.specs = [self.specs[j] for j in lanes]
        self.rngs = [self.rngs[j] for j in lanes]
        self.episodes = self.episodes[lanes]
        self._loss_sum = self._loss_sum[lanes]
        self._loss_count = self._loss_count[lanes]
        self.nsteps = [self.nsteps[j] for j in lanes]
        self._rows = self._rows[lanes]
        self.buffers = [self.buffers[j] for j in lanes]

    def lane_weights(self, j: int) -> dict[str, torch.Tensor]:
        """Lane j's online weights as a QNetwork state dict."""
        return {name: d[j].detach().clone() for name, d in zip(self.names, self.data)}

    def lane_agent(self, j: int) -> DQNAgent:
        """An ordinary DQNAgent holding lane j's weights and counters (for agent.pt and eval)."""
        agent = DQNAgent(self.specs[j], self.config, seed=self.seeds[j], algo=self.algo)
        agent.online.load_state_dict(self.lane_weights(j))
        agent.target.load_state_dict(
            {name: t[j].clone() for name, t in zip(self.names, self.target)}
        )
        agent.steps, agent.updates = self.steps, self.updates
        agent.episodes = int(self.episodes[j])
        return agent
