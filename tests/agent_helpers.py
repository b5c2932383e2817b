"""A tiny episode loop and greedy rollout for the agent tests (until train.fit takes over)."""

from __future__ import annotations

from typing import Any

import torch

from dronenav_mj.agents.base import Agent
from dronenav_mj.maps import parse_text

# Tiny nets run fastest on one thread; two intra-op threads on a busy 2-core box are 10× slower.
torch.set_num_threads(1)

SMALL_MAP = parse_text(
    """\
...G.
.#.#.
.#...
...#.
S....
""",
    name="small5",
)
"""5×5 with four pillars, start (0, 0), goal (3, 4); A* optimum 7 moves."""


def run_episodes(agent: Agent, env: Any, episodes: int, seed: int = 0) -> list[dict[str, float]]:
    """Train for `episodes` episodes; one row of agent stats plus return/length/success each."""
    rows = []
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        total, steps = 0.0, 0
        while True:
            action = agent.act(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(obs, action, reward, next_obs, terminated, truncated)
            total += reward
            steps += 1
            obs = next_obs
            if terminated or truncated:
                break
        row = dict(agent.end_episode())
        row.update(ret=total, length=float(steps), success=float(info["is_success"]))
        rows.append(row)
        obs, _ = env.reset()
    return rows


def greedy_rollout(agent: Agent, env: Any) -> tuple[bool, int, list[int]]:
    """One greedy episode: (reached the goal, moves, actions)."""
    obs, _ = env.reset()
    actions = []
    while True:
        action = agent.act(obs, explore=False)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return bool(info["is_success"]), len(actions), actions
