"""Training several drones from the multi-drone vector env: independent learners or one shared agent.

`shared=True` is parameter sharing: one agent (one network or table) acts for every drone on
its agent-centric observation and learns from every drone's transitions; `shared=False` gives
each drone its own agent of the same algorithm (independent learners, e.g. independent
Q-learning). Any single-drone algorithm of the registry can be used either way.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from dronenav_mj.agents.base import Agent, EnvSpec
from dronenav_mj.agents.registry import make_agent
from dronenav_mj.envs.multi_core import COLLISION, GOAL, MultiTask
from dronenav_mj.envs.multi_grid import MultiGridVectorEnv


def multi_spec(task: MultiTask) -> EnvSpec:
    """The single-drone EnvSpec of one drone's view of the multi-drone task."""
    return EnvSpec(
        int(task.observation_space.shape[0]),
        int(task.action_space.n),
        task.obs_mode,
        task.grid.size,
        tuple(float(v) for v in task.obs_scale),
    )


def make_multi_agents(
    algo: str,
    task: MultiTask,
    shared: bool = True,
    overrides: dict[str, object] | None = None,
    seed: int = 0,
) -> list[Agent]:
    """One agent per drone: the same object K times when shared, else K seeded agents."""
    spec = multi_spec(task)
    if shared:
        return [make_agent(algo, spec, overrides, seed=seed)] * task.k
    return [make_agent(algo, spec, overrides, seed=seed + i) for i in range(task.k)]


def _distinct(agents: list[Agent]) -> list[Agent]:
    seen: dict[int, Agent] = {}
    for a in agents:
        seen.setdefault(id(a), a)
    return list(seen.values())


def fit_multi(
    agents: list[Agent], env: MultiGridVectorEnv, episodes: int, seed: int = 0
) -> list[dict[str, Any]]:
    """Train until `episodes` episodes have finished over the env's copies; one row per episode."""
    b, k = env.num_envs, env.task.k
    obs = env.reset(seed=seed)
    sums = {
        key: np.zeros(b)
        for key in ("return", "length", "goals", "drone_collisions", "pillar_collisions", "soc")
    }
    rows: list[dict[str, Any]] = []
    env_steps = 0
    t0 = time.perf_counter()
    learners = _distinct(agents)
    while len(rows) < episodes:
        live = env.present & ~env.done[:, None]
        actions = np.zeros((b, k), dtype=np.intp)
        for i, j in zip(*np.nonzero(live)):
            actions[i, j] = agents[j].act(obs[i, j], explore=True)
        nxt, reward, term, trunc, info = env.step(actions)
        stepped = info["stepped"]
        for i, j in zip(*np.nonzero(stepped)):
            agents[j].observe(
                obs[i, j],
                int(actions[i, j]),
                float(reward[i, j]),
                nxt[i, j],
                bool(term[i, j]),
                bool(trunc[i, j]),
            )
        env_steps += int(stepped.sum())
        code = info["code"]
        sums["return"] += reward.sum(axis=1)
        sums["length"] += stepped.any(axis=1)
        sums["goals"] += (code == GOAL).sum(axis=1)
        sums["soc"] += ((code == GOAL) * sums["length"][:, None]).sum(axis=1)
        drone_hit = info["drone_collision"] & stepped
        sums["drone_collisions"] += drone_hit.sum(axis=1)
        sums["pillar_collisions"] += ((code == COLLISION) & ~drone_hit).sum(axis=1)
        for i in np.flatnonzero(env.done & stepped.any(axis=1)):
            stats: dict[str, float] = {}
            for agent in learners:
                stats = agent.end_episode()
            row = {
                "episode": len(rows) + 1,
                "env_steps": env_steps,
                **{key: float(v[i]) for key, v in sums.items()},
                "success": bool(sums["goals"][i] == k),
                "epsilon": float(stats.get("epsilon", float("nan"))),
                "wall_s": time.perf_counter() - t0,
            }
            rows.append(row)
            for v in sums.values():
                v[i] = 0.0
        obs = nxt
    return rows[:episodes]


def evaluate_multi(
    agents: list[Agent], env: Any, episodes: int = 1, seed: int = 0
) -> list[dict[str, Any]]:
    """Greedy episodes in a multi-drone ParallelEnv (grid or physics): one summary per episode."""
    out = []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        arrived: dict[str, int] = {}
        drone_hits = pillar_hits = 0
        t = 0
        while env.agents:
            t += 1
            acts = {
                a: agents[env.possible_agents.index(a)].act(obs[a], explore=False)
                for a in env.agents
            }
            obs, _, term, _, infos = env.step(acts)
            for a, info in infos.items():
                if info["is_success"]:
                    arrived[a] = t
                elif info["collision"]:
                    hit_drone = any(w in env.possible_agents for w in info["collision_with"])
                    drone_hits += hit_drone
                    pillar_hits += not hit_drone
        out.append(
            {
                "success": len(arrived) == len(env.possible_agents),
                "goals": len(arrived),
                "sum_of_costs": sum(arrived.values()),
                "makespan": max(arrived.values(), default=0),
                "drone_collisions": drone_hits,
                "pillar_collisions": pillar_hits,
                "steps": t,
            }
        )
    return out
