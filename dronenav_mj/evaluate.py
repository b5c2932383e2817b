"""Greedy evaluation: episode rollouts, policies (agent, A*, random) and the per-run metrics."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from dronenav_mj.maps import Cell, astar_path, optimal_length, path_actions

Policy = Callable[[np.ndarray, dict[str, Any]], int]
"""A policy maps (observation, last info) to an action."""

EVAL_KEYS = (
    "episodes",
    "success_rate",
    "collision_rate",
    "timeout_rate",
    "unstable_rate",
    "mean_return",
    "mean_length",
    "path_ratio",
)


def agent_policy(agent: Any) -> Policy:
    """The greedy policy of an agent (ε = 0)."""
    return lambda obs, info: agent.act(obs, explore=False)


def astar_policy(env: gym.Env) -> Policy:
    """The A* oracle: from the current cell (and phase), the first action of a shortest path."""
    base = env.unwrapped

    def policy(obs: np.ndarray, info: dict[str, Any]) -> int:
        wait = base.task.allow_wait
        path = astar_path(base.grid, base.cell, base.goal, phase=base._steps, allow_wait=wait)
        if path is None or len(path) < 2:
            return 0
        return path_actions(path[:2], base.grid.size, wait)[0]

    return policy


def random_policy(seed: int = 0) -> Policy:
    """Uniformly random actions from a seeded generator."""
    rng = np.random.default_rng(seed)
    return lambda obs, info: int(rng.integers(4))


def rollout(
    env: gym.Env,
    policy: Policy,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one episode; return its outcome, length, return, cells and (physics) flight figures."""
    obs, info = env.reset(seed=seed, options=options)
    base = env.unwrapped
    start, goal = base.cell, base.goal
    odometer = _Odometer(base) if hasattr(base, "_tick_hook") else None
    cells: list[Cell] = [start]
    total, length = 0.0, 0
    physics_steps, flight_time = 0, 0.0
    min_clearance = math.inf
    terminated = truncated = False
    while not (terminated or truncated):
        action = policy(obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        length += 1
        cells.append(tuple(info["cell"]))
        physics_steps += int(info.get("physics_steps", 0))
        flight_time += float(info.get("action_time", 0.0))
        if "min_clearance" in info:
            min_clearance = min(min_clearance, float(info["min_clearance"]))
    if odometer is not None:
        odometer.detach()
    success = bool(info.get("is_success"))
    optimum = optimal_length(base.grid, start, goal)
    result: dict[str, Any] = {
        "start": list(start),
        "goal": list(goal),
        "success": success,
        "collision": bool(info.get("collision")),
        "unstable": bool(info.get("unstable", False)),
        "timeout": bool(truncated and not info.get("unstable", False)),
        "return": total,
        "length": length,
        "optimal_length": optimum,
        "path_ratio": length / optimum if success else math.nan,
        "cells": [list(c) for c in cells],
    }
    if physics_steps:
        result.update(
            physics_steps=physics_steps,
            flight_time=flight_time,
            flown_distance=odometer.distance if odometer is not None else math.nan,
            min_clearance=min_clearance,
        )
    return result


class _Odometer:
    """Horizontal distance flown, summed at every controller tick of a physics env."""

    def __init__(self, env: Any) -> None:
        self.env, self.previous = env, env._tick_hook
        self.distance = 0.0
        self.last = (float(env.data.qpos[0]), float(env.data.qpos[1]))
        env._tick_hook = self

    def __call__(self, env: Any) -> None:
        x, y = float(env.data.qpos[0]), float(env.data.qpos[1])
        self.distance += math.hypot(x - self.last[0], y - self.last[1])
        self.last = (x, y)
        if self.previous is not None:
            self.previous(env)

    def detach(self) -> None:
        """Give the env its previous hook back."""
        self.env._tick_hook = self.previous


def evaluate(
    env: gym.Env,
    policy: Policy,
    episodes: int = 10,
    seed: int = 0,
    pairs: Sequence[tuple[Cell, Cell]] | None = None,
) -> dict[str, Any]:
    """Greedy episodes (on given start/goal pairs, or the env's own); rates and means over them."""
    if episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes}")
    results = []
    for i in range(episodes):
        options = None
        if pairs:
            s, g = pairs[i % len(pairs)]
            options = {"start": tuple(s), "goal": tuple(g)}
        results.append(rollout(env, policy, seed=seed if i == 0 else None, options=options))
    return summarize(results)


def summarize(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates and means of a list of rollouts."""
    n = len(results)
    ok = [r for r in results if r["success"]]
    out: dict[str, Any] = {
        "episodes": n,
        "success_rate": sum(r["success"] for r in results) / n,
        "collision_rate": sum(r["collision"] for r in results) / n,
        "timeout_rate": sum(r["timeout"] for r in results) / n,
        "unstable_rate": sum(r["unstable"] for r in results) / n,
        "mean_return": float(np.mean([r["return"] for r in results])),
        "mean_length": float(np.mean([r["length"] for r in results])),
        "path_ratio": float(np.mean([r["path_ratio"] for r in ok])) if ok else math.nan,
    }
    if "physics_steps" in results[0]:
        for key in ("physics_steps", "flight_time", "flown_distance"):
            out[f"mean_{key}"] = float(np.mean([r[key] for r in results]))
        out["min_clearance"] = float(min(r["min_clearance"] for r in results))
    out["rollouts"] = results
    return out


def heldout_pairs(
    grid: Any, count: int = 20, seed: int = 12345, min_length: int = 4
) -> list[tuple[Cell, Cell]]:
    """A fixed set of start/goal pairs of a map, never the map's own, for generalization tests."""
    cells = sorted(grid.reachable_from(grid.start))
    rng = np.random.default_rng(seed)
    pairs: list[tuple[Cell, Cell]] = []
    for _ in range(100 * count):
        i, j = rng.choice(len(cells), size=2, replace=False)
        pair = (cells[int(i)], cells[int(j)])
        if pair == (grid.start, grid.goal) or pair in pairs:
            continue
        if optimal_length(grid, *pair) < min_length:
            continue
        pairs.append(pair)
        if len(pairs) == count:
            break
    return pairs


def learning_curve(evals: list[tuple[int, int, float, bool]]) -> dict[str, Any]:
    """From periodic greedy evaluations (episode, env_steps, wall_s, success): when it was solved.

    Solved = the first evaluation from which every later evaluation succeeds.
    """
    solved_at = None
    for i in range(len(evals)):
        if all(s for *_, s in evals[i:]):
            solved_at = evals[i]
            break
    return {
        "evaluations": [list(e) for e in evals],
        "solved": solved_at is not None,
        "episodes_to_solve": solved_at[0] if solved_at else None,
        "steps_to_solve": solved_at[1] if solved_at else None,
        "wall_to_solve": solved_at[2] if solved_at else None,
    }
