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


def episode_outcome(info: dict[str, Any], truncated: bool, ended: bool = True) -> str:
    """How an episode ended, from its last step's info: success, collision, unstable or
    timeout; `running` while it goes on, `cut` when it was stopped early (`ended` False)."""
    if not ended:
        return "cut"
    if info.get("is_success"):
        return "success"
    if info.get("collision"):
        return "collision"
    if info.get("unstable"):
        return "unstable"
    return "timeout" if truncated else "running"


ActionHook = Callable[[Cell, int], None]
"""Called as hook(cell before, action) just before each step of a rollout."""
StepHook = Callable[[Cell, int, float, dict[str, Any]], None]
"""Called as hook(cell before, action, reward, info) after each step of a rollout."""


def rollout(
    env: gym.Env,
    policy: Policy,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    *,
    max_steps: int | None = None,
    on_reset: Callable[[np.ndarray, dict[str, Any]], None] | None = None,
    on_action: ActionHook | None = None,
    on_step: StepHook | None = None,
    trajectory: bool = False,
) -> dict[str, Any]:
    """Run one episode; return its outcome, length, return, cells and (physics) flight figures.

    The one episode loop of evaluation, videos, figures and the browser view: `max_steps` cuts
    the episode after that many actions (outcome "cut"); `on_reset(obs, info)`, `on_action` and
    `on_step` see it as it runs; `trajectory=True` adds the physics world's per-tick
    (sim_time, x, y, z) rows of the whole flight as `result["trajectory"]` (a numpy array).
    """
    base = env.unwrapped
    physics = hasattr(base, "record_trajectory")
    recorded = physics and base.record_trajectory
    if trajectory and physics:
        base.record_trajectory = True
    pieces: list[np.ndarray] = []
    try:
        obs, info = env.reset(seed=seed, options=options)
        start, goal = base.cell, base.goal
        if on_reset is not None:
            on_reset(obs, info)
        odometer = _Odometer(base) if physics else None
        run = _Run(start, goal)
        terminated = truncated = False
        while not (terminated or truncated):
            if max_steps is not None and run.length >= max_steps:
                break
            before = base.cell
            action = policy(obs, info)
            if on_action is not None:
                on_action(before, int(action))
            obs, reward, terminated, truncated, info = env.step(action)
            run.add(float(reward), info)
            if trajectory and physics:
                trace = info["trajectory"] if recorded else info.pop("trajectory")
                pieces.append(trace if not pieces else trace[1:])
            if on_step is not None:
                on_step(before, int(action), float(reward), info)
        if odometer is not None:
            odometer.detach()
    finally:
        if physics:
            base.record_trajectory = recorded
    distance = odometer.distance if odometer is not None else math.nan
    result = run.result(base.grid, info, truncated, distance, ended=terminated or truncated)
    if trajectory and physics:
        result["trajectory"] = np.concatenate(pieces) if pieces else np.zeros((0, 4))
    return result


class _Odometer:
    """Horizontal distance flown, summed at every controller tick of a physics env."""

    def __init__(self, env: Any) -> None:
        self.env, self.previous = env, env.on_tick
        self.distance = 0.0
        self.last = (float(env.data.qpos[0]), float(env.data.qpos[1]))
        env.on_tick = self

    def __call__(self, env: Any) -> None:
        x, y = float(env.data.qpos[0]), float(env.data.qpos[1])
        self.distance += math.hypot(x - self.last[0], y - self.last[1])
        self.last = (x, y)
        if self.previous is not None:
            self.previous(env)

    def detach(self) -> None:
        """Give the env its previous hook back."""
        self.env.on_tick = self.previous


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


