"""Lockstep training: K grid-world runs of one algorithm in one process, one lane per run.

The lanes' envs are GridNavVectorEnv copies (one vector env per distinct env config shared by
several lanes, a GridNavEnv for a lane alone with its config; reset by this loop so that each
lane draws its start/goal pairs from its own run's generator, as GridNavEnv does); the learners are batched (agents.batched_dqn, agents.batched_qlearning).
Lanes that have finished their episode budget leave the learner. Each run writes an ordinary
run directory (config.json, metrics.csv, agent.pt, summary.json) that `eval` reads.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj import mdp
from dronenav_mj.agents.base import EnvSpec, atomic_write_bytes, save_checkpoint
from dronenav_mj.runlog import RunLog
from dronenav_mj.train import (
    RunConfig,
    env_from_config,
    metrics_csv,
    prepare_out_dir,
    training_summary,
    vector_env_from_config,
    write_json,
)

LaneHook = Callable[[int, dict[str, Any], "Lane"], None]
"""Called as hook(run index, metrics row, lane) after each finished episode; `lane()` builds
the run's agent as it is now (an ordinary Agent; use the lane during the hook only)."""


class Lane:
    """A run's lane of the learner as a LaneHook sees it: calling it builds the run's agent as
    it is now; `greedy_layers()` copies its greedy Q-net layers (None for a learner without
    one), which agents.dqn.stacked_greedy scores with other lanes' in one batch."""

    def __init__(self, learner: Any, pos: int) -> None:
        self.learner, self.pos = learner, pos

    def __call__(self) -> Any:
        return self.learner.lane_agent(self.pos)

    def greedy_layers(self) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """The lane's greedy layers now (copies), or None."""
        layers = getattr(self.learner, "greedy_layers", None)
        return None if layers is None else layers(self.pos)


DQN_ALGOS = ("dqn", "double-dqn", "dueling-dqn")
TABULAR_ALGOS = ("qlearning",)
AC_ALGOS = ("anidvn", "ac", "ac-ani", "ac-dvn")


def _agent_config(cfg: RunConfig) -> Any:
    from dronenav_mj.agents.base import config_from_dict
    from dronenav_mj.agents.registry import REGISTRY

    config_cls, _, preset = REGISTRY[cfg.algo]
    return config_from_dict(config_cls, {**preset, **cfg.agent}, where=f"{cfg.algo} config")


def lockstep_problem(cfg: RunConfig) -> str | None:
    """Why this run cannot train in a lockstep group (None when it can)."""
    if cfg.world != "grid":
        return "lockstep training covers the grid world"
    if cfg.num_envs != 1:
        return "lockstep training gives each run one env (num_envs 1)"
    if cfg.algo in TABULAR_ALGOS:
        return None
    if cfg.algo in AC_ALGOS:
        return (
            f"{cfg.algo} updates each run on its own segment, after n_steps steps or at its "
            "episode's end, so runs update at different steps on segments of different "
            "lengths; one batched update would need padded matmuls and masked means, which "
            "round differently from a run alone"
        )
    if cfg.algo not in DQN_ALGOS:
        return f"{cfg.algo} has no lockstep learner"
    from dronenav_mj.agents.batched_dqn import lockstep_problem as dqn_problem

    return dqn_problem(_agent_config(cfg))


def group_key(cfg: RunConfig) -> tuple | None:
    """Runs with equal keys can share a lockstep group (None: this run trains alone)."""
    if lockstep_problem(cfg) is not None:
        return None
    spec = EnvSpec.of_env(env_from_config(cfg))
    return (cfg.algo, repr(_agent_config(cfg)), spec.obs_dim, spec.n_actions)


def make_learner(cfgs: list[RunConfig], specs: list[EnvSpec] | None = None) -> Any:
    """The batched learner of a group of runs that share algo, agent config and obs size."""
    cfg = cfgs[0]
    if specs is None:
        specs = [EnvSpec.of_env(env_from_config(c)) for c in cfgs]
    config = _agent_config(cfg)
    seeds = [c.seed for c in cfgs]
    if cfg.algo in TABULAR_ALGOS:
        from dronenav_mj.agents.batched_qlearning import BatchedQLearning

        return BatchedQLearning(specs, config, seeds, algo=cfg.algo)
    from dronenav_mj.agents.batched_dqn import BatchedDQN

    return BatchedDQN(specs, config, seeds, algo=cfg.algo)


