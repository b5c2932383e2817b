"""What every world shares: NavEnv for one copy, NavVectorEnv for B copies stepped together.

The base owns the task (`mdp.NavTask`: map, rewards, observations, time limit, start/goal
sampling), the spaces, the episode counters and the reset options; a world writes its step
(how an action moves the drone), its observation of that and its rendering.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dronenav_mj import mdp
from dronenav_mj.envs.vector_info import parse_autoreset_mode
from dronenav_mj.maps import Cell


class NavEnv(gym.Env):
    """One copy of a world: the task and spaces, the drone's cell and goal, the trail so far."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def _check_render_mode(self, render_mode: str | None) -> None:
        modes = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(
                f"unknown render_mode {render_mode!r} (choose from {', '.join(modes)})"
            )

    def _init_task(self, render_mode: str | None, *task: Any) -> None:
        """Task, spaces and a first episode's state at the map's start and goal."""
        self.task = mdp.NavTask(*task)
        self.grid = self.task.grid
        self.obs_mode = self.task.obs_mode
        self.max_episode_steps = self.task.max_episode_steps
        self.render_mode = render_mode
        self.action_space = self.task.action_space
        self.observation_space = self.task.observation_space
        self._cell: Cell = self.grid.start
        self._goal: Cell = self.grid.goal
        self._table = self.task.table(self._goal)
        self._steps = 0
        self._trail: list[Cell] = [self._cell]

    @property
    def obs_scale(self) -> np.ndarray:
        """Factors turning observations into the integer cell features (tabular keys)."""
        return self.task.obs_scale

    @property
    def cell(self) -> Cell:
        """The drone's current cell (kept at the last cell before a collision)."""
        return self._cell

    @property
    def goal(self) -> Cell:
        """The current episode's goal cell."""
        return self._goal

    def _new_episode(self, seed: int | None, options: dict[str, Any] | None) -> dict[str, Any]:
        """Seed, draw the start/goal pair and clear the counters; the reset info of the pair."""
        super().reset(seed=seed)
        self._cell, self._goal = self.task.sample_pair(self.np_random, options)
        self._table = self.task.table(self._goal)
        self._steps = 0
        self._trail = [self._cell]
        return {
            "cell": self._cell,
            "goal": self._goal,
            "distance": mdp.manhattan(self._cell, self._goal),
        }

    def _count_step(self, terminated: bool) -> bool:
        """Count a step; whether it reaches the time limit (a truncation unless terminated)."""
        self._steps += 1
        return not terminated and self._steps >= self.max_episode_steps


class NavVectorEnv(VectorEnv):
    """B copies of a world: task and batched spaces, autoreset mode, reset options, step checks."""

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    single_env_name = "the single env"
    """The env to use for frames (vector envs do not render)."""

    @staticmethod
    def _check_count(name: str, value: object, upper: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if upper is not None and value > upper:
            raise ValueError(f"{name} must be at most {upper}, got {value!r}")
        return int(value)

    def _init_mode(self, render_mode: str | None, autoreset_mode: AutoresetMode | str) -> None:
        if render_mode is not None:
            raise ValueError(
                f"{type(self).__name__} does not render; use {self.single_env_name} for frames"
            )
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)

    def _init_task(self, num_envs: int, *task: Any) -> None:
        """Task and batched spaces of `num_envs` copies."""
        self.task = mdp.NavTask(*task)
        self.grid = self.task.grid
        self.num_envs = b = int(num_envs)
        self.obs_mode = self.task.obs_mode
        self.max_episode_steps = self.task.max_episode_steps
        self.render_mode = None
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.single_action_space = self.task.action_space
        self.action_space = batch_space(self.single_action_space, b)
        self.single_observation_space = self.task.observation_space
        self.observation_space = batch_space(self.single_observation_space, b)
        self._needs_reset = np.zeros(b, dtype=bool)
        self._was_reset = False

    @property
    def obs_scale(self) -> np.ndarray:
        """Factors turning observations into the integer cell features (tabular keys)."""
        return self.task.obs_scale

    def _reset_selection(self, options: dict[str, Any] | None) -> tuple[np.ndarray, dict]:
        """The copies to reset (`options["reset_mask"]`, default all) and the other options."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        unknown = set(options) - {"start", "goal"}
        if unknown:
            raise ValueError(
                f"unknown reset option {sorted(unknown)[0]!r} (known: start, goal, reset_mask)"
            )
        b = self.num_envs
        if mask is None:
            return np.arange(b), options
        mask = np.asarray(mask)
        if mask.shape != (b,) or mask.dtype != np.bool_:
            raise ValueError(f"reset_mask must be a bool array of shape ({b},)")
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            raise ValueError("reset_mask must select at least one copy")
        return idx, options

    def _copy_seeds(self, seed: Any) -> list[int | None] | None:
        """Per-copy seeds (seed + i for an int seed, or a list of B), None when none was given."""
        b = self.num_envs
        if seed is None:
            return None
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(b)]
        if isinstance(seed, (list, tuple)) and len(seed) == b:
            for s in seed:
                if s is not None and (isinstance(s, bool) or not isinstance(s, (int, np.integer))):
                    raise ValueError(f"seeds must be integers or None, got {s!r}")
            return [None if s is None else int(s) for s in seed]
        raise ValueError(f"seed must be an integer, a list of {b} seeds or None, got {seed!r}")

    def _option_xy(self, options: dict, key: str) -> np.ndarray | None:
        """A start/goal option as a (B, 2) integer array ((B, 3) on a 3D map; None if absent)."""
        if key not in options:
            return None
        value = np.asarray(options[key])
        b, d = self.num_envs, self.grid.dims
        if value.dtype.kind not in "iu" or value.shape not in ((d,), (b, d)):
            cell = "(x, y)" if d == 2 else "(x, y, z)"
            raise ValueError(
                f"reset option {key!r} must be an integer {cell} or an array of shape ({b}, {d}), "
                f"got {options[key]!r}"
            )
        return np.broadcast_to(value, (b, d))

    def _check_steppable(self, idle: np.ndarray | None = None) -> None:
        """RuntimeError before the first reset, or when DISABLED autoreset left a copy done
        (copies of the `idle` mask, which do not step, may be done)."""
        if not self._was_reset:
            raise RuntimeError("call reset() before step()")
        done = self._needs_reset if idle is None else self._needs_reset & ~idle
        if self.autoreset_mode == AutoresetMode.DISABLED and done.any():
            i = int(np.argmax(done))
            raise RuntimeError(
                f"copy {i} finished its episode: reset it with options={{'reset_mask': ...}} "
                "before stepping it (autoreset_mode=DISABLED)"
            )

    def _final_obs(self, obs: np.ndarray, done: np.ndarray) -> dict[str, Any]:
        """SAME_STEP's final_obs of the finished copies (an object array) and its mask."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        final_obs[np.flatnonzero(done)] = list(obs[done])
        return {"final_obs": final_obs, "_final_obs": done.copy()}

    def _repr_extra(self) -> str:
        return ""

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.grid.name or f'{self.grid.size}x{self.grid.size}'}, "
            f"num_envs={self.num_envs}, obs_mode={self.obs_mode!r}, "
            f"start_goal={self.task.start_goal!r}, autoreset_mode={self.autoreset_mode.value}"
            f"{self._repr_extra()})"
        )
