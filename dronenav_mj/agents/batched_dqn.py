"""K independent DQN learners of one architecture trained in lockstep: stacked weights, one
batched forward/backward per update, per-run Adam state, clipping, target nets, ε and replay.

Each run's numbers are those of a DQNAgent with the same seed fed the same transitions: the
batched matmuls compute every run's slice exactly as a single matmul does, every reduction is
per run, and Adam is element-wise. The backward pass is written out (`_backward`): the kernels
autograd runs for the forward pass, in its order, without building a graph. One call into
fused Adam updates every lane; fused Adam runs vector code on blocks of 16 floats and scalar
code on a tensor's tail, so a parameter whose per-run size is not a multiple of 16 (a 4-unit
output bias, say) is handed to it one row per lane — then every element takes the same code
path as in a single run. The runs' bounded random draws (ε-random actions, replay indices)
come from agents.lane_random, which reproduces each run's Generator.integers stream. Lanes can
be dropped (`keep`) when their runs finish.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from dronenav_mj.agents.base import EnvSpec
from dronenav_mj.agents.dqn import DQNAgent, DQNConfig, QNetwork, stacked_greedy
from dronenav_mj.agents.lane_random import LaneIntegers
from dronenav_mj.agents.replay import (
    NStepAccumulator,
    PrioritizedReplayBuffer,
    ReplayBuffer,
    SumTree,
)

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


Layer = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]
"""A stacked linear layer: weight (K, out, in), its transpose view, bias (K, out), bias (K, 1, out)."""


def _layers(params: list[torch.Tensor]) -> list[Layer]:
    """Weight/bias pairs of a stacked network with the views its forward pass takes (they
    stay valid: the weights are only ever updated in place)."""
    return [(w, w.transpose(1, 2), b, b.unsqueeze(1)) for w, b in zip(params[::2], params[1::2])]


def _linear(x: torch.Tensor, layer: Layer) -> torch.Tensor:
    """x·wᵀ + b for stacked x (K, B, in), w (K, out, in), b (K, out), as F.linear per lane."""
    w, wt, b, b1 = layer
    if w.shape[1] == 1:  # one-unit layers (the dueling value): bmm rounds them unlike mm
        return torch.stack([F.linear(x[j], w[j], b[j]) for j in range(len(w))])
    return torch.baddbmm(b1, x, wt)


def _linear_backward(
    params: list[torch.Tensor],
    grads: list[torch.Tensor],
    i: int,
    x: torch.Tensor,
    grad_out: torch.Tensor,
    need_input: bool = True,
) -> torch.Tensor | None:
    """Backward of _linear(x, params[i], params[i + 1]) as autograd runs it: fills grads[i],
    grads[i + 1] and returns dLoss/dx (None when `need_input` is False)."""
    w = params[i]
    if w.shape[1] == 1:  # per lane, as addmm's backward (mm_mat2_backward, column-major weight)
        lanes = range(len(w))
        grads[i] = torch.stack([grad_out[j].t().mm(x[j]) for j in lanes])
        grads[i + 1] = torch.stack([grad_out[j].sum(dim=0) for j in lanes])
        return torch.stack([grad_out[j].mm(w[j]) for j in lanes]) if need_input else None
    grads[i] = torch.bmm(grad_out.transpose(1, 2), x)  # = bmm(xᵀ, grad)ᵀ, contiguous
    grads[i + 1] = grad_out.sum(dim=1)
    return torch.bmm(grad_out, w) if need_input else None


@dataclass
class _Shard:
    """A contiguous range of lanes updated on its own thread: views of the stacked state."""

    lanes: slice
    data: list[torch.Tensor]
    online: list[Layer]
    target: list[Layer]
    adam_params: list[torch.Tensor]
    adam_moments: list[list[torch.Tensor]]
    draws: LaneIntegers
    mean_grad: torch.Tensor | None = None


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
        self.lane_ints = LaneIntegers(self.rngs)
        """The runs' bounded draws (ε-random actions, replay indices), from their own rngs."""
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
        self._shards = []
        self._adam_step = torch.zeros((), dtype=torch.float32)
        """Adam's step count, one for all lanes (they update together)."""
        self._pool: ThreadPoolExecutor | None = None
        """Threads for the shards beyond the first (_learn), made on first need."""
        self._pool_workers = 0
        self.steps = 0
        self.updates = 0
        self.episodes = np.zeros(k, dtype=np.int64)
        self._loss_sum = np.zeros(k)
        self._loss_count = np.zeros(k, dtype=np.int64)
        self._make_replay(k)

    # ------------------------------------------------------------ parameters

    def _set_params(
        self, stacked: list[torch.Tensor], moments: list[list[torch.Tensor]] | None = None
    ) -> None:
        """Weights of all lanes (`data[i]` (K, ...) holds parameter i of every lane) and their
        Adam moments, stacked the same way (zeros when None)."""
        self.data = stacked
        self._np = [d.numpy() for d in stacked]
        self._lane_split = [d[0].numel() % ADAM_BLOCK != 0 for d in stacked]
        if moments is None:
            moments = [[torch.zeros_like(d) for d in stacked] for _ in range(2)]
        self._exp_avg, self._exp_avg_sq = moments
        self._shards: list[_Shard] = []

    def _per_adam_tensor(self, tensors: list[torch.Tensor]) -> list[torch.Tensor]:
        """Stacked tensors as fused Adam takes them: whole, or one row per lane (_lane_split)."""
        out: list[torch.Tensor] = []
        for t, split in zip(tensors, self._lane_split):
            if split:
                out.extend(t.unbind(0))
            else:
                out.append(t)
        return out

    def _adam(self, grads: list[torch.Tensor], shard: _Shard) -> None:
        """One fused Adam step of the shard's lanes, as torch.optim.Adam(fused=True) takes it
        (the step count is advanced once per update, in _learn)."""
        params = shard.adam_params
        torch._fused_adam_(
            params,
            self._per_adam_tensor(grads),
            *shard.adam_moments,
            [],
            [self._adam_step] * len(params),
            lr=self.config.lr,
            beta1=0.9,
            beta2=0.999,
            weight_decay=0.0,
            eps=1e-8,
            amsgrad=False,
            maximize=False,
        )

    def _forward(
        self, layers: list[Layer], x: torch.Tensor, keep: list[torch.Tensor] | None = None
    ) -> torch.Tensor:
        """Q-values (K, B, A) of observations (K, B, obs_dim), as QNetwork.forward per lane;
        `keep` collects what the backward pass needs (the layer inputs, the dueling streams)."""
        h = x
        for i in range(self._n_hidden):
            if keep is not None:
                keep.append(h)
            h = _linear(h, layers[i]).relu_()
        if keep is not None:
            keep.append(h)
        head = layers[self._n_hidden :]
        if not self.config.dueling:
            return _linear(h, head[0])
        value = _linear(h, head[0])
        adv = _linear(h, head[1])
        return value + (adv - adv.mean(dim=2, keepdim=True))

    def _backward(
        self, params: list[torch.Tensor], keep: list[torch.Tensor], grad_q: torch.Tensor
    ) -> list[torch.Tensor]:
        """Gradients of every parameter given dLoss/dQ (K, B, A): the kernels autograd runs for
        _forward, in its order (so every lane's bits are those of loss.backward())."""
        grads: list[torch.Tensor] = [None] * len(params)  # type: ignore[list-item]
        n = self._n_hidden
        h = keep[n]
        if not self.config.dueling:
            grad_h = _linear_backward(params, grads, 2 * n, h, grad_q)
        else:
            a = self.spec.n_actions
            grad_value = grad_q.sum(dim=2, keepdim=True)
            grad_adv = grad_q + (-grad_q).sum(dim=2, keepdim=True).expand_as(grad_q) / a
            grad_h = _linear_backward(params, grads, 2 * n + 2, h, grad_adv)
            grad_h = _linear_backward(params, grads, 2 * n, h, grad_value) + grad_h
        for i in range(n - 1, -1, -1):
            grad_a = torch.ops.aten.threshold_backward(grad_h, keep[i + 1], 0)
            grad_h = _linear_backward(params, grads, 2 * i, keep[i], grad_a, need_input=i > 0)
        return grads

    @property
    def k(self) -> int:
        """Number of lanes (runs) still trained."""
        return len(self.seeds)

    # ------------------------------------------------------------ replay

    def _make_replay(self, k: int) -> None:
        """Replay arrays with a run axis, slot-major: (capacity, K, ...), so that one step's
        transitions of all lanes are one contiguous write."""
        cfg, dim = self.config, self.spec.obs_dim
        cap = cfg.buffer_size
        self.r_obs = np.zeros((cap, k, dim), dtype=np.float32)
        self.r_next = np.zeros((cap, k, dim), dtype=np.float32)
        self.r_actions = np.zeros((cap, k), dtype=np.int64)
        self.r_rewards = np.zeros((cap, k), dtype=np.float32)
        self.r_dones = np.zeros((cap, k), dtype=np.float32)
        self.r_discounts = np.zeros((cap, k), dtype=np.float32)
        self.r_boot = np.zeros((cap, k), dtype=np.float32)
        """discount·(1 − done) of each transition, the TD target's factor (1-step path)."""
        self._gamma = np.float32(cfg.gamma)
        self._columns = k
        self._rows = np.arange(k)
        """Column of the replay arrays of each current lane (those of dropped lanes stay unused)."""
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
                buf.tree = SumTree(cap)  # type: ignore[attr-defined]
        self.nsteps = [NStepAccumulator(cfg.n_step, cfg.gamma) for _ in range(k)]

    def _view(self, j: int, buf: ReplayBuffer) -> None:
        """Point lane j's buffer at its column of the stacked replay arrays."""
        buf.capacity = self.config.buffer_size
        buf.obs, buf.next_obs = self.r_obs[:, j], self.r_next[:, j]
        buf.actions, buf.rewards = self.r_actions[:, j], self.r_rewards[:, j]
        buf.dones, buf.discounts = self.r_dones[:, j], self.r_discounts[:, j]

    def _store(self, obs, actions, rewards, next_obs, terminated, truncated) -> None:
        cfg = self.config
        if cfg.n_step == 1 and not cfg.per:
            pos = self.buffers[0].pos
            rows = slice(None) if len(self._rows) == self._columns else self._rows
            self.r_obs[pos, rows] = obs
            self.r_actions[pos, rows] = actions
            self.r_rewards[pos, rows] = rewards
            self.r_next[pos, rows] = next_obs
            self.r_boot[pos, rows] = self._gamma * (1 - np.asarray(terminated, dtype=np.float32))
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

    def _sample(self, shard: _Shard) -> tuple[Any, ...]:
        cfg, b = self.config, self.config.batch_size
        buffers = self.buffers[shard.lanes]
        if cfg.per:
            beta = self.beta
            batches = [buf.sample(b, beta) for buf in buffers]  # type: ignore[call-arg]
            obs, actions, rewards, next_obs, dones, discounts, idx, weights = (
                np.stack(field) for field in zip(*batches)
            )
            return obs, actions, rewards, next_obs, discounts * (1 - dones), idx, weights
        sizes = [buf.size for buf in buffers]  # n-step windows fill lanes unevenly
        idx = shard.draws.below(sizes[0] if cfg.n_step == 1 else np.array(sizes), b)
        flat = idx * self._columns + self._rows[shard.lanes, None]
        dim = self.spec.obs_dim
        if cfg.n_step == 1:
            boot = self.r_boot.reshape(-1).take(flat)
        else:
            boot = self.r_discounts.reshape(-1).take(flat) * (
                1 - self.r_dones.reshape(-1).take(flat)
            )
        return (
            self.r_obs.reshape(-1, dim).take(flat, axis=0),
            self.r_actions.reshape(-1).take(flat),
            self.r_rewards.reshape(-1).take(flat),
            self.r_next.reshape(-1, dim).take(flat, axis=0),
            boot,
            idx,
            None,
        )

    # ------------------------------------------------------------ acting

    epsilon = DQNAgent.epsilon  # the same schedules: every lane is at the same env step
    beta = DQNAgent.beta

    def greedy(self, obs: np.ndarray, lanes: np.ndarray | None = None) -> np.ndarray:
        """argmax_a Q(obs_j, a) of every lane j (obs: (K, obs_dim)), as NumpyGreedy computes it;
        with `lanes`, of those lanes only (obs: one row per lane named)."""
        weights = self._np if lanes is None else [w[lanes] for w in self._np]
        return stacked_greedy(self._greedy_path(weights), obs)

    def _greedy_path(self, weights: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """The (weight, bias) pairs the greedy action needs, NumpyGreedy's layers: the hidden
        layers, then the head (a dueling net's advantages: they have the argmax of Q)."""
        n = self._n_hidden
        return [(weights[2 * i], weights[2 * i + 1]) for i in range(n)] + [
            (weights[-2], weights[-1])
        ]

    def greedy_layers(self, j: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Copies of lane j's greedy layers (NumpyGreedy's), to score with stacked_greedy."""
        return [(w.copy(), b.copy()) for w, b in self._greedy_path([x[j] for x in self._np])]

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """ε-greedy actions of all lanes, each drawn from its own run's RNG (the greedy action
        is computed only for the lanes that do not explore)."""
        k = len(obs)
        explored = np.zeros(k, dtype=bool)
        if explore:
            eps = self.epsilon
            explored[:] = [rng.random() < eps for rng in self.rngs]
        self._explored = explored
        greedy = np.flatnonzero(~explored)
        actions = np.empty(k, dtype=np.int64)
        if 2 * greedy.size > k:
            actions[:] = self.greedy(obs)
        elif greedy.size:
            actions[greedy] = self.greedy(obs[greedy], greedy)
        n = self.spec.n_actions
        for j in np.flatnonzero(explored):
            actions[j] = self.lane_ints.one(int(j), n)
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

    def _shard_list(self, n: int) -> list[_Shard]:
        """The lanes cut into n contiguous shards (built once per lane set)."""
        if len(self._shards) != n:
            bounds = np.linspace(0, self.k, n + 1).round().astype(int)
            self._shards = []
            for lo, hi in zip(bounds[:-1], bounds[1:]):
                lanes = slice(int(lo), int(hi))
                data = [d[lanes] for d in self.data]
                moments = [[m[lanes] for m in ms] for ms in (self._exp_avg, self._exp_avg_sq)]
                self._shards.append(
                    _Shard(
                        lanes,
                        data,
                        _layers(data),
                        _layers([t[lanes] for t in self.target]),
                        self._per_adam_tensor(data),
                        [self._per_adam_tensor(m) for m in moments],
                        self.lane_ints.part(lanes),
                    )
                )
        return self._shards

    def _learn(self) -> None:
        """One update of every lane. With torch set to T > 1 threads the lanes are cut into T
        shards updated at once on T threads of one torch thread each (every lane's numbers
        are the same: nothing a lane computes depends on the lanes beside it)."""
        self._adam_step.add_(1)
        threads = torch.get_num_threads()
        shards = self._shard_list(max(1, min(threads, self.k)))
        if len(shards) == 1:
            self._learn_shard(shards[0])
        else:
            torch.set_num_threads(1)
            try:
                if self._pool is None or self._pool_workers < len(shards) - 1:
                    self._pool_workers = len(shards) - 1
                    self._pool = ThreadPoolExecutor(self._pool_workers)
                futures = [self._pool.submit(self._learn_shard, s) for s in shards[1:]]
                self._learn_shard(shards[0])
                for f in futures:
                    f.result()
            finally:
                torch.set_num_threads(threads)
        self.updates += 1
        self._loss_count += 1

    def _learn_shard(self, shard: _Shard) -> None:
        cfg = self.config
        obs, actions, rewards, next_obs, boot, idx, weights = self._sample(shard)
        next_t = torch.from_numpy(next_obs)
        q_next = self._forward(shard.target, next_t)
        if cfg.double:  # td_target's formula, the products in numpy (float32, the same bits)
            best = self._forward(shard.online, next_t).argmax(dim=2, keepdim=True)
            next_value = q_next.gather(2, best).squeeze(2)
        else:
            next_value = q_next.max(dim=2).values
        target = torch.from_numpy(rewards + boot * next_value.numpy())
        keep: list[torch.Tensor] = []
        q_all = self._forward(shard.online, torch.from_numpy(obs), keep)
        index = torch.from_numpy(actions).unsqueeze(2)
        q = q_all.gather(2, index).squeeze(2)
        loss_fn = F.mse_loss if cfg.loss == "mse" else F.smooth_l1_loss
        per_sample = loss_fn(q, target, reduction="none")
        if shard.mean_grad is None or shard.mean_grad.shape != q.shape:
            shard.mean_grad = torch.ones(q.shape) / q.shape[1]
        grad = shard.mean_grad  # d(mean over the batch)/d(sample), as autograd's mean
        if cfg.per:
            w = torch.from_numpy(weights)
            per_sample = w * per_sample
            grad = grad * w
        loss = per_sample.mean(dim=1)
        if cfg.loss == "mse":
            grad_q = torch.ops.aten.mse_loss_backward(grad, q, target, 0)
        else:
            grad_q = torch.ops.aten.smooth_l1_loss_backward(grad, q, target, 0, 1.0)
        grad_all = torch.zeros_like(q_all).scatter_add_(2, index, grad_q.unsqueeze(2))
        grads = self._backward(shard.data, keep, grad_all)
        if cfg.max_grad_norm > 0:
            self._clip(grads)
        self._adam(grads, shard)
        if cfg.per:
            td = (target - q).numpy()
            for j, buf in enumerate(self.buffers[shard.lanes]):
                buf.update_priorities(idx[j], td[j])  # type: ignore[attr-defined]
        self._loss_sum[shard.lanes] += loss.numpy()

    def _clip(self, grads: list[torch.Tensor]) -> None:
        """clip_grad_norm_ of each lane on its own gradients (norm of the per-tensor norms)."""
        k = len(grads[0])
        norms = torch.stack([torch.linalg.vector_norm(g.view(k, -1), dim=1) for g in grads], 1)
        total = torch.linalg.vector_norm(norms, dim=1)
        # clip_grad_norm_ writes max_norm / (norm + 1e-6), which torch evaluates as
        # (norm + 1e-6).reciprocal() * max_norm: two roundings, not a division's one
        coef = ((total + 1e-6).reciprocal() * self.config.max_grad_norm).clamp_(max=1.0)
        shaped = {d: coef.view(k, *([1] * (d - 1))) for d in {g.dim() for g in grads}}
        torch._foreach_mul_(grads, [shaped[g.dim()] for g in grads])

    def _sync_target(self) -> None:
        tau = self.config.tau
        for t, d, split in zip(self.target, self.data, self._lane_split):
            if tau == 1.0:
                t.copy_(d)
            elif split:
                for j in range(len(d)):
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
        self.target = [t.index_select(0, sel) for t in self.target]
        moments = [[m.index_select(0, sel) for m in ms] for ms in (self._exp_avg, self._exp_avg_sq)]
        self._set_params([d.index_select(0, sel) for d in self.data], moments)
        self.seeds = [self.seeds[j] for j in lanes]
        self.specs = [self.specs[j] for j in lanes]
        self.rngs = [self.rngs[j] for j in lanes]
        self.lane_ints.keep(lanes)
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
