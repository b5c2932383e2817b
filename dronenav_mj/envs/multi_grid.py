"""The multi-drone grid world: B copies × K drones as numpy arrays, and its PettingZoo form.

Rules (MAPF's terms, `dronenav_mj.mapf`): all drones move at once; a vertex conflict (two
drones in one cell after the step) or a swap conflict (two drones exchange cells) is a
collision for each drone in it (the collision reward, terminated, `info["collision_with"]`
names the other drones); pillars, off-grid moves and step costs are the single drone's; a drone
reaching its goal gets the goal reward and leaves the map; an episode ends when no drone is
left or at the time limit. Movers (`mover:` lines) count as pillars that move (a drone that
meets one collides; `info["collision_with"]` names it). A drone that flies into a pillar or a
mover is out of the step before the others are compared, so it conflicts with no drone; two swapping drones meet on their edge, so
neither takes part in a vertex conflict in the cell it was heading for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.envs.multi_core import (
    COLLISION,
    GOAL,
    OFF_GRID,
    MultiDroneEnv,
    MultiTask,
)
from dronenav_mj.maps import GridMap


class MultiGridVectorEnv:
    """B copies of the multi-drone grid world; a copy whose episode ended resets on its next step.

    `step(actions)` takes (B, K) ints and returns observations (B, K, D), rewards, terminated
    and truncated (B, K) and an info dict of (B, K) arrays; `info["stepped"]` marks the drones
    whose transition counts (present before the step, in a copy that was not being reset);
    `info["mover"]` the mover each drone met (-1: none).
    """

    def __init__(self, num_envs: int = 1, autoreset: bool = True, **task_kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.task = MultiTask(**task_kwargs)
        self.num_envs = num_envs
        self.autoreset = autoreset
        b, k = num_envs, self.task.k
        self.cells = np.zeros((b, k), dtype=np.intp)
        self.goals = np.zeros((b, k), dtype=np.intp)
        self.present = np.zeros((b, k), dtype=bool)
        self.dist = np.zeros((b, k), dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.done = np.ones(b, dtype=bool)
        self.np_random = np.random.default_rng()

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> np.ndarray:
        """Reset every copy (or those in `mask`); observations (B, K, D)."""
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        idx = range(self.num_envs) if mask is None else np.flatnonzero(mask)
        for i in idx:
            sc = self.task.draw(self.np_random)
            self.cells[i] = self.task.flat(sc.starts)
            self.goals[i] = self.task.flat(sc.goals)
        rows = np.asarray(list(idx), dtype=np.intp)
        self.present[rows] = True
        self.steps[rows] = 0
        self.done[rows] = False
        self.dist[rows] = self.task.distance(self.cells[rows], self.goals[rows])
        return self.observe()

    def observe(self) -> np.ndarray:
        """The current observation of every drone (B, K, D)."""
        return self.task.observe(self.cells, self.present, self.goals, self.steps)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """One joint action per copy (B, K); see the class docstring."""
        a = np.asarray(actions)
        n_act = self.task.action_space.n
        if (
            a.shape != self.cells.shape
            or a.dtype.kind not in "iu"
            or a.min() < 0
            or a.max() >= n_act
        ):
            raise ValueError(
                f"actions must be integers in 0..{n_act - 1} of shape {self.cells.shape}"
            )
        resetting = self.done.copy() if self.autoreset else np.zeros(self.num_envs, bool)
        stepped = self.present & ~resetting[:, None]
        code, nxt, hit, mover = self.task.step_codes(self.cells, stepped, a, self.goals, self.steps)
        reward, base, d_after = self.task.rewards(code, self.dist, nxt, self.goals)
        terminated = (code == GOAL) | (code == COLLISION)
        self.cells = np.where(stepped, nxt, self.cells)
        self.dist = np.where(stepped, d_after, self.dist)
        self.present &= ~terminated
        self.steps += (~resetting).astype(np.int64)
        truncated = stepped & ~terminated & (self.steps >= self.task.max_episode_steps)[:, None]
        obs = self.observe()
        info = {
            "stepped": stepped,
            "is_success": code == GOAL,
            "collision": code == COLLISION,
            "off_grid": code == OFF_GRID,
            "drone_collision": hit.any(axis=2),
            "hit": hit,
            "mover": mover,
            "code": code,
            "reward_outcome": base,
        }
        self.present &= ~truncated
        self.done |= ~self.present.any(axis=1) & ~resetting
        if resetting.any():
            obs[resetting] = self.reset(mask=resetting)[resetting]
        return obs, np.where(stepped, reward, 0.0), terminated, truncated, info


class MultiGridEnv(MultiDroneEnv):
    """K drones on one grid map as a PettingZoo ParallelEnv (agents drone_0, drone_1, ...)."""

    metadata = {
        "name": "dronenav_multi_grid_v0",
        "render_modes": ["ansi"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        map: GridMap | str | Path = "open10",
        agents: int | None = None,
        scen: str | Path | None = None,
        render_mode: str | None = None,
        **task_kwargs: Any,
    ) -> None:
        """`task_kwargs`: obs_mode, reward, max_episode_steps, allow_wait, patch_size, nearest."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r} (choose from ansi)")
        self.core = MultiGridVectorEnv(
            1, autoreset=False, map=map, agents=agents, scen=scen, **task_kwargs
        )
        self._setup_agents(self.core.task)
        self.render_mode = render_mode

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        obs = self.core.reset(seed=seed)[0]
        return self._reset_dicts(obs, self.core.cells[0], self.core.goals[0])

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        joint = self._joint_action(actions)
        obs, reward, term, trunc, info = self.core.step(joint[None])
        code, hit, mover = info["code"][0], info["hit"][0], info["mover"][0]
        hits = [
            self.task.collision_with(int(code[i]), hit[i], int(mover[i]))
            for i in range(self.task.k)
        ]
        return self._step_dicts(
            obs[0],
            reward[0],
            term[0],
            trunc[0],
            code,
            self.core.cells[0],
            info["reward_outcome"][0],
            hits,
        )

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        grid = self.task.grid
        rows = [
            ["#" if (x, y) in grid.obstacles else "." for x in range(grid.size)]
            for y in range(grid.size)
        ]
        for x, y in grid.movers_at(int(self.core.steps[0])) if grid.movers else ():
            rows[y][x] = "m"
        lk = self.task.lookup
        for i in range(self.task.k):
            if self.core.present[0, i]:
                c = self.core.cells[0, i]
                rows[lk.y[c]][lk.x[c]] = str(i % 10)
        return "\n".join("".join(r) for r in reversed(rows)) + "\n"
