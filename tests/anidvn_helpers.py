"""A tiny train/evaluate loop for the ANI+DVN tests (independent of train.py)."""

from __future__ import annotations

from typing import Any

from dronenav_mj.envs.grid import GridNavEnv

SMALL_MAP = """\
.....G
.##...
...#..
.#....
...##.
S.....
"""
"""6×6 with six obstacles; start (0,0), goal (5,5), A* 10 moves."""


def run_episodes(agent: Any, env: GridNavEnv, episodes: int, seed: int) -> list[dict[str, Any]]:
    """Train for `episodes` episodes; one dict of agent stats plus return/success per episode."""
    rows = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        ep_return, length, success = 0.0, 0, False
        while True:
            action = agent.act(obs, explore=True)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(obs, action, float(reward), next_obs, terminated, truncated)
            ep_return += float(reward)
            length += 1
            obs = next_obs
            if terminated or truncated:
                success = bool(info.get("is_success"))
                break
        rows.append(
            {**agent.end_episode(), "return": ep_return, "success": success, "length": length}
        )
    return rows


def greedy_rollout(agent: Any, env: GridNavEnv) -> tuple[bool, list[int]]:
    """One greedy episode from the fixed start: (reached the goal, actions taken)."""
    obs, _ = env.reset()
    actions: list[int] = []
    while True:
        action = agent.act(obs, explore=False)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return bool(info.get("is_success")), actions