class LaneEnvs:
    """One grid env lane per run: vector envs for runs with equal env configs (a GridNavEnv
    for a run alone with its config, e.g. on its own map), reset here.

    Slips are drawn here, one uniform per step from the lane's own generator as GridNavEnv
    draws them from its `np_random`, and the envs (built without slip) execute them.
    """

    def __init__(self, cfgs: list[RunConfig]) -> None:
        from dataclasses import replace

        from gymnasium.utils import seeding

        groups: dict[str, list[int]] = {}
        for i, c in enumerate(cfgs):
            env_part = {k: v for k, v in c.to_dict().items() if k not in ("algo", "agent", "seed")}
            env_part.pop("episodes")
            env_part.pop("max_env_steps")
            groups.setdefault(repr(env_part), []).append(i)
        self.k = len(cfgs)
        self.parts: list[tuple[np.ndarray, Any]] = []
        self.singles: dict[int, Any] = {}
        """Lanes alone with their env config: a plain GridNavEnv (a vector env of one copy
        costs several times its step), drawing its pairs from the lane's generator."""
        self.retired: set[int] = set()
        self.slip = np.array([mdp.check_slip(c.env.get("slip", 0.0)) for c in cfgs])
        self.rngs = [seeding.np_random(c.seed)[0] for c in cfgs]
        for lanes in groups.values():
            cfg = replace(cfgs[lanes[0]], env={**cfgs[lanes[0]].env, "slip": 0.0})
            if len(lanes) == 1:
                env = env_from_config(cfg)
                env.unwrapped.np_random = self.rngs[lanes[0]]
                self.singles[lanes[0]] = env
                continue
            venv = vector_env_from_config(
                replace(cfg, num_envs=len(lanes)), autoreset_mode="Disabled"
            )
            self.parts.append((np.array(lanes), venv))
        space = (
            self.parts[0][1].single_observation_space
            if self.parts
            else next(iter(self.singles.values())).observation_space
        )
        self.obs = np.zeros((self.k, space.shape[0]), dtype=np.float32)

    def _part_of(self, lanes: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, Any]]:
        out = []
        for members, venv in self.parts:
            local = np.flatnonzero(np.isin(members, lanes))
            if local.size:
                out.append((members[local], local, venv))
        return out

    def reset(self, lanes: np.ndarray, retire: np.ndarray | None = None) -> None:
        """New episodes for `lanes`, each pair drawn from the lane's generator; `retire` lanes
        (their runs are over) get the map's own pair, drawing nothing."""
        lanes = np.asarray(lanes, dtype=np.int64)
        retired = set() if retire is None else set(int(r) for r in retire)
        for lane in (int(j) for j in lanes if int(j) in self.singles):
            if lane in retired:
                self.retired.add(lane)  # no longer stepped: its run is over
            else:
                self.obs[lane] = self.singles[lane].reset()[0]
        for members, local, venv in self._part_of(lanes):
            b = venv.num_envs
            mask = np.zeros(b, dtype=bool)
            mask[local] = True
            options: dict[str, Any] = {"reset_mask": mask}
            task = venv.task
            if task.start_goal == "random":
                start = np.zeros((b, task.grid.dims), dtype=np.int64)
                goal = np.zeros((b, task.grid.dims), dtype=np.int64)
                for lane, i in zip(members, local):
                    if int(lane) in retired:
                        s, g = task.grid.start, task.grid.goal
                    else:
                        s, g = task.sample_pair(self.rngs[lane], None)
                    start[i], goal[i] = s, g
                options.update(start=start, goal=goal)
            obs, _ = venv.reset(options=options)
            self.obs[members] = obs[local]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
        """Step every lane; (next_obs, reward, terminated, truncated, success, collision, off_grid)."""
        k = self.k
        reward = np.zeros(k)
        term = np.zeros(k, dtype=bool)
        trunc = np.zeros(k, dtype=bool)
        success = np.zeros(k, dtype=bool)
        collision = np.zeros(k, dtype=bool)
        off = np.zeros(k, dtype=bool)
        nxt = np.empty_like(self.obs)
        actions = np.array(actions)
        for lane in np.flatnonzero(self.slip):
            u = float(self.rngs[lane].random())
            actions[lane] = mdp.slip_action(int(actions[lane]), u, float(self.slip[lane]))[0]
        for members, venv in self.parts:
            o, r, te, tr, info = venv.step(actions[members])
            nxt[members], reward[members], term[members], trunc[members] = o, r, te, tr
            success[members] = info["is_success"]
            collision[members] = info["collision"]
            off[members] = info["off_grid"]
        for lane, env in self.singles.items():
            if lane in self.retired:
                nxt[lane] = self.obs[lane]
                continue
            o, r, te, tr, info = env.step(int(actions[lane]))
            nxt[lane], reward[lane], term[lane], trunc[lane] = o, r, te, tr
            success[lane], collision[lane] = info["is_success"], info["collision"]
            off[lane] = info["off_grid"]
        return nxt, reward, term, trunc, success, collision, off

    def close(self) -> None:
        """Close the envs."""
        for _, venv in self.parts:
            venv.close()
        for env in self.singles.values():
            env.close()


