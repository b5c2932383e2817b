"""The agent tests' training loop (train.fit) and a greedy rollout that records its actions."""

from __future__ import annotations

from typing import Any

import torch

from dronenav_mj.agents.base import Agent
from dronenav_mj.maps import parse_text
from dronenav_mj.train import fit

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


def run_episodes(agent: Agent, env: Any, episodes: int, seed: int = 0) -> list[dict[str, Any]]:
    """train.fit's metrics rows without wall_s, so two runs compare equal when they should."""
    return [
        {k: v for k, v in row.items() if k != "wall_s"} for row in fit(agent, env, episodes, seed)
    ]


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
