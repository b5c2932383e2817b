"""ANI+DVN: the paper's actor-critic with Adaptive Noise Injection and a Dynamic Value Network.

Read top to bottom: config, the evidential/uncertainty maths, the entropy controller, the TD(λ)
targets, the three networks, then the agent (act -> observe -> update -> end_episode). The
equations are written out in docs/anidvn.md. `ani=False` and `dvn=False` switch the two modules
off, so a plain actor-critic, +ANI, +DVN and both run from this one file.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from dronenav_mj.agents.base import CheckpointError, EnvSpec, check_spec, config_to_dict


@dataclass(frozen=True)
class ANIDVNConfig:
    """Hyperparameters of the ANI+DVN actor-critic (defaults tuned on the small grid maps)."""

    # actor-critic
    hidden: int = 64
    """Width of the two ReLU hidden layers of the actor and of the critic."""
    lr: float = 3e-3
    """Adam step size (one optimizer over actor, critic heads and gate)."""
    gamma: float = 0.99
    """Task discount; also the long-horizon head's discount and the advantage's discount."""
    gae_lambda: float = 0.95
    """λ of the TD(λ) targets and of the GAE advantage."""
    n_steps: int = 16
    """Update after this many steps, and at the end of every episode (A2C-style segments)."""
    entropy_coef: float = 0.01
    """Weight of the policy-entropy bonus in the actor loss."""
    value_coef: float = 0.5
    """Weight of the critic heads' TD(λ) loss."""
    evidence: str = "exp"
    """Evidence function: α = exp(min(z, 10)) + 1 ("exp") or softplus(z) + 1 ("softplus")."""
    evidential_coef: float = 0.0
    """Weight of KL(Dir(α) || Dir(1)), the evidential regularizer (0 = off)."""
    reward_scale: float = 0.1
    """Rewards are multiplied by this inside the learner (values stay O(1))."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip, applied to each module separately."""
    # ANI: adaptive noise injection
    ani: bool = True
    """Gaussian noise on the actor's hidden features, scaled by uncertainty and entropy control."""
    target_entropy: float = 0.3
    """Entropy the controller holds the behaviour policy at, as a fraction of log(n_actions)."""
    noise_init: float = 0.1
    """Initial σ_base (units: the RMS of the layer-normed hidden features)."""
    noise_min: float = 0.01
    """Lower clip of σ_base."""
    noise_max: float = 10.0
    """Upper clip of σ_base."""
    noise_samples: int = 8
    """Noise draws per step for the controller's estimate of the behaviour policy E_ε[p̃]."""
    noise_gain: float = 1.0
    """Controller gain k: σ_base ← σ_base·exp(k·(target − entropy)) once per episode."""
    uncertainty_gain: float = 1.0
    """c in σ = σ_base·(1 + c·u): how much epistemic uncertainty u amplifies the noise."""
    # DVN: dynamic value network
    dvn: bool = True
    """Three value heads of different horizons blended by a context gate (False: one critic)."""
    gamma_short: float = 0.5
    """Discount of the short-horizon head."""
    gamma_medium: float = 0.9
    """Discount of the medium-horizon head (the long head uses `gamma`)."""
    gate_hidden: int = 16
    """Width of the gate's hidden layer."""
    gate_coef: float = 0.5
    """Weight of the blend-consistency loss that trains the gate."""
    gate_reg_coef: float = 0.005
    """Weight of KL(w || uniform), which keeps the gate from collapsing onto one head."""
    trend_fast: float = 0.3
    """EMA rate of the fast episode-return average (reward-trend context)."""
    trend_slow: float = 0.05
    """EMA rate of the slow episode-return average."""
    trend_scale: float = 10.0
    """Reward trend fed to the gate is tanh((fast − slow) / trend_scale)."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first out-of-range field."""
        checks = [
            ("hidden", self.hidden >= 1),
            ("evidence", self.evidence in EVIDENCE),
            ("lr", self.lr > 0),
            ("gamma", 0 < self.gamma < 1),
            ("gae_lambda", 0 <= self.gae_lambda <= 1),
            ("n_steps", self.n_steps >= 1),
            ("entropy_coef", self.entropy_coef >= 0),
            ("value_coef", self.value_coef >= 0),
            ("evidential_coef", self.evidential_coef >= 0),
            ("reward_scale", self.reward_scale > 0),
            ("max_grad_norm", self.max_grad_norm > 0),
            ("target_entropy", 0 <= self.target_entropy <= 1),
            ("noise_min", self.noise_min > 0),
            ("noise_max", self.noise_max >= self.noise_min),
            ("noise_init", self.noise_min <= self.noise_init <= self.noise_max),
            ("noise_samples", self.noise_samples >= 1),
            ("noise_gain", self.noise_gain >= 0),
            ("uncertainty_gain", self.uncertainty_gain >= 0),
            ("gamma_short", 0 <= self.gamma_short < 1),
            ("gamma_medium", 0 <= self.gamma_medium < 1),
            ("gate_hidden", self.gate_hidden >= 1),
            ("gate_coef", self.gate_coef >= 0),
            ("gate_reg_coef", self.gate_reg_coef >= 0),
            ("trend_fast", 0 < self.trend_fast <= 1),
            ("trend_slow", 0 < self.trend_slow <= 1),
            ("trend_scale", self.trend_scale > 0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"anidvn config: {name} out of range ({getattr(self, name)!r})")

    @property
    def gammas(self) -> tuple[float, ...]:
        """Discounts of the value heads: (short, medium, long) with DVN, (gamma,) without."""
        return (self.gamma_short, self.gamma_medium, self.gamma) if self.dvn else (self.gamma,)


# ---------------------------------------------------------------- evidential maths

EVIDENCE_CLAMP = 10.0
"""Logits are clamped here before exp, so α stays below e^10 + 1."""
EVIDENCE = ("exp", "softplus")


def dirichlet_uncertainty(alpha: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Action probabilities α/S, epistemic u = K/S and aleatoric E_Dir[H(p)] of concentrations α."""
    k = alpha.shape[-1]
    s = alpha.sum(-1, keepdim=True)
    probs = alpha / s
    epistemic = k / s.squeeze(-1)
    aleatoric = (probs * (torch.digamma(s + 1) - torch.digamma(alpha + 1))).sum(-1)
    return probs, epistemic, aleatoric


def categorical_entropy(probs: torch.Tensor) -> torch.Tensor:
    """Shannon entropy (nats) over the last axis."""
    return -(probs * torch.log(probs.clamp_min(1e-12))).sum(-1)


def kl_to_uniform_dirichlet(alpha: torch.Tensor) -> torch.Tensor:
    """KL(Dir(α) || Dir(1,...,1)) over the last axis (the evidential regularizer)."""
    k = alpha.shape[-1]
    s = alpha.sum(-1)
    return (
        torch.lgamma(s)
        - math.lgamma(k)
        - torch.lgamma(alpha).sum(-1)
        + ((alpha - 1) * (torch.digamma(alpha) - torch.digamma(s).unsqueeze(-1))).sum(-1)
    )


# ---------------------------------------------------------------- ANI: entropy controller


class EntropyController:
    """Integral controller in log-space: σ_base ← clip(σ_base·exp(k·(H* − H)), σ_min, σ_max)."""

    def __init__(self, target: float, gain: float, sigma: float, lo: float, hi: float) -> None:
        self.target, self.gain, self.lo, self.hi = target, gain, lo, hi
        self.sigma = sigma

    def update(self, entropy: float) -> float:
        """Feed one measured normalized entropy; return the new σ_base."""
        if math.isfinite(entropy):
            step = math.exp(self.gain * (self.target - entropy))
            self.sigma = min(self.hi, max(self.lo, self.sigma * step))
        return self.sigma


# ---------------------------------------------------------------- DVN: TD(λ) targets


def lambda_returns(
    rewards: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    cut: torch.Tensor,
    gammas: torch.Tensor,
    lam: float,
) -> torch.Tensor:
    """TD(λ) targets per head, each with its own discount.

    G_t = r_t + γ_i·(1 − term_t)·[V_i(s'_t) + λ·(1 − cut_t)·(G_{t+1} − V_i(s'_t))], with
    rewards [T], next_values [T, H], gammas [H]; `cut` marks where the segment or episode ends
    (the last row always is). λ = 0 is the one-step target r + γ_i·V_i(s').
    """
    r, v, g = rewards.numpy().tolist(), next_values.numpy(), gammas.numpy()
    alive, chain = 1.0 - terminated.numpy(), (~cut.numpy().astype(bool)).tolist()
    discount = alive[:, None] * g  # γ_i·(1 − term_t), [T, H]
    returns = np.empty_like(v)
    last = len(r) - 1
    for t in range(last, -1, -1):
        boot = v[t]
        if t < last and chain[t]:
            boot = boot + lam * (returns[t + 1] - v[t])
        returns[t] = r[t] + discount[t] * boot
    return torch.from_numpy(returns)


# ---------------------------------------------------------------- networks


class EvidentialActor(nn.Module):
    """MLP → layer-normed hidden features h → Dirichlet concentrations α = evidence(W h + b) + 1."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: int, evidence: str = "exp") -> None:
        super().__init__()
        self.evidence = evidence
        self.trunk = nn.Sequential(
            nn.Linear(obs_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.LayerNorm(hidden, elementwise_affine=False),
        )
        self.head = nn.Linear(hidden, n_actions)
        self._layers = (self.trunk[0], self.trunk[2], self.trunk[4])
        self._numpy_params: list[tuple[torch.Tensor, int]] | None = None
        self._numpy_views: tuple[Any, ...] = ()

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The hidden representation that ANI perturbs (the trunk's layers called directly)."""
        l1, l2, norm = self._layers
        h = F.relu(F.linear(obs, l1.weight, l1.bias))
        h = F.relu(F.linear(h, l2.weight, l2.bias))
        return F.layer_norm(h, norm.normalized_shape, None, None, norm.eps)

    def numpy_layers(self) -> tuple[np.ndarray, ...]:
        """(W1, b1, W2, b2, head Wᵀ, head b, layer-norm eps): numpy views of the parameters.

        The views share the parameters' memory, so in-place updates (Adam, load_state_dict)
        show in them; they are made again when a parameter's storage is another.
        """
        params = self._numpy_params
        if params is None or any(p.data_ptr() != ptr for p, ptr in params):
            l1, l2, norm = self.trunk[0], self.trunk[2], self.trunk[4]
            tensors = (l1.weight, l1.bias, l2.weight, l2.bias, self.head.weight, self.head.bias)
            self._numpy_params = [(p, p.data_ptr()) for p in tensors]
            views = [p.detach().numpy() for p in tensors]
            views[4] = views[4].T
            self._numpy_views = (*views, norm.eps)
        return self._numpy_views

    def numpy_features(self, obs: np.ndarray) -> np.ndarray:
        """features() for one observation in numpy (acting is far cheaper than through torch)."""
        w1, b1, w2, b2, _, _, eps = self.numpy_layers()
        h = np.maximum(w1 @ obs + b1, 0.0)
        h = np.maximum(w2 @ h + b2, 0.0)
        h = h - h.mean()
        return h / np.sqrt(np.dot(h, h) / h.shape[0] + eps)

    def numpy_alpha(self, features: np.ndarray) -> np.ndarray:
        """alpha() in numpy, for features [..., hidden]."""
        _, _, _, _, head_wt, head_b, _ = self.numpy_layers()
        z = features @ head_wt + head_b
        if self.evidence == "exp":
            return np.exp(np.minimum(z, EVIDENCE_CLAMP)) + 1.0
        return np.logaddexp(0.0, z) + 1.0

    def alpha(self, features: torch.Tensor) -> torch.Tensor:
        """Dirichlet concentrations (all ≥ 1) from (possibly perturbed) features."""
        z = F.linear(features, self.head.weight, self.head.bias)
        if self.evidence == "exp":
            return torch.exp(z.clamp(max=EVIDENCE_CLAMP)) + 1.0
        return F.softplus(z) + 1.0


class MultiHorizonCritic(nn.Module):
    """MLP with one linear value head per discount."""

    def __init__(self, obs_dim: int, n_heads: int, hidden: int) -> None:
        super().__init__()
        self.trunk = nn.Sequential(
            nn.Linear(obs_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU()
        )
        self.heads = nn.Linear(hidden, n_heads)
        self._layers = (self.trunk[0], self.trunk[2], self.heads)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Values [B, n_heads] (the layers called directly: trunk, then heads)."""
        l1, l2, heads = self._layers
        h = F.relu(F.linear(obs, l1.weight, l1.bias))
        h = F.relu(F.linear(h, l2.weight, l2.bias))
        return F.linear(h, heads.weight, heads.bias)


class ContextGate(nn.Module):
    """Context (entropy, epistemic, aleatoric, reward trend) → softmax weights over the heads."""

    CONTEXT = ("entropy", "epistemic", "aleatoric", "trend")

    def __init__(self, n_heads: int, hidden: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(len(self.CONTEXT), hidden), nn.Tanh(), nn.Linear(hidden, n_heads)
        )
        self._layers = (self.net[0], self.net[2])

    def forward(self, context: torch.Tensor) -> torch.Tensor:
        """Weights [B, n_heads], non-negative and summing to one (net's layers called directly)."""
        l1, l2 = self._layers
        h = torch.tanh(F.linear(context, l1.weight, l1.bias))
        return torch.softmax(F.linear(h, l2.weight, l2.bias), dim=-1)


def _init(module: nn.Module, gen: torch.Generator, head_gain: float) -> None:
    """Orthogonal init (√2 hidden, `head_gain` on the last layer), zero biases, from `gen`."""
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        gain = head_gain if i == len(linears) - 1 else math.sqrt(2.0)
        if gain == 0.0:
            nn.init.zeros_(layer.weight)
        else:
            nn.init.orthogonal_(layer.weight, gain=gain, generator=gen)
        nn.init.zeros_(layer.bias)


def _weights(module: nn.Module) -> dict[str, torch.Tensor]:
    """A detached copy of a module's state_dict."""
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


# ---------------------------------------------------------------- the agent


class ANIDVNAgent:
    """On-policy actor-critic with an evidential actor, ANI exploration and DVN multi-horizon value."""

    single_stream = True
    """On-policy rollouts are one episode's consecutive steps (fit_vector refuses B > 1)."""

    def __init__(
        self,
        spec: EnvSpec,
        config: ANIDVNConfig | None = None,
        seed: int = 0,
        algo: str = "anidvn",
    ) -> None:
        self.algo = algo
        self.spec = spec
        self.config = cfg = config if config is not None else ANIDVNConfig()
        cfg.validate()
        self.seed = int(seed)
        self.gen = torch.Generator().manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self.n_heads = len(cfg.gammas)
        self.actor = EvidentialActor(spec.obs_dim, spec.n_actions, cfg.hidden, cfg.evidence)
        self.critic = MultiHorizonCritic(spec.obs_dim, self.n_heads, cfg.hidden)
        self.gate = ContextGate(self.n_heads, cfg.gate_hidden) if cfg.dvn else None
        _init(self.actor, self.gen, head_gain=0.01)
        _init(self.critic, self.gen, head_gain=1.0)
        if self.gate is not None:
            _init(self.gate, self.gen, head_gain=0.0)  # zero last layer: uniform weights at start
        self.optimizer = torch.optim.Adam(self._parameters(), lr=cfg.lr, eps=1e-5, foreach=True)
        self.controller = EntropyController(
            cfg.target_entropy, cfg.noise_gain, cfg.noise_init, cfg.noise_min, cfg.noise_max
        )
        self.gammas = torch.tensor(cfg.gammas, dtype=torch.float32)
        self._task_gamma = torch.tensor([cfg.gamma])
        mods = [self.actor, self.critic] + ([self.gate] if self.gate is not None else [])
        self._clip_groups = [list(m.parameters()) for m in mods]
        """Each module's parameters, its gradient norm clipped on its own."""
        self.log_k = math.log(spec.n_actions)
        self.ema_fast = self.ema_slow = 0.0
        self.episodes = self.updates = self.steps = 0
        self._buffer: list[tuple[np.ndarray, int, np.ndarray, float, np.ndarray, bool, bool]] = []
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._ep_return = 0.0
        self._ep: dict[str, list[float]] = {}
        self._reset_episode_stats()

    def _parameters(self) -> list[nn.Parameter]:
        mods = [self.actor, self.critic] + ([self.gate] if self.gate is not None else [])
        return [p for m in mods for p in m.parameters()]

    def _reset_episode_stats(self) -> None:
        keys = ("loss", "noise_scale", "entropy", "epistemic", "aleatoric", "gate")
        self._ep = {k: [] for k in keys}

    # ------------------------------------------------------------ context and gate

    def trend(self) -> float:
        """Recent reward trend in (−1, 1): tanh((fast EMA − slow EMA) of episode return / scale)."""
        return math.tanh((self.ema_fast - self.ema_slow) / self.config.trend_scale)

    def context(self, alpha: torch.Tensor) -> torch.Tensor:
        """Gate input [B, 4]: normalized entropy, epistemic u, normalized aleatoric, trend."""
        return self._context(*dirichlet_uncertainty(alpha))

    def _context(
        self, probs: torch.Tensor, epistemic: torch.Tensor, aleatoric: torch.Tensor
    ) -> torch.Tensor:
        """context() from dirichlet_uncertainty's (probs, epistemic, aleatoric)."""
        entropy = categorical_entropy(probs) / self.log_k
        trend = torch.full_like(epistemic, self.trend())
        return torch.stack([entropy, epistemic, aleatoric / self.log_k, trend], dim=-1)

    def gate_weights(self, alpha: torch.Tensor | None, batch: int = 0) -> torch.Tensor:
        """DVN blend weights [B, n_heads] for states with clean concentrations α (without DVN:
        ones [B, 1], where α may be None and `batch` gives B)."""
        if self.gate is None:
            return torch.ones(alpha.shape[0] if alpha is not None else batch, 1)
        assert alpha is not None
        return self.gate(self.context(alpha.detach()))

    def _gate_weights(self, uncertainty: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """gate_weights() from dirichlet_uncertainty of the detached α."""
        if self.gate is None:
            return torch.ones(uncertainty[1].shape[0], 1)
        return self.gate(self._context(*uncertainty))

    # ------------------------------------------------------------ acting

    def noise_scale(self, epistemic: float) -> float:
        """ANI σ = σ_base·(1 + c·u) for epistemic uncertainty u (0 without ANI)."""
        if not self.config.ani:
            return 0.0
        return self.controller.sigma * (1.0 + self.config.uncertainty_gain * epistemic)

    def act(self, obs: np.ndarray, explore: bool = True) -> int:
        """Greedy: argmax α/S without noise. Exploring: sample from the ANI-perturbed policy."""
        x = np.asarray(obs, dtype=np.float32)
        h = self.actor.numpy_features(x)
        alpha = self.actor.numpy_alpha(h)
        if not explore:
            return int(np.argmax(alpha))
        epistemic = self.spec.n_actions / float(alpha.sum())
        sigma = self.noise_scale(epistemic)
        if sigma > 0.0:
            # the action is drawn under draw 0; all draws estimate the noise-marginal policy
            draws = sigma * self.rng.standard_normal((self.config.noise_samples, h.shape[0]))
            draws = draws.astype(np.float32)
            alpha_n = self.actor.numpy_alpha(h + draws)
            probs_n = alpha_n / alpha_n.sum(-1, keepdims=True)
            noise, p, behaviour = draws[0], probs_n[0], probs_n.mean(0)
        else:
            noise, p = np.zeros_like(h), alpha / alpha.sum()
            behaviour = p
        cdf = np.cumsum(p, dtype=np.float64)
        action = min(
            int(np.searchsorted(cdf, self.rng.random() * cdf[-1], side="right")), len(p) - 1
        )
        self._pending = (x.copy(), noise)
        self._ep["noise_scale"].append(sigma)
        self._ep["entropy"].append(float(-(behaviour * np.log(behaviour)).sum()))
        return action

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
        """Store the transition (with the noise its action was drawn under); update when due."""
        obs = np.asarray(obs, dtype=np.float32)
        noise = np.zeros(self.config.hidden, dtype=np.float32)
        if self._pending is not None and np.array_equal(self._pending[0], obs):
            noise = self._pending[1]
        self._pending = None
        done = bool(terminated or truncated)
        next_obs = np.asarray(next_obs, dtype=np.float32)
        self._buffer.append(
            (obs, int(action), noise, float(reward), next_obs, bool(terminated), done)
        )
        self._ep_return += float(reward)
        self.steps += 1
        if done or len(self._buffer) >= self.config.n_steps:
            self.update()

    def update(self) -> float:
        """One A2C gradient step on the stored segment; return the total loss."""
        if not self._buffer:
            return math.nan
        cfg = self.config
        obs, actions, noise, rewards, next_obs, term, cut = zip(*self._buffer)
        self._buffer = []
        obs_t = torch.as_tensor(np.stack(obs))
        next_t = torch.as_tensor(np.stack(next_obs))
        act_t = torch.as_tensor(actions, dtype=torch.long)
        noise_t = torch.as_tensor(np.stack(noise))
        rew_t = torch.as_tensor(rewards, dtype=torch.float32) * cfg.reward_scale
        term_t = torch.as_tensor(term, dtype=torch.float32)
        cut_t = torch.as_tensor(cut, dtype=torch.bool)
        cut_t[-1] = True

        # actor: behaviour policy = the head applied to the features plus the stored ANI noise
        h = self.actor.features(obs_t)
        alpha = self.actor.alpha(h)
        probs_b = dirichlet_uncertainty(self.actor.alpha(h + noise_t))[0]
        logp = torch.log(probs_b.gather(1, act_t[:, None]).squeeze(1).clamp_min(1e-12))
        entropy = categorical_entropy(probs_b)

        # critic heads, each trained on its own-discount TD(λ) target
        values = self.critic(obs_t)
        with torch.no_grad():
            next_values = self.critic(next_t)
            head_targets = lambda_returns(
                rew_t, next_values, term_t, cut_t, self.gammas, cfg.gae_lambda
            )
            next_alpha = (
                self.actor.alpha(self.actor.features(next_t)) if self.gate is not None else None
            )
        head_loss = F.mse_loss(values, head_targets)  # mean over steps and heads

        # DVN blend: V_b = Σ w_i V_i; its task-γ TD(λ) residual is the advantage and trains the gate
        with torch.no_grad():
            uncertainty = dirichlet_uncertainty(alpha)
        w = self._gate_weights(uncertainty)
        _, epistemic, aleatoric = uncertainty
        self._ep["epistemic"].extend(epistemic.tolist())
        self._ep["aleatoric"].extend(aleatoric.tolist())
        if self.gate is not None:
            self._ep["gate"].extend(w.detach().tolist())
        blend = (w * values.detach()).sum(-1)
        with torch.no_grad():
            next_w = self.gate_weights(next_alpha, len(next_values))
            next_blend = (next_w * next_values).sum(-1, keepdim=True)
            blend_target = lambda_returns(
                rew_t, next_blend, term_t, cut_t, self._task_gamma, cfg.gae_lambda
            ).squeeze(1)
            advantage = blend_target - blend
        if self.gate is not None:
            consistency = F.mse_loss(blend, blend_target)
            gate_reg = (w * torch.log(w.clamp_min(1e-12) * self.n_heads)).sum(-1).mean()
        else:
            consistency = gate_reg = torch.zeros(())

        actor_loss = -(logp * advantage).mean() - cfg.entropy_coef * entropy.mean()
        if cfg.evidential_coef > 0:
            actor_loss = actor_loss + cfg.evidential_coef * kl_to_uniform_dirichlet(alpha).mean()
        loss = (
            actor_loss
            + cfg.value_coef * head_loss
            + cfg.gate_coef * consistency
            + cfg.gate_reg_coef * gate_reg
        )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        for params in self._clip_groups:
            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
        self.optimizer.step()
        self.updates += 1
        value = float(loss.detach())
        self._ep["loss"].append(value)
        return value

    def end_episode(self) -> dict[str, float]:
        """Flush the segment, step the entropy controller and reward EMAs; return episode means."""
        self.update()
        ep = self._ep
        mean = {k: float(np.mean(v)) if v else math.nan for k, v in ep.items() if k != "gate"}
        if self.config.ani:
            self.controller.update(mean["entropy"] / self.log_k)
        if self.episodes == 0:
            self.ema_fast = self.ema_slow = self._ep_return
        else:
            self.ema_fast += self.config.trend_fast * (self._ep_return - self.ema_fast)
            self.ema_slow += self.config.trend_slow * (self._ep_return - self.ema_slow)
        gate = np.mean(ep["gate"], axis=0) if ep["gate"] else np.full(3, math.nan)
        self.episodes += 1
        self._ep_return = 0.0
        self._reset_episode_stats()
        return {
            "loss": mean["loss"],
            "epsilon": math.nan,
            "noise_scale": mean["noise_scale"],
            "entropy": mean["entropy"],
            "epistemic": mean["epistemic"],
            "aleatoric": mean["aleatoric"],
            "gate_short": float(gate[0]),
            "gate_medium": float(gate[1]),
            "gate_long": float(gate[2]),
        }

    # ------------------------------------------------------------ checkpoints

    def state_dict(self, full: bool = False) -> dict[str, Any]:
        """Config, spec and weights; `full` adds optimizer, RNG, controller, EMAs and counters."""
        state: dict[str, Any] = {
            "algo": self.algo,
            "config": config_to_dict(self.config),
            "spec": self.spec.to_dict(),
            "seed": self.seed,
            "actor": _weights(self.actor),
            "critic": _weights(self.critic),
            "gate": _weights(self.gate) if self.gate is not None else None,
        }
        if full:
            state["train"] = {
                "optimizer": copy.deepcopy(self.optimizer.state_dict()),
                "torch_rng": self.gen.get_state(),
                "numpy_rng": self.rng.bit_generator.state,
                "noise_base": self.controller.sigma,
                "ema_fast": self.ema_fast,
                "ema_slow": self.ema_slow,
                "episodes": self.episodes,
                "updates": self.updates,
                "steps": self.steps,
            }
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from state_dict(); a checkpoint that does not fit is a CheckpointError."""
        check_spec(state.get("spec"), self.spec)
        if (state.get("gate") is None) != (self.gate is None):
            raise CheckpointError("checkpoint and agent disagree on dvn (the gate network)")
        try:
            self.actor.load_state_dict(state["actor"])
            self.critic.load_state_dict(state["critic"])
            if self.gate is not None:
                self.gate.load_state_dict(state["gate"])
            train = state.get("train")
            if train is not None:
                self.optimizer.load_state_dict(train["optimizer"])
                self.gen.set_state(train["torch_rng"])
                self.rng.bit_generator.state = train["numpy_rng"]
                self.controller.sigma = float(train["noise_base"])
                self.ema_fast = float(train["ema_fast"])
                self.ema_slow = float(train["ema_slow"])
                self.episodes = int(train["episodes"])
                self.updates = int(train["updates"])
                self.steps = int(train["steps"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CheckpointError(
                f"checkpoint does not fit this {self.algo} ({first[:160]})"
            ) from None
