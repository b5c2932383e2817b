"""Episodes of the multi-drone worlds: fly a joint plan, replay joint actions, compare worlds."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dronenav_mj.mapf import Plan, path_actions


def outcome_label(info: dict[str, Any]) -> str:
    """One drone's step outcome: goal, collision, off_grid or move."""
    if info["is_success"]:
        return "goal"
    if info["collision"]:
        return "collision"
    return "off_grid" if info["off_grid"] else "move"


def replay(env: Any, joint: Sequence[Sequence[int]], seed: int = 0) -> list[dict[str, tuple]]:
    """Step a multi-drone env through joint actions (row t, drone i) until no drone is left.

    Returns one dict per step: agent -> (outcome, cell, collision_with) for the agents that
    stepped.
    """
    env.reset(seed=seed)
    trace = []
    for row in joint:
        if not env.agents:
            break
        acts = {a: int(row[i]) for i, a in enumerate(env.possible_agents) if a in env.agents}
        _, _, _, _, infos = env.step(acts)
        trace.append(
            {a: (outcome_label(v), v["cell"], tuple(v["collision_with"])) for a, v in infos.items()}
        )
    return trace


def plan_joint_actions(env: Any, plan: Plan) -> list[list[int]]:
    """The joint actions (row t, drone i) that fly a plan; drones already gone get 0."""
    grid = env.task.grid
    per = [path_actions(grid, p, env.task.allow_wait) for p in plan.paths]
    return [[a[t] if t < len(a) else 0 for a in per] for t in range(plan.makespan)]


def plan_outcome(trace: list[dict[str, tuple]]) -> dict[str, Any]:
    """Arrival step of each drone that reached its goal, and the drones that collided."""
    arrived: dict[str, int] = {}
    collided: dict[str, tuple] = {}
    for t, step in enumerate(trace, 1):
        for a, (outcome, _, hit) in step.items():
            if outcome == "goal":
                arrived[a] = t
            elif outcome == "collision":
                collided[a] = hit
    return {"arrived": arrived, "collided": collided, "sum_of_costs": sum(arrived.values())}


def random_joint(
    rng: np.random.Generator, steps: int, k: int, n_actions: int = 4
) -> list[list[int]]:
    """A random joint action sequence."""
    return rng.integers(0, n_actions, size=(steps, k)).tolist()


def compare(a: list[dict[str, tuple]], b: list[dict[str, tuple]]) -> tuple[int, int]:
    """(drone-steps that agree, drone-steps compared) of two traces of the same actions."""
    agree = total = 0
    for sa, sb in zip(a, b):
        for agent in set(sa) | set(sb):
            total += 1
            agree += sa.get(agent) == sb.get(agent)
    total += sum(len(s) for s in a[len(b) :]) + sum(len(s) for s in b[len(a) :])
    return agree, total