def evaluate_nets(
    envs: Sequence[gym.Env],
    nets: Sequence[list[tuple[np.ndarray, np.ndarray]]],
    pairs: Sequence[Sequence[tuple[Cell, Cell]] | None],
    seed: int = 0,
) -> list[list[dict[str, Any]]]:
    """Greedy episodes of Q-nets (agents.dqn.NumpyGreedy layers), net j on envs[j] as
    `evaluate(envs[j], its policy, len(pairs[j]) or 1, seed, pairs[j])` runs them, all nets
    acting in one batched forward per step (agents.dqn.stacked_greedy, NumpyGreedy's numbers);
    per net its episodes' outcome, success, collision, return and length, as rollout gives
    them. The envs must be distinct objects."""
    from dronenav_mj.agents.dqn import stacked_greedy

    b = len(envs)
    stacked = [
        (np.stack([net[i][0] for net in nets]), np.stack([net[i][1] for net in nets]))
        for i in range(len(nets[0]))
    ]
    obs = np.zeros((b, *stacked[0][0].shape[2:]), dtype=np.float32)
    results: list[list[dict[str, Any]]] = [[] for _ in range(b)]
    total, length = np.zeros(b), np.zeros(b, dtype=np.int64)

    def reset(j: int) -> bool:
        episode, todo = len(results[j]), pairs[j]
        if episode >= (len(todo) if todo else 1):
            return False
        options = (
            {"start": tuple(todo[episode][0]), "goal": tuple(todo[episode][1])} if todo else None
        )
        obs[j] = envs[j].reset(seed=seed if episode == 0 else None, options=options)[0]
        total[j], length[j] = 0.0, 0
        return True

    live = [j for j in range(b) if reset(j)]
    nets_live, count = stacked, b
    while live:
        if len(live) != count:  # an evaluation is over: drop its net from the batch
            nets_live, count = [(w[live], c[live]) for w, c in stacked], len(live)
        actions = np.zeros(b, dtype=np.int64)
        actions[live] = stacked_greedy(nets_live, obs if count == b else obs[live])
        still = []
        for j in live:
            obs[j], reward, terminated, truncated, info = envs[j].step(int(actions[j]))
            total[j] += float(reward)
            length[j] += 1
            if not (terminated or truncated):
                still.append(j)
                continue
            results[j].append(
                {
                    "outcome": episode_outcome(info, truncated),
                    "success": bool(info.get("is_success")),
                    "collision": bool(info.get("collision")),
                    "return": float(total[j]),
                    "length": int(length[j]),
                }
            )
            if reset(j):
                still.append(j)
        live = still
    return results


