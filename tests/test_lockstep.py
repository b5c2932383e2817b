"""Lockstep training: K = 1 is today's `fit`, runs do not depend on their group, `train --seeds`."""

from __future__ import annotations

import json
import math

import pytest
import torch

from dronenav_mj.agents.base import EnvSpec, load_checkpoint
from dronenav_mj.agents.registry import make_agent
from dronenav_mj.cli import main
from dronenav_mj.lockstep import (
    fit_lockstep,
    lockstep_problem,
    make_learner,
    parse_seeds,
    train_group,
    train_seeds,
)
from dronenav_mj.train import RunConfig, env_from_config, fit, train_run


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as `train` and the trial workers run (fast on a loaded machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


QUICK_DQN = {"learning_starts": "150", "target_update_interval": "50"}


def _cfg(algo: str, seed: int, episodes: int, **kw) -> RunConfig:
    kw.setdefault("obs_mode", "relative")
    return RunConfig(algo=algo, map="paper10", episodes=episodes, seed=seed, **kw)


def _rows_single(cfg: RunConfig) -> list[dict]:
    env = env_from_config(cfg)
    agent = make_agent(cfg.algo, EnvSpec.of_env(env), cfg.agent, seed=cfg.seed)
    return fit(agent, env, cfg.episodes, cfg.seed)


def _rows_lockstep(cfgs: list[RunConfig]) -> list[list[dict]]:
    rows, _ = fit_lockstep(cfgs, make_learner(cfgs))
    return rows


def _comparable(rows: list[dict]) -> list[dict]:
    """Rows without wall time, NaN as a string (NaN != NaN)."""
    return [
        {
            k: "nan" if isinstance(v, float) and math.isnan(v) else v
            for k, v in r.items()
            if k != "wall_s"
        }
        for r in rows
    ]


@pytest.mark.parametrize(
    "algo,kw",
    [
        ("dqn", {"agent": QUICK_DQN}),
        ("qlearning", {"start_goal": "random", "obs_mode": "paper"}),
    ],
)
def test_one_lane_is_todays_fit_bit_for_bit(algo, kw):
    cfg = _cfg(algo, 3, 20, **kw)
    assert _comparable(_rows_lockstep([cfg])[0]) == _comparable(_rows_single(cfg))


@pytest.mark.parametrize(
    "algo,kw",
    [
        ("dqn", {"agent": QUICK_DQN, "start_goal": "random"}),
        (
            "dueling-dqn",
            {
                "agent": {**QUICK_DQN, "double": "true", "loss": "huber", "tau": "0.5"},
                "obs_mode": "patch",
            },
        ),
        ("dqn", {"agent": {**QUICK_DQN, "per": "true"}, "obs_mode": "paper"}),
        ("dqn", {"agent": {**QUICK_DQN, "n_step": "3", "max_grad_norm": "0.5"}}),
        ("qlearning", {}),
    ],
)
def test_a_run_does_not_depend_on_its_group(algo, kw):
    """Seed 3 beside {0} and beside {5, 7}: the same rows as seed 3 trained alone."""
    alone = _comparable(_rows_single(_cfg(algo, 3, 20, **kw)))
    for seeds in ([0, 3], [5, 3, 7]):
        rows = _rows_lockstep([_cfg(algo, s, 20, **kw) for s in seeds])
        assert _comparable(rows[seeds.index(3)]) == alone, seeds


SHARDED_DQN = {"learning_starts": "70", "target_update_interval": "50"}


@pytest.mark.parametrize(
    "agent",
    [
        SHARDED_DQN,
        {**SHARDED_DQN, "per": "true"},
        {**SHARDED_DQN, "n_step": "3", "max_grad_norm": "0.5"},
    ],
)
def test_shards_on_two_threads_do_not_change_a_run(agent):
    """With two torch threads BatchedDQN updates its lanes in two shards at once (threads of
    one torch thread each): seed 3, in the second shard, gives the rows of seed 3 alone."""
    kw = {"agent": agent, "start_goal": "random"}
    alone = _comparable(_rows_single(_cfg("dqn", 3, 20, **kw)))
    torch.set_num_threads(2)
    rows = _rows_lockstep([_cfg("dqn", s, 20, **kw) for s in (0, 5, 3)])
    assert _comparable(rows[2]) == alone


@pytest.mark.parametrize("algo", ["qlearning", "dqn"])
@pytest.mark.parametrize(
    "map_spec,kw",
    [
        ("random:8:0.15:4:3", {}),
        ("random:8:0.15:4:3", {"env": {"slip": 0.2}, "start_goal": "random"}),
        ("paper10", {"env": {"slip": 0.1}}),
    ],
)
def test_slip_and_movers_do_not_depend_on_the_group(algo, map_spec, kw):
    """Mover maps (each lane on its own phase) and slip (each lane draws from its own run's
    generator): seed 3 beside {0, 5} gives the rows of seed 3 alone."""
    agent = QUICK_DQN if algo == "dqn" else {}

    def cfg(seed: int) -> RunConfig:
        return RunConfig(
            algo=algo, map=map_spec, episodes=20, seed=seed, obs_mode="relative", agent=agent, **kw
        )

    assert lockstep_problem(cfg(3)) is None
    alone = _comparable(_rows_single(cfg(3)))
    rows = _rows_lockstep([cfg(s) for s in (0, 3, 5)])
    assert _comparable(rows[1]) == alone


def test_lanes_of_different_maps_and_budgets():
    """Runs on different maps with different budgets share a group; each matches its own fit."""
    cfgs = [
        RunConfig(algo="qlearning", map=m, episodes=e, seed=s, obs_mode="relative")
        for m, e, s in (("random:6:0.2:1", 30, 0), ("random:6:0.2:2", 12, 1), ("paper10", 20, 2))
    ]
    rows = _rows_lockstep(cfgs)
    for cfg, got in zip(cfgs, rows):
        assert len(got) == cfg.episodes
        assert _comparable(got) == _comparable(_rows_single(cfg))


def test_lockstep_q_learning_learns_the_small_map(tmp_path):
    cfgs = [
        RunConfig(
            algo="qlearning",
            map="physics5",
            episodes=150,
            seed=s,
            agent={"epsilon_decay_episodes": "75"},
        )
        for s in (0, 1)
    ]
    summaries = train_group(cfgs, [tmp_path / "a", tmp_path / "b"], progress=False)
    assert all(s["final_success_rate"] > 0.5 for s in summaries)


def test_train_seeds_writes_ordinary_run_dirs(tmp_path, capsys):
    out = tmp_path / "runs"
    args = ["train", "--algo", "dqn", "--obs", "relative", "--episodes", "12", "--no-progress"]
    args += ["--set", "learning_starts=50", "--seeds", "0,3", "--out", str(out)]
    assert main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == ["seed-0", "seed-3"]
    assert main(["eval", str(out / "seed-3"), "--episodes", "1"]) == 0
    single = tmp_path / "single"
    cfg = RunConfig(
        algo="dqn", episodes=12, seed=3, obs_mode="relative", agent={"learning_starts": "50"}
    )
    train_run(cfg, single, progress=False)
    assert (out / "seed-3" / "metrics.csv").read_text().count("\n") == 13
    lock, ref = load_checkpoint(out / "seed-3" / "agent.pt"), load_checkpoint(single / "agent.pt")
    for name, tensor in ref["online"].items():
        assert torch.equal(lock["online"][name], tensor), name
    assert json.loads((out / "seed-3" / "config.json").read_text())["seed"] == 3


def test_runs_that_cannot_share_updates_train_alone(tmp_path):
    """An algorithm without a lockstep learner gives ordinary runs one by one."""
    assert lockstep_problem(_cfg("anidvn", 0, 5)) is not None
    nstep = _cfg("dqn", 0, 5, agent={"n_step": "3", "learning_starts": "10"})
    assert "n-step" in lockstep_problem(nstep)
    summaries = train_seeds(_cfg("ac", 0, 3), [0, 1], tmp_path / "ac", progress=False)
    assert sorted(summaries) == [0, 1] and (tmp_path / "ac" / "seed-1" / "agent.pt").is_file()


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--seeds", "0,x"], "'x' is not a seed"),
        (["--seed", "1", "--seeds", "0,3"], "--seed or --seeds"),
        (["--group-size", "2"], "--seeds runs only"),
    ],
)
def test_train_seeds_bad_input_is_one_line(tmp_path, capsys, extra, message):
    code = main(["train", "--episodes", "2", "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "text,seeds", [("0,3", [0, 3]), ("0-3", [0, 1, 2, 3]), ("2-3,7", [2, 3, 7]), ("5", [5])]
)
def test_parse_seeds(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-1", "-2", "1,1", "0-2,2"])
def test_parse_seeds_rejects(text):
    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds(text)


def test_clipping_is_clip_grad_norm_of_each_lane():
    """Each lane's gradients clipped at a max norm that is no power of two come out as
    nn.utils.clip_grad_norm_ leaves a run's (its coefficient rounds twice, see _clip)."""
    from dronenav_mj.agents.batched_dqn import BatchedDQN
    from dronenav_mj.agents.dqn import DQNConfig, QNetwork

    k = 64
    spec = EnvSpec(obs_dim=6, n_actions=4, obs_mode="relative", map_size=10, obs_scale=(1.0,) * 6)
    learner = BatchedDQN([spec] * k, DQNConfig(max_grad_norm=10.0), list(range(k)))
    gen = torch.Generator().manual_seed(0)
    scale = 0.2 + 2 * torch.rand(k, generator=gen)
    grads = [
        torch.randn(d.shape, generator=gen) * scale.view(k, *[1] * (d.dim() - 1))
        for d in learner.data
    ]
    net = QNetwork(spec.obs_dim, spec.n_actions, (64, 64), False)
    want, norms = [], []
    for j in range(k):
        for p, g in zip(net.parameters(), grads):
            p.grad = g[j].clone()
        norms.append(float(torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)))
        want.append([p.grad for p in net.parameters()])
    assert sum(n > 10.0 for n in norms) > k // 2  # most lanes are clipped
    learner._clip(grads)
    for j in range(k):
        assert all(torch.equal(g[j], w) for g, w in zip(grads, want[j])), j