def fit_lockstep(
    cfgs: list[RunConfig],
    learner: Any,
    on_episode: LaneHook | None = None,
    progress: bool = False,
) -> tuple[list[list[dict[str, Any]]], list[Any]]:
    """Train every run of `cfgs` for its episode budget (and env-step budget, as `fit` does):
    per run its metrics rows (as `fit` writes them) and its trained agent, an ordinary Agent."""
    from tqdm import tqdm

    from dronenav_mj.train import metrics_row

    k = len(cfgs)
    budget = np.array([c.episodes for c in cfgs])
    step_budget = np.array([c.max_env_steps or np.iinfo(np.int64).max for c in cfgs])
    envs = LaneEnvs(cfgs)
    rows: list[list[dict[str, Any]]] = [[] for _ in range(k)]
    agents: list[Any] = [None] * k
    ret = np.zeros(k)
    length = np.zeros(k, dtype=np.int64)
    off = np.zeros(k, dtype=np.int64)
    env_steps = np.zeros(k, dtype=np.int64)
    active = np.arange(k)
    bar = tqdm(total=int(budget.sum()), disable=not progress, desc=f"{cfgs[0].algo} x{k}")
    t0 = time.perf_counter()
    try:
        envs.reset(active)
        actions = np.zeros(k, dtype=np.int64)
        while active.size:
            obs = envs.obs[active]
            actions[active] = learner.act(obs, explore=True)
            nxt, reward, term, trunc, success, collision, off_grid = envs.step(actions)
            a = active
            trunc[a] |= env_steps[a] + length[a] + 1 >= step_budget[a]  # the budget is spent
            learner.observe(obs, actions[a], reward[a], nxt[a], term[a], trunc[a])
            ret[a] += reward[a]
            length[a] += 1
            off[a] += off_grid[a]
            envs.obs[a] = nxt[a]
            done = term | trunc
            done_pos = np.flatnonzero(done[a])
            if not done_pos.size:
                if done.any():  # only lanes of finished runs: restart them, drawing nothing
                    envs.reset(np.flatnonzero(done), retire=np.flatnonzero(done))
                continue
            stats = learner.end_episode(done_pos)
            wall = round(time.perf_counter() - t0, 4)
            finished = []
            for pos, st in zip(done_pos, stats):
                i = int(a[pos])
                env_steps[i] += length[i]
                row = metrics_row(
                    len(rows[i]) + 1,
                    env_steps[i],
                    ret[i],
                    length[i],
                    success[i],
                    collision[i],
                    off[i],
                    st,
                    wall,
                )
                rows[i].append(row)
                if on_episode is not None:
                    on_episode(i, row, Lane(learner, int(pos)))
                ret[i], length[i], off[i] = 0.0, 0, 0
                bar.update(1)
                if len(rows[i]) >= budget[i] or env_steps[i] >= step_budget[i]:
                    finished.append(i)
            idle = np.setdiff1d(np.flatnonzero(done), a)
            envs.reset(
                np.concatenate([a[done_pos], idle]),
                retire=np.concatenate([np.array(finished, dtype=np.int64), idle]),
            )
            if finished:
                stay = np.flatnonzero(~np.isin(a, finished))
                for i in finished:
                    agents[i] = learner.lane_agent(int(np.flatnonzero(a == i)[0]))
                active = a[stay]
                if active.size:
                    learner.keep(stay)
    finally:
        bar.close()
        envs.close()
    return rows, agents