def vector_rollouts(
    venv: Any,
    policies: Policy | Sequence[Policy],
    seeds: int | Sequence[int | None],
    episodes: Sequence[Sequence[dict[str, Any] | None]] | None = None,
) -> list[list[dict[str, Any]]]:
    """Episodes of the copies of a QuadNavVectorEnv, flown together: per copy i its episodes
    `episodes[i]` (their reset options, default one episode with none) as rollout on a QuadNavEnv
    of the same arguments flies them one after another, the first with seed `seeds[i]` (an int
    seed: seed + i) and the others without one, every field alike: when `venv` was built with
    autoreset DISABLED and odometer=True and each policy (`policies[i]`, or one for all) is a
    function of its arguments alone, called copy by copy with the copy's observation and info.
    After a physical failure (`unstable`) the vector env's physics_steps and flight_time may
    differ from QuadNavEnv's (sim.batch_flight). A start/goal option is given to every copy's
    episode or to none."""
    b = venv.num_envs
    todo = [list(e) for e in episodes] if episodes is not None else [[None] for _ in range(b)]
    policy = list(policies) if isinstance(policies, Sequence) else [policies] * b
    if len(todo) != b or len(policy) != b or any(not e for e in todo):
        raise ValueError(f"give one policy and at least one episode per copy ({b})")
    keys = [k for k in ("start", "goal") if any(o and k in o for e in todo for o in e)]
    if any(not o or k not in o for k in keys for e in todo for o in e):
        raise ValueError(f"options: give {keys[0]!r} for every copy's episode or for none")
    results: list[list[dict[str, Any]]] = [[] for _ in range(b)]
    runs = [_Run((), ())] * b
    obs = np.zeros((b, *venv.single_observation_space.shape), dtype=np.float32)
    infos: list[dict[str, Any]] = [{} for _ in range(b)]

    def begin(mask: np.ndarray, seed: Any) -> None:
        idx = np.flatnonzero(mask).tolist()
        options: dict[str, Any] = {} if seed is not None else {"reset_mask": mask}
        for key in keys:
            xy = np.zeros((b, venv.grid.dims), dtype=np.int64)
            for i in idx:
                xy[i] = todo[i][len(results[i])][key]  # type: ignore[index]
            options[key] = xy
        first, info = venv.reset(seed=seed, options=options or None)
        cells, goals = venv.cells.tolist(), venv.goals.tolist()
        for i in idx:
            obs[i], infos[i] = first[i], _copy_info(info, i)
            runs[i] = _Run(tuple(cells[i]), tuple(goals[i]))

    active = np.ones(b, dtype=bool)
    begin(active, seeds)
    while active.any():
        actions = np.zeros(b, dtype=np.int64)
        for i in np.flatnonzero(active).tolist():
            actions[i] = policy[i](obs[i], infos[i])
        after, reward, terminated, truncated, info = venv.step(actions, active=active)
        again = np.zeros(b, dtype=bool)
        for i in np.flatnonzero(active).tolist():
            obs[i], infos[i] = after[i], _copy_info(info, i)
            runs[i].add(float(reward[i]), infos[i])
            if terminated[i] or truncated[i]:
                distance = float(venv.distance_flown[i])
                results[i].append(runs[i].result(venv.grid, infos[i], bool(truncated[i]), distance))
                active[i] = again[i] = len(results[i]) < len(todo[i])
        if again.any():
            begin(again, None)
    return results


class _Run:
    """One episode summed up step by step: rollout's, and each vector copy's."""

    def __init__(self, start: Cell, goal: Cell) -> None:
        self.start, self.goal = start, goal
        self.cells: list[list[int]] = [list(start)]
        self.total, self.length = 0.0, 0
        self.physics_steps, self.flight_time = 0, 0.0
        self.min_clearance = math.inf

    def add(self, reward: float, step: dict[str, Any]) -> None:
        """One step's reward and info."""
        self.total += reward
        self.length += 1
        self.cells.append([int(v) for v in step["cell"]])
        self.physics_steps += int(step.get("physics_steps", 0))
        self.flight_time += float(step.get("action_time", 0.0))
        if "min_clearance" in step:
            self.min_clearance = min(self.min_clearance, float(step["min_clearance"]))

    def result(
        self, grid: Any, step: dict[str, Any], truncated: bool, distance: float, ended: bool = True
    ) -> dict[str, Any]:
        """The episode's rollout dict, from its last step's info (`ended` False: cut short)."""
        success = bool(step.get("is_success"))
        optimum = optimal_length(grid, self.start, self.goal)
        out: dict[str, Any] = {
            "start": list(self.start),
            "goal": list(self.goal),
            "outcome": episode_outcome(step, truncated, ended),
            "success": success,
            "collision": bool(step.get("collision")),
            "unstable": bool(step.get("unstable", False)),
            "timeout": bool(truncated and not step.get("unstable", False)),
            "return": self.total,
            "length": self.length,
            "optimal_length": optimum,
            "path_ratio": self.length / optimum if success else math.nan,
            "cells": self.cells,
        }
        if self.physics_steps:
            out.update(
                physics_steps=self.physics_steps,
                flight_time=self.flight_time,
                flown_distance=distance,
                min_clearance=self.min_clearance,
            )
        return out


def _copy_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Copy i's entries of a vector env's info (those its masks give it)."""
    return {
        k: v[i]
        for k, v in info.items()
        if not k.startswith("_") and (f"_{k}" not in info or info[f"_{k}"][i])
    }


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
