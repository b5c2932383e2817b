"""GridNavEnv: the paper's discrete N×N world, pure Python/numpy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj import mdp
from dronenav_mj.envs.base import NavEnv
from dronenav_mj.maps import Cell, GridMap, obstacle_name


class GridNavEnv(NavEnv):
    """Discrete grid navigation: Discrete(4) actions (6 on a 3D map), mdp.py's rewards and observations."""

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(
        self,
        map: GridMap | str | Path = "paper10",
        obs_mode: str = "paper",
        reward: mdp.RewardConfig | dict | None = None,
        max_episode_steps: int | None = None,
        start_goal: str = "fixed",
        render_mode: str | None = None,
        patch_size: int = mdp.DEFAULT_PATCH,
        start: Cell | None = None,
        goal: Cell | None = None,
        cell_pixels: int = 32,
        exclude_pairs: list[tuple[Cell, Cell]] | None = None,
        slip: float = 0.0,
        allow_wait: bool = False,
    ) -> None:
        self._check_render_mode(render_mode)
        if isinstance(cell_pixels, bool) or not isinstance(cell_pixels, int) or cell_pixels < 1:
            raise ValueError(f"cell_pixels must be a positive integer, got {cell_pixels!r}")
        self._init_task(
            render_mode,
            map,
            obs_mode,
            reward,
            max_episode_steps,
            start_goal,
            patch_size,
            start,
            goal,
            exclude_pairs,
            slip,
            allow_wait,
        )
        self.cell_pixels = cell_pixels
        self._static = not self.grid.movers and not self.task.allow_wait
        self._n_actions, self._slip, self._movers = (
            self.task.n_actions,
            self.task.slip,
            self.task.has_movers,
        )
        self._last: dict[str, Any] = {}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        info = self._new_episode(seed, options)
        self._last = {}
        return self.task.observe(self._cell, self._goal, 0), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = mdp.check_action(action, self._n_actions)
        before, t = self._cell, self._steps
        executed, slipped = a, False
        if self._slip:
            executed, slipped = self.task.executed_action(a, self.np_random)
        if self._static:  # mdp.transition's own fast path, one call less
            outcome, after = mdp.grid_transition(self.grid, before, executed, self._goal)
            hit = obstacle_name(self.grid, after) if outcome == mdp.COLLISION else None
        else:
            outcome, after, hit = mdp.transition(self.grid, before, executed, self._goal, t)
        reward, terminated, info = mdp.step_reward_and_info(
            self.task.reward, outcome, before, after, self._goal, slipped
        )
        if hit is not None:
            info["collision_with"] = hit
        if outcome != mdp.COLLISION:
            self._cell = after
        truncated = self._count_step(terminated)
        info["TimeLimit.truncated"] = truncated
        self._trail.append(after)
        self._last = {"action": a, "reward": reward, "outcome": outcome}
        if self._movers:
            obs = self.task.observe(after, self._goal, self._steps)
        else:
            obs = self._table[after[::-1]].copy()
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | str | None:
        if self.render_mode == "ansi":
            return self._render_ansi()
        if self.render_mode == "rgb_array":
            from dronenav_mj.render import grid_frame

            return grid_frame(
                self.grid,
                self._cell,
                self._goal,
                self._trail,
                self.cell_pixels,
                movers=[(float(x), float(y)) for x, y in self.grid.movers_at(self._steps)],
            )
        return None

    def _render_ansi(self) -> str:
        """The map (on a 3D map the drone's layer) with the drone, the trail and the last step."""
        rows = []
        movers = set(self.grid.movers_at(self._steps))
        layer = self._cell[2:]
        for y in range(self.grid.size - 1, -1, -1):
            row = []
            for x in range(self.grid.size):
                c = (x, y, *layer)
                if c == self._cell:
                    row.append("D")
                elif c in movers:
                    row.append("M")
                elif c == self._goal:
                    row.append("G")
                elif c in self.grid.obstacles:
                    row.append("#")
                elif c in self._trail:
                    row.append("*")
                else:
                    row.append(".")
            rows.append("".join(row))
        status = f"step {self._steps}" + (f"  layer {layer[0]}" if layer else "")
        if self._last:
            status += f"  action {mdp.action_names(self.grid)[self._last['action']]}  reward {self._last['reward']:+.2f}  {self._last['outcome']}"
        return "\n".join(rows) + "\n" + status + "\n"
