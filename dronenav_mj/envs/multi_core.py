"""What the multi-drone grid and physics worlds share: scenarios, spaces, observations, rewards.

Every array is laid out (B, K): B copies of the map, K drones each; cells are flat indices
y·N + x as in `GridLookup`. A drone is *present* from its start until it reaches its goal
(it leaves the map: MAPF's disappear at target) or collides.

Observations (float32 in [-1, 1]) are the single drone's (`mdp.py`) with the other present
drones added:

- `paper`: `[x, y, d, o]` with `o` = 1 when a neighbour cell holds a pillar *or a drone*;
- `relative`: the single drone's 8 values, then for the `nearest` closest other drones
  (Manhattan distance, ties by index) `(dx, dy)/(N−1)` and 1, zeros for missing ones;
- `patch`: the single drone's `patch`, then a second k×k channel with the other drones.

On a mover map (`mover:` lines) the single drone's observation already holds the movers
(occupied cells at step t, the `patch` mover channel, the phase (t mod L)/L last), and a
mover counts as a pillar that moves: a drone that meets one (its next cell, or a swap with
it, `GridMap.mover_hit`) collides, `info["collision_with"]` naming it (`mover0`, ...), and
drops out of the step before the drones are compared.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from dronenav_mj import mdp
from dronenav_mj.envs.grid_vector import (
    CODE_OUTCOMES,
    COLLISION,
    GOAL,
    KEEPS_DISTANCE,
    MOVE,
    OFF_GRID,
    RESET,
    GridLookup,
)
from dronenav_mj.mapf import HOVER
from dronenav_mj.maps import GridMap, mover_name
from dronenav_mj.scenarios import RANDOM, Scenario, load_scenario, random_scenario

AGENT_PREFIX = "drone_"
DEFAULT_NEAREST = 3
PILLAR = "pillar"

__all__ = [
    "COLLISION",
    "GOAL",
    "MOVE",
    "OFF_GRID",
    "RESET",
    "MultiDroneEnv",
    "MultiTask",
    "agent_names",
]


def agent_names(k: int) -> list[str]:
    """drone_0, drone_1, ... (PettingZoo's name_i convention)."""
    return [f"{AGENT_PREFIX}{i}" for i in range(k)]


class MultiTask:
    """The multi-drone task: scenario, spaces, reward table and the observation of every drone."""

    def __init__(
        self,
        map: GridMap | str | Path,
        agents: int | None = None,
        scen: str | Path | None = None,
        obs_mode: str = "paper",
        reward: mdp.RewardConfig | dict | None = None,
        max_episode_steps: int | None = None,
        allow_wait: bool = False,
        patch_size: int = mdp.DEFAULT_PATCH,
        nearest: int = DEFAULT_NEAREST,
        seed: int = 0,
    ) -> None:
        self.random = scen is not None and str(scen) == RANDOM
        self.scenario: Scenario = load_scenario(map, scen, agents, seed, allow_wait)
        self.grid = self.scenario.grid
        self.k = self.scenario.agents
        self.task = mdp.NavTask(
            self.grid, obs_mode, reward, max_episode_steps, patch_size=patch_size
        )
        if isinstance(nearest, bool) or not isinstance(nearest, int) or nearest < 0:
            raise ValueError(f"nearest must be a non-negative integer, got {nearest!r}")
        if not isinstance(allow_wait, bool):
            raise ValueError(f"allow_wait must be true or false, got {allow_wait!r}")
        self.allow_wait = allow_wait
        self.obs_mode = obs_mode
        self.patch_size = patch_size
        self.nearest = nearest
        self.max_episode_steps = self.task.max_episode_steps
        self.reward = self.task.reward
        self.names = agent_names(self.k)
        self.lookup = GridLookup(self.grid, obs_mode, patch_size)
        self.reward_by_code = np.array(
            [*(mdp.outcome_reward(self.reward, o) for o in CODE_OUTCOMES), 0.0]
        )
        self.has_movers = bool(self.grid.movers)
        base = mdp.obs_size(obs_mode, patch_size, self.has_movers)
        size = base + {"paper": 0, "relative": 3 * nearest, "patch": patch_size**2}[obs_mode]
        self.observation_space = spaces.Box(-1.0, 1.0, (size,), dtype=np.float32)
        self.action_space = spaces.Discrete(5 if allow_wait else 4)
        self.obs_scale = np.ones(size)
        self.obs_scale[:base] = self.task.obs_scale
        if obs_mode == "relative":
            self.obs_scale[base::3] = self.grid.size - 1
            self.obs_scale[base + 1 :: 3] = self.grid.size - 1
        self.mover_names = [mover_name(i) for i in range(len(self.grid.movers))]
        self._hover_hit = self._hover_hits()

    def _hover_hits(self) -> np.ndarray:
        """The mover that enters each cell during the step at phase p, or -1: [p, cell]."""
        n = self.grid.size
        out = np.full((self.grid.period, n * n), -1, dtype=np.intp)
        for p in range(self.grid.period if self.has_movers else 0):
            for m, (x, y) in enumerate(self.grid.movers_at(p + 1)):
                if out[p, y * n + x] < 0:
                    out[p, y * n + x] = m
        return out

    def phase(self, steps: np.ndarray) -> np.ndarray | None:
        """The movers' phase t mod L of copies at step `steps` (None on a map without movers)."""
        return np.asarray(steps) % self.grid.period if self.has_movers else None

    def flat(self, cells: tuple) -> np.ndarray:
        """Flat indices of (x, y) cells."""
        return np.array([y * self.grid.size + x for x, y in cells], dtype=np.intp)

    def draw(self, rng: np.random.Generator) -> Scenario:
        """The scenario of a new episode: the fixed one, or a fresh random one."""
        if not self.random:
            return self.scenario
        return random_scenario(self.grid, self.k, int(rng.integers(1 << 31)), self.allow_wait)

    def distance(self, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Manhattan distance of each drone to its goal."""
        lk = self.lookup
        return np.abs(lk.x[cells] - lk.x[goals]) + np.abs(lk.y[cells] - lk.y[goals])

    def rewards(
        self, code: np.ndarray, d_before: np.ndarray, cells_after: np.ndarray, goals: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reward, outcome term and distance after, per drone, by the single drone's table."""
        d_after = np.where(KEEPS_DISTANCE[code], d_before, self.distance(cells_after, goals))
        base = self.reward_by_code[code]
        return base + self.reward.distance_shaping * (d_before - d_after), base, d_after

    def observe(
        self,
        cells: np.ndarray,
        present: np.ndarray,
        goals: np.ndarray,
        steps: np.ndarray | None = None,
    ) -> np.ndarray:
        """Observations (B, K, D) of drones at `cells` at step `steps` (B,) of their copies;
        the others seen are the `present` ones."""
        b, k = cells.shape
        lk = self.lookup
        n = self.grid.size
        phase = None
        if self.has_movers:
            at = np.zeros(b, dtype=np.intp) if steps is None else self.phase(steps)
            phase = np.repeat(at, k)
        base = lk.observe(
            cells.reshape(-1), lk.x[goals].reshape(-1), lk.y[goals].reshape(-1), phase=phase
        )
        base = base.reshape(b, k, -1)
        occ = np.zeros((b, n * n), dtype=bool)
        rows = np.repeat(np.arange(b), k).reshape(b, k)
        occ[rows[present], cells[present]] = True
        if self.obs_mode == "paper":
            near = np.zeros((b, k), dtype=bool)
            for a in range(4):
                move = cells * 4 + a
                inside = lk.move_code[move] != OFF_GRID
                near |= inside & occ[rows, lk.next_cell[move]]
            base[:, :, 3] = np.maximum(base[:, :, 3], near)
            return base
        if self.obs_mode == "relative":
            return np.concatenate([base, self._nearest(cells, present)], axis=2)
        return np.concatenate([base, self._drone_patch(cells, occ, rows)], axis=2)

    def _nearest(self, cells: np.ndarray, present: np.ndarray) -> np.ndarray:
        lk = self.lookup
        b, k = cells.shape
        m = self.nearest
        out = np.zeros((b, k, 3 * m), dtype=np.float32)
        if m == 0 or k == 1:
            return out
        dx = lk.x[cells][:, None, :] - lk.x[cells][:, :, None]
        dy = lk.y[cells][:, None, :] - lk.y[cells][:, :, None]
        seen = present[:, None, :] & ~np.eye(k, dtype=bool)[None]
        dist = np.where(seen, np.abs(dx) + np.abs(dy), 1 << 20)
        order = np.argsort(dist, axis=2, kind="stable")[:, :, :m]
        n1 = self.grid.size - 1
        for slot in range(min(m, k - 1)):
            j = order[:, :, slot : slot + 1]
            ok = np.take_along_axis(seen, j, 2)[:, :, 0]
            out[:, :, 3 * slot] = np.where(ok, np.take_along_axis(dx, j, 2)[:, :, 0] / n1, 0)
            out[:, :, 3 * slot + 1] = np.where(ok, np.take_along_axis(dy, j, 2)[:, :, 0] / n1, 0)
            out[:, :, 3 * slot + 2] = ok
        return out

    def _drone_patch(self, cells: np.ndarray, occ: np.ndarray, rows: np.ndarray) -> np.ndarray:
        lk = self.lookup
        n = self.grid.size
        h = self.patch_size // 2
        pad = np.pad(occ.reshape(-1, n, n), ((0, 0), (h, h), (h, h)))
        px, py = lk.x[cells] + h, lk.y[cells] + h
        out = [
            pad[rows, py + oy, px + ox] for oy in range(h, -h - 1, -1) for ox in range(-h, h + 1)
        ]
        patch = np.stack(out, axis=2).astype(np.float32)
        patch[:, :, (self.patch_size**2) // 2] = 0.0  # the drone itself
        return patch

    def step_codes(
        self,
        cells: np.ndarray,
        present: np.ndarray,
        actions: np.ndarray,
        goals: np.ndarray,
        steps: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The grid rules: outcome code, cell after, the drone-drone hit matrix (B, K, K) and
        the mover each drone met (-1: none), for the step taken at step `steps` (B,)."""
        lk = self.lookup
        hover = actions == HOVER
        move = cells * 4 + np.where(hover, 0, actions)
        nxt = np.where(hover, cells, lk.next_cell[move])
        mover = np.full(cells.shape, -1, dtype=np.intp)
        if self.has_movers:
            at = self.phase(np.zeros(cells.shape[0], dtype=np.intp) if steps is None else steps)
            p = np.broadcast_to(np.asarray(at)[:, None], cells.shape)
            row = move + p * (4 * lk.n * lk.n)
            code = np.where(hover, MOVE, lk.phase_code[row])
            mover = np.where(hover, self._hover_hit[p, cells], lk.phase_hit[row])
            code = np.where(mover >= 0, COLLISION, code)
        else:
            code = np.where(hover, MOVE, lk.move_code[move])
        code = np.where((code == MOVE) & (nxt == goals), GOAL, code)
        code = np.where(present, code, RESET)
        mover = np.where(present, mover, -1)
        return (*self.drone_conflicts(cells, nxt, code), mover)

    def drone_conflicts(
        self, cells: np.ndarray, nxt: np.ndarray, code: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vertex and swap conflicts among the drones still flying: a collision for each of them.

        Two swapping drones meet on the edge between their cells and never reach the other's
        cell, so a drone in a swap conflict takes part in no vertex conflict (as in physics).
        """
        k = cells.shape[1]
        flying = (code != RESET) & (code != COLLISION)
        pair = flying[:, :, None] & flying[:, None, :] & ~np.eye(k, dtype=bool)[None]
        swap = (
            pair & (nxt[:, :, None] == cells[:, None, :]) & (cells[:, :, None] == nxt[:, None, :])
        )
        arrives = ~swap.any(axis=2)
        vertex = (
            pair & (nxt[:, :, None] == nxt[:, None, :]) & arrives[:, :, None] & arrives[:, None, :]
        )
        hit = vertex | swap
        code = np.where(hit.any(axis=2), COLLISION, code)
        return code, nxt, hit

    def collision_with(self, code: np.ndarray, hit: np.ndarray, mover: int = -1) -> list[str]:
        """What one drone (its code, its row of the hit matrix, the mover it met) collided with:
        drones, a mover or a pillar."""
        if code != COLLISION:
            return []
        if mover >= 0:
            return [self.mover_names[mover]]
        drones = [self.names[j] for j in np.flatnonzero(hit)]
        return drones or [PILLAR]


class MultiDroneEnv(ParallelEnv):
    """The PettingZoo surface both multi-drone worlds share: agents, spaces, the per-agent dicts."""

    task: MultiTask

    def _setup_agents(self, task: MultiTask) -> None:
        self.task = task
        self.possible_agents = list(task.names)
        self.agents: list[str] = []
        self.observation_spaces = {a: task.observation_space for a in self.possible_agents}
        self.action_spaces = {a: task.action_space for a in self.possible_agents}

    def observation_space(self, agent: str) -> Any:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> Any:
        return self.action_spaces[agent]

    def _joint_action(self, actions: dict[str, Any]) -> np.ndarray:
        """The live agents' actions as a (K,) array (0 for drones that are gone)."""
        if not self.agents:
            raise RuntimeError("every drone is done: call reset()")
        joint = np.zeros(self.task.k, dtype=np.intp)
        for name in self.agents:
            if name not in actions:
                raise ValueError(f"no action for {name}")
            i = self.possible_agents.index(name)
            joint[i] = mdp.check_action(actions[name], self.task.action_space.n)
        return joint

    def _cell(self, flat: int) -> tuple[int, int]:
        lk = self.task.lookup
        return int(lk.x[flat]), int(lk.y[flat])

    def _reset_dicts(
        self, obs: np.ndarray, cells: np.ndarray, goals: np.ndarray, **extra: Any
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        self.agents = list(self.possible_agents)
        infos = {
            a: {"cell": self._cell(cells[i]), "goal": self._cell(goals[i]), **extra}
            for i, a in enumerate(self.agents)
        }
        return {a: obs[i] for i, a in enumerate(self.agents)}, infos

    def _step_dicts(
        self,
        obs: np.ndarray,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        code: np.ndarray,
        cells: np.ndarray,
        base: np.ndarray,
        collision_with: list[list[str]],
        extra: list[dict[str, Any]] | None = None,
    ) -> tuple[dict, dict, dict, dict, dict]:
        """The per-agent dicts of a step for the live agents; finished agents leave `agents`."""
        out: tuple[dict, dict, dict, dict, dict] = ({}, {}, {}, {}, {})
        for name in self.agents:
            i = self.possible_agents.index(name)
            c = int(code[i])
            out[0][name] = obs[i]
            out[1][name] = float(reward[i])
            out[2][name] = bool(terminated[i])
            out[3][name] = bool(truncated[i])
            out[4][name] = {
                "is_success": c == GOAL,
                "collision": c == COLLISION,
                "off_grid": c == OFF_GRID,
                "collision_with": collision_with[i],
                "cell": self._cell(cells[i]),
                "reward_outcome": float(base[i]),
                **(extra[i] if extra else {}),
            }
        self.agents = [a for a in self.agents if not (out[2][a] or out[3][a])]
        return out
