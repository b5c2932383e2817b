"""ANI+DVN actor-critic: uncertainty maths, the entropy controller, TD targets, learning, checkpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from agent_helpers import greedy_rollout, run_episodes

from dronenav_mj.agents.anidvn import (
    ANIDVNAgent,
    ANIDVNConfig,
    EntropyController,
    categorical_entropy,
    dirichlet_uncertainty,
    kl_to_uniform_dirichlet,
    lambda_returns,
)
from dronenav_mj.agents.base import CheckpointError, EnvSpec, load_checkpoint, save_checkpoint
from dronenav_mj.envs.grid import GridNavEnv
from dronenav_mj.maps import optimal_length, parse_text

SMALL_MAP = """\
.....G
.##...
...#..
.#....
...##.
S.....
"""
"""6×6 with six obstacles; start (0,0), goal (5,5), A* 10 moves."""

VARIANTS = {
    "anidvn": {},
    "ac": {"ani": False, "dvn": False},
    "ac-ani": {"dvn": False},
    "ac-dvn": {"ani": False},
}
STAT_KEYS = {
    "loss",
    "epsilon",
    "noise_scale",
    "entropy",
    "epistemic",
    "aleatoric",
    "gate_short",
    "gate_medium",
    "gate_long",
}


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny networks: intra-op threads only add overhead (25x slower on a busy 2-core box)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def small_env(obs_mode: str = "relative") -> GridNavEnv:
    """The 6×6 test map."""
    return GridNavEnv(parse_text(SMALL_MAP), obs_mode=obs_mode)


def make(env: GridNavEnv, seed: int = 0, **overrides: object) -> ANIDVNAgent:
    """An agent for `env` with config overrides."""
    return ANIDVNAgent(EnvSpec.of_env(env), ANIDVNConfig(**overrides), seed=seed)


# ---------------------------------------------------------------- ANI


def test_controller_raises_noise_below_target_and_lowers_it_above() -> None:
    ctrl = EntropyController(target=0.3, gain=1.0, sigma=0.5, lo=0.01, hi=5.0)
    rising = [ctrl.update(0.1) for _ in range(5)]
    assert all(b > a for a, b in zip([0.5] + rising, rising))
    falling = [ctrl.update(0.8) for _ in range(5)]
    assert all(b < a for a, b in zip([rising[-1]] + falling, falling))
    assert ctrl.update(0.3) == pytest.approx(falling[-1])  # at target: unchanged
    for _ in range(200):
        ctrl.update(1.0)
    assert ctrl.sigma == pytest.approx(0.01)  # clipped at σ_min
    for _ in range(200):
        ctrl.update(0.0)
    assert ctrl.sigma == pytest.approx(5.0)  # clipped at σ_max


def test_more_noise_gives_a_more_random_behaviour_policy() -> None:
    env = small_env()
    agent = make(env, uncertainty_gain=0.0)
    obs, _ = env.reset(seed=0)
    with torch.no_grad():  # a confident actor here: logits (6, 0, -3, -3)
        h = agent.actor.features(torch.as_tensor(obs)[None])[0]
        logits = torch.tensor([6.0, 0.0, -3.0, -3.0])
        agent.actor.head.weight.copy_(logits[:, None] * h[None, :] / h.dot(h))
        agent.actor.head.bias.zero_()
    entropies = []
    for sigma in (0.01, 0.5, 2.0, 8.0):
        agent.controller.sigma = sigma
        for _ in range(200):
            agent.act(obs, explore=True)
        stats = agent.end_episode()
        assert stats["noise_scale"] == pytest.approx(sigma)
        entropies.append(stats["entropy"])
    assert entropies[0] < 0.2
    assert all(b > a for a, b in zip(entropies, entropies[1:]))
    greedy = {agent.act(obs, explore=False) for _ in range(20)}
    assert len(greedy) == 1  # greedy acting ignores the noise


def test_agent_steps_the_controller_once_per_episode() -> None:
    env = small_env()
    agent = make(env, target_entropy=0.2, noise_init=0.5)
    rows = run_episodes(agent, env, 3, seed=0)
    # an untrained actor is near-uniform (entropy above target), so the noise must fall
    assert rows[0]["entropy"] / math.log(4) > 0.2
    assert agent.controller.sigma < 0.5


def test_epistemic_uncertainty_falls_as_evidence_grows() -> None:
    shape = torch.tensor([4.0, 2.0, 1.0, 1.0])
    scales = torch.tensor([1.0, 2.0, 5.0, 20.0, 100.0])
    alpha = 1.0 + scales[:, None] * shape
    probs, epistemic, _ = dirichlet_uncertainty(alpha)
    assert torch.all(epistemic[1:] < epistemic[:-1])
    assert torch.allclose(epistemic, 4.0 / alpha.sum(-1))
    assert torch.allclose(probs.sum(-1), torch.ones(5))
    # u = 1 exactly for no evidence (α = 1)
    assert float(dirichlet_uncertainty(torch.ones(1, 4))[1]) == pytest.approx(1.0)


def test_aleatoric_is_the_expected_entropy_under_the_dirichlet() -> None:
    alpha = torch.tensor([[3.0, 1.5, 1.0, 6.0], [1.0, 1.0, 1.0, 1.0], [50.0, 50.0, 50.0, 50.0]])
    _, _, aleatoric = dirichlet_uncertainty(alpha)
    rng = np.random.default_rng(0)
    samples = [torch.as_tensor(rng.dirichlet(a.numpy(), size=200_000)) for a in alpha]
    monte_carlo = torch.stack([categorical_entropy(p).mean() for p in samples]).float()
    assert torch.allclose(aleatoric, monte_carlo, atol=5e-3)
    # flat, well-evidenced policy: near-maximal aleatoric, low epistemic
    assert float(aleatoric[2]) > 0.95 * math.log(4)


def test_evidential_regularizer_is_zero_at_no_evidence() -> None:
    kl = kl_to_uniform_dirichlet(torch.tensor([[1.0, 1.0, 1.0, 1.0], [5.0, 1.0, 1.0, 1.0]]))
    assert float(kl[0]) == pytest.approx(0.0, abs=1e-6)
    assert float(kl[1]) > 0.0


def test_noise_scale_grows_with_epistemic_and_is_off_without_ani() -> None:
    env = small_env()
    agent = make(env, uncertainty_gain=2.0)
    base = agent.controller.sigma
    assert agent.noise_scale(0.0) == pytest.approx(base)
    assert agent.noise_scale(0.5) == pytest.approx(base * 2.0)
    assert agent.noise_scale(1.0) > agent.noise_scale(0.5)
    plain = make(env, ani=False)
    assert plain.noise_scale(1.0) == 0.0
    rows = run_episodes(plain, env, 3, seed=0)
    assert all(r["noise_scale"] == 0.0 for r in rows)


# ---------------------------------------------------------------- DVN


def test_gate_weights_are_a_distribution_over_three_heads() -> None:
    env = small_env()
    agent = make(env)
    stats = run_episodes(agent, env, 20, seed=0)[-1]  # a trained, non-uniform gate
    gen = torch.Generator().manual_seed(1)
    alpha = 1.0 + 30.0 * torch.rand((256, 4), generator=gen)
    w = agent.gate_weights(alpha)
    assert w.shape == (256, 3)
    assert torch.all(w >= 0)
    assert torch.allclose(w.sum(-1), torch.ones(256))
    assert stats["gate_short"] + stats["gate_medium"] + stats["gate_long"] == pytest.approx(1.0)


def test_each_head_td_target_uses_its_own_discount() -> None:
    gammas = torch.tensor([0.5, 0.9, 0.99])
    rewards = torch.tensor([1.0, -0.5, 2.0])
    next_values = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
    terminated = torch.tensor([0.0, 0.0, 1.0])
    cut = torch.tensor([False, True, True])  # step 1 truncated: bootstrap, but chain breaks
    one_step = lambda_returns(rewards, next_values, terminated, cut, gammas, lam=0.0)
    expected = torch.stack(
        [
            1.0 + gammas * next_values[0],
            -0.5 + gammas * next_values[1],
            torch.full((3,), 2.0),  # terminated: no bootstrap
        ]
    )
    assert torch.allclose(one_step, expected)
    # λ = 1: step 0 chains into step 1's return, step 1 bootstraps at its cut
    mc = lambda_returns(rewards, next_values, terminated, cut, gammas, lam=1.0)
    assert torch.allclose(mc[0], 1.0 + gammas * (-0.5 + gammas * next_values[1]))
    assert torch.allclose(mc[1], expected[1])


def test_agent_heads_use_short_medium_and_task_discount() -> None:
    env = small_env()
    agent = make(env, gamma=0.97, gamma_short=0.4, gamma_medium=0.8)
    assert agent.gammas.tolist() == pytest.approx([0.4, 0.8, 0.97])
    assert agent.critic(torch.zeros(1, 8)).shape == (1, 3)
    single = make(env, dvn=False, gamma=0.97)
    assert single.gammas.tolist() == pytest.approx([0.97])
    assert single.critic(torch.zeros(1, 8)).shape == (1, 1)
    stats = run_episodes(single, env, 2, seed=0)[-1]
    assert math.isnan(stats["gate_short"]) and math.isnan(stats["gate_long"])


# ---------------------------------------------------------------- learning


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_variant_solves_small_map(variant: str) -> None:
    env = small_env()
    agent = make(env, seed=1, **VARIANTS[variant])
    rows = run_episodes(agent, env, 150, seed=1)
    assert set(rows[-1]) >= STAT_KEYS
    assert all(math.isfinite(r["loss"]) for r in rows)
    success, _, actions = greedy_rollout(agent, small_env())
    assert success, f"{variant}: greedy policy did not reach the goal ({actions[:20]})"
    assert len(actions) == optimal_length(env.grid)


def test_same_seed_same_run() -> None:
    runs = []
    for _ in range(2):
        env = small_env()
        runs.append(run_episodes(make(env, seed=3), env, 15, seed=3))
    assert runs[0] == runs[1]
    env = small_env()
    other = run_episodes(make(env, seed=4), env, 15, seed=3)
    assert other != runs[0]


# ---------------------------------------------------------------- checkpoints


def greedy_table(agent: ANIDVNAgent, env: GridNavEnv) -> list[int]:
    """Greedy action in every free cell."""
    out = []
    for cell in env.grid.free_cells():
        if cell == env.grid.goal:
            continue
        obs, _ = env.reset(options={"start": cell})
        out.append(agent.act(obs, explore=False))
    return out


def test_save_load_round_trip_gives_identical_greedy_actions(tmp_path) -> None:
    env = small_env()
    agent = make(env, seed=0)
    run_episodes(agent, env, 40, seed=0)
    save_checkpoint(tmp_path / "agent.pt", agent.state_dict())
    state = load_checkpoint(tmp_path / "agent.pt")
    assert state["algo"] == "anidvn" and "train" not in state
    fresh = ANIDVNAgent(
        EnvSpec.from_dict(state["spec"]), ANIDVNConfig(**state["config"]), seed=state["seed"]
    )
    assert greedy_table(fresh, env) != greedy_table(agent, env)  # untrained differs
    fresh.load_state_dict(state)
    assert greedy_table(fresh, env) == greedy_table(agent, env)


def test_full_checkpoint_resumes_the_identical_run(tmp_path) -> None:
    env = small_env()
    agent = make(env, seed=5)
    run_episodes(agent, env, 10, seed=5)
    save_checkpoint(tmp_path / "full.pt", agent.state_dict(full=True))
    expected = run_episodes(agent, env, 10, seed=11)
    resumed = make(small_env(), seed=99)  # a different seed: everything must come from the file
    resumed.load_state_dict(load_checkpoint(tmp_path / "full.pt"))
    assert run_episodes(resumed, small_env(), 10, seed=11) == expected


def test_load_rejects_a_different_env_shape(tmp_path) -> None:
    agent = make(small_env("relative"))
    save_checkpoint(tmp_path / "agent.pt", agent.state_dict())
    state = load_checkpoint(tmp_path / "agent.pt")
    other = make(small_env("paper"))
    with pytest.raises(CheckpointError, match="obs size"):
        other.load_state_dict(state)
    no_gate = make(small_env("relative"), dvn=False)
    with pytest.raises(CheckpointError, match="dvn"):
        no_gate.load_state_dict(state)


def test_registry_presets_and_load_agent(tmp_path) -> None:
    from dronenav_mj.agents.registry import load_agent, make_agent

    env = small_env()
    spec = EnvSpec.of_env(env)
    for algo, (ani, dvn) in {
        "anidvn": (True, True),
        "ac": (False, False),
        "ac-ani": (True, False),
        "ac-dvn": (False, True),
    }.items():
        agent = make_agent(algo, spec, {"hidden": "32"}, seed=2)
        assert (agent.algo, agent.config.ani, agent.config.dvn) == (algo, ani, dvn)
        run_episodes(agent, env, 5, seed=2)
        save_checkpoint(tmp_path / f"{algo}.pt", agent.state_dict())
        loaded = load_agent(tmp_path / f"{algo}.pt", spec)
        assert loaded.algo == algo and loaded.config == agent.config
        assert greedy_table(loaded, env) == greedy_table(agent, env)