def train_group(
    cfgs: list[RunConfig],
    outs: list[str | Path],
    progress: bool = True,
    on_episode: LaneHook | None = None,
    tensorboard: bool | None = None,
    hold: Callable[[dict[str, Any]], bool] | None = None,
) -> list[dict[str, Any]]:
    """Train runs in lockstep and write each one's run directory, as train_run does
    (`tensorboard` as there: None writes event files when TensorBoard is installed).

    `hold(row)` is True while `on_episode` has yet to fill in that row (an evaluation it runs
    later, batched with other lanes'): the run's live log waits for it, rows in order."""
    from dronenav_mj import __version__
    from dronenav_mj.maps import load_map

    if len(cfgs) != len(outs) or not cfgs:
        raise ValueError("train_group needs one output directory per run")
    keys = set()
    for c in cfgs:
        c.validate()
        problem = lockstep_problem(c)
        if problem:
            raise ValueError(f"seed {c.seed}: {problem}")
        keys.add(group_key(c))
    if len(keys) != 1:
        raise ValueError("runs of a lockstep group must share algo, agent config and obs size")
    learner = make_learner(cfgs)
    tmps = [prepare_out_dir(o) for o in outs]
    try:
        for c, tmp, agent_config in zip(cfgs, tmps, [learner.config] * len(cfgs)):
            config = c.to_dict()
            config["agent_config"] = asdict(agent_config)
            config["map_text"] = load_map(c.map, c.start, c.goal).to_text()
            config["version"] = __version__
            write_json(tmp / "config.json", config)
        logs = [RunLog(tmp, [], tensorboard) for tmp in tmps]
        waiting: list[deque[dict[str, Any]]] = [deque() for _ in cfgs]

        def release(ready: Callable[[dict[str, Any]], bool]) -> None:
            for log, queue in zip(logs, waiting):
                while queue and ready(queue[0]):
                    log.episode(queue.popleft())

        def logged(i: int, row: dict[str, Any], lane: Lane) -> None:
            if on_episode is not None:
                on_episode(i, row, lane)
            waiting[i].append(row)
            release(lambda r: hold is None or not hold(r))

        t0 = time.perf_counter()
        try:
            rows, agents = fit_lockstep(cfgs, learner, logged, progress)
            release(lambda r: True)
        finally:
            for log in logs:
                log.close()
        wall = time.perf_counter() - t0
        summaries = []
        for i, tmp in enumerate(tmps):
            atomic_write_bytes(tmp / "metrics.csv", metrics_csv(rows[i]).encode())
            save_checkpoint(tmp / "agent.pt", agents[i].state_dict())
            summary = training_summary(rows[i], rows[i][-1]["wall_s"] if rows[i] else wall)
            write_json(tmp / "summary.json", summary)
            summaries.append(summary)
        for tmp, out in zip(tmps, outs):
            out = Path(out)
            if out.is_dir():
                out.rmdir()
            os.replace(tmp, out)
    except BaseException:
        for tmp in tmps:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summaries


def parse_seeds(text: str) -> list[int]:
    """Seeds from a comma list and/or ranges: "0,3", "0-9", "0-2,7" (ValueError naming the bad part)."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, dash, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if dash else (int(part), int(part))
        except ValueError:
            raise ValueError(f"--seeds {text!r}: {part!r} is not a seed or a range A-B") from None
        if first < 0 or last < first:
            raise ValueError(f"--seeds {text!r}: {part!r} is not a non-negative range A-B")
        seeds.extend(range(first, last + 1))
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: a seed is named twice")
    return seeds


def train_seeds(
    cfg: RunConfig,
    seeds: list[int],
    out: str | Path,
    group_size: int = 0,
    progress: bool = True,
) -> dict[int, dict[str, Any]]:
    """One run per seed into out/seed-S; lockstep groups of `group_size` (0: all) where the
    algorithm allows, else one ordinary run after another. Returns the summaries by seed."""
    from dataclasses import replace

    from dronenav_mj.train import train_run

    out = Path(out)
    cfgs = [replace(cfg, seed=s) for s in seeds]
    outs = [out / f"seed-{s}" for s in seeds]
    for o in outs:
        if o.exists() and (not o.is_dir() or any(o.iterdir())):
            raise ValueError(f"{o}: run directory already exists and is not empty")
    cfg.validate()
    if lockstep_problem(cfg) is not None:
        return {c.seed: train_run(c, o, progress=progress) for c, o in zip(cfgs, outs)}
    size = group_size or len(cfgs)
    summaries: dict[int, dict[str, Any]] = {}
    for i in range(0, len(cfgs), size):
        chunk = slice(i, i + size)
        for c, s in zip(cfgs[chunk], train_group(cfgs[chunk], outs[chunk], progress)):
            summaries[c.seed] = s
    return summaries
