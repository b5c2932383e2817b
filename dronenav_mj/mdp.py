"""The navigation MDP shared by the grid and physics worlds: actions, rewards, observations, info."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
from gymnasium import spaces

from dronenav_mj.maps import (
    HOVER,
    NEIGHBOURS,
    NEIGHBOURS_3D,
    Cell,
    GridMap,
    _as_cell,
    mover_name,
    obstacle_name,
    pillar_name,
)

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
ASCEND, DESCEND = 4, 5
"""The vertical moves of a stack of layers (3D maps); there is no hover there."""
ACTION_NAMES = ("up", "down", "left", "right", "hover")
ACTION_NAMES_3D = ("up", "down", "left", "right", "ascend", "descend")
MOVES: tuple[Cell, ...] = NEIGHBOURS
"""Cell offset (dx, dy) of each move action, indexed by action (HOVER = 4 stays put)."""
MOVES_3D: tuple[Cell, ...] = NEIGHBOURS_3D
"""Cell offset (dx, dy, dz) of each of the six actions of a 3D map."""
PERPENDICULAR: tuple[tuple[int, int], ...] = ((LEFT, RIGHT), (LEFT, RIGHT), (UP, DOWN), (UP, DOWN))
"""The two moves a slip can turn each move into."""

GOAL, COLLISION, OFF_GRID, MOVE = "goal", "collision", "off_grid", "move"
OUTCOMES = (GOAL, COLLISION, OFF_GRID, MOVE)
DISPLACING = frozenset((GOAL, MOVE))
"""Outcomes after which the drone is in a new cell (the distance, and shaping, can change)."""

OBS_MODES = ("paper", "relative", "patch")
DEFAULT_PATCH = 5


def n_actions(allow_wait: bool = False, layers: bool = False) -> int:
    """4 moves, plus the hover action (id 4) when `allow_wait`; 6 moves on a 3D map (`layers`)."""
    if layers:
        return 6
    return 5 if allow_wait else 4


def action_space(allow_wait: bool = False, layers: bool = False) -> spaces.Discrete:
    """Discrete(4): 0 up (+y), 1 down (-y), 2 left (-x), 3 right (+x); Discrete(5) adds 4 hover.

    On a 3D map (`layers`) Discrete(6): 4 ascend (+z), 5 descend (-z).
    """
    return spaces.Discrete(n_actions(allow_wait, layers))


def action_names(grid: GridMap) -> tuple[str, ...]:
    """The names of the action ids on a map (ACTION_NAMES, or ACTION_NAMES_3D on a stack)."""
    return ACTION_NAMES_3D if grid.height else ACTION_NAMES


def check_action(action: object, count: int = 4) -> int:
    """The action as an int in 0..count-1, or ValueError naming the bad value."""
    try:
        a = int(action)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"action must be an integer in 0..{count - 1}, got {action!r}") from None
    if a != action or not 0 <= a < count:
        raise ValueError(f"action must be an integer in 0..{count - 1}, got {action!r}")
    return a


def check_slip(slip: object) -> float:
    """The slip probability as a float in [0, 1], or ValueError naming the bad value."""
    if isinstance(slip, bool) or not isinstance(slip, (int, float)) or not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must be a probability in [0, 1], got {slip!r}")
    return float(slip)


def slip_action(action: int, u: float, slip: float) -> tuple[int, bool]:
    """The executed move and whether it slipped, for a uniform draw u in [0, 1).

    FrozenLake's convention with a probability: when u < slip the move becomes one of its two
    perpendicular moves, the first when u < slip/2 (so each with probability slip/2). The hover
    action never slips.
    """
    if action == HOVER or u >= slip:
        return action, False
    return PERPENDICULAR[action][int(u >= 0.5 * slip)], True


# ---------------------------------------------------------------- rewards


@dataclass(frozen=True)
class RewardConfig:
    """Every number of the reward table (docs/design.md §2); shaping adds k·(d_before − d_after)."""

    goal: float = 10.0
    """Reward for reaching the goal (terminates)."""
    collision: float = -10.0
    """Reward for entering an obstacle / any contact (terminates)."""
    off_grid: float = -1.0
    """Reward for a move off the grid (the drone stays put)."""
    step: float = -0.1
    """Reward for any other move."""
    distance_shaping: float = 0.0
    """k of the shaping term k·(d_before − d_after) on moves (0 = off)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"reward {f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"reward {f.name} must be finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def from_dict(cls, values: dict) -> RewardConfig:
        """Build from a dict, rejecting unknown keys by name."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"unknown reward key {unknown[0]!r} (known: {', '.join(sorted(known))})"
            )
        return cls(**values)

    def to_dict(self) -> dict:
        """Plain dict of the weights."""
        return asdict(self)


def outcome_reward(cfg: RewardConfig, outcome: str) -> float:
    """The reward-table row of an outcome (exactly one applies to a step)."""
    if outcome == MOVE:
        return cfg.step
    if outcome == GOAL:
        return cfg.goal
    if outcome == COLLISION:
        return cfg.collision
    return cfg.off_grid


def manhattan(a: Cell, b: Cell) -> int:
    """4-connected (on a stack: 6-connected, 3D) distance between two cells, ignoring obstacles."""
    if len(a) == 3:
        return abs(a[0] - b[0]) + abs(a[1] - b[1]) + abs(a[2] - b[2])
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def grid_transition(grid: GridMap, cell: Cell, action: int, goal: Cell) -> tuple[str, Cell]:
    """The outcome of a move (not hover) on a map without movers, and the cell it leads to.

    On a stack a move below the bottom layer or above the top one is off the grid too.
    """
    if grid.height:
        dx, dy, dz = MOVES_3D[action]
        nxt = (cell[0] + dx, cell[1] + dy, cell[2] + dz)
        if not grid.in_bounds(nxt):
            return OFF_GRID, cell
        if nxt in grid.obstacles:
            return COLLISION, nxt
        return (GOAL if nxt == goal else MOVE), nxt
    dx, dy = MOVES[action]
    nxt = (cell[0] + dx, cell[1] + dy)
    if not (0 <= nxt[0] < grid.size and 0 <= nxt[1] < grid.size):
        return OFF_GRID, cell
    if nxt in grid.obstacles:
        return COLLISION, nxt
    if nxt == goal:
        return GOAL, nxt
    return MOVE, nxt


def transition(
    grid: GridMap, cell: Cell, action: int, goal: Cell, t: int
) -> tuple[str, Cell, str | None]:
    """Outcome, cell led to and name of what was hit, of an action taken at step t.

    The movers move at the same time as the drone (step t to t+1): a collision when the
    drone's new cell is a mover's new cell or when they swap cells (`GridMap.mover_hit`),
    checked before the goal. An off-grid move, or hovering, keeps the cell.
    """
    if not grid.movers and action != HOVER:
        outcome, nxt = grid_transition(grid, cell, action, goal)
        return outcome, nxt, obstacle_name(grid, nxt) if outcome == COLLISION else None
    if action == HOVER:
        nxt, off = cell, False
    else:
        dx, dy = MOVES[action]
        nxt = (cell[0] + dx, cell[1] + dy)
        off = not (0 <= nxt[0] < grid.size and 0 <= nxt[1] < grid.size)
        if off:
            nxt = cell
        elif nxt in grid.obstacles:
            return COLLISION, nxt, pillar_name(nxt)
    hit = grid.mover_hit(cell, nxt, t)
    if hit is not None:
        return COLLISION, nxt, mover_name(hit)
    if off:
        return OFF_GRID, cell, None
    if nxt == goal:
        return GOAL, nxt, None
    return MOVE, nxt, None


def step_reward_and_info(
    cfg: RewardConfig,
    outcome: str,
    cell_before: Cell,
    cell_after: Cell,
    goal: Cell,
    slipped: bool = False,
) -> tuple[float, bool, dict]:
    """Reward, terminated flag and the shared `info` of one step, given its outcome."""
    d_before = manhattan(cell_before, goal)
    d_after = manhattan(cell_after, goal) if outcome in DISPLACING else d_before
    base = outcome_reward(cfg, outcome)
    shaping = cfg.distance_shaping * (d_before - d_after)
    info = {
        "is_success": outcome == GOAL,
        "collision": outcome == COLLISION,
        "off_grid": outcome == OFF_GRID,
        "outcome": outcome,
        "cell": cell_after,
        "distance": d_after,
        "reward_outcome": base,
        "reward_shaping": shaping,
        "slipped": slipped,
    }
    return base + shaping, outcome in (GOAL, COLLISION), info


# ---------------------------------------------------------------- observations


def check_obs_mode(mode: str, patch_size: int = DEFAULT_PATCH) -> None:
    """ValueError unless mode is one of OBS_MODES and the patch size is odd and ≥ 3."""
    if mode not in OBS_MODES:
        raise ValueError(f"unknown obs_mode {mode!r} (choose from {', '.join(OBS_MODES)})")
    if (
        isinstance(patch_size, bool)
        or not isinstance(patch_size, int)
        or patch_size < 3
        or patch_size % 2 == 0
    ):
        raise ValueError(f"patch_size must be an odd integer ≥ 3, got {patch_size!r}")


def obs_size(
    mode: str, patch_size: int = DEFAULT_PATCH, movers: bool = False, layers: bool = False
) -> int:
    """Length of the observation vector of a mode (a mover map adds the phase, and in `patch` mode a mover channel).

    On a 3D map (`layers`): paper 5, relative 12, patch 12 + 3·k² (k×k over three layers).
    """
    check_obs_mode(mode, patch_size)
    if layers:
        return {"paper": 5, "relative": 12, "patch": 12 + 3 * patch_size * patch_size}[mode]
    size = {"paper": 4, "relative": 8, "patch": 8 + patch_size * patch_size}[mode]
    if movers:
        size += 1 + (patch_size * patch_size if mode == "patch" else 0)
    return size


def observation_space(
    mode: str, patch_size: int = DEFAULT_PATCH, movers: bool = False, layers: bool = False
) -> spaces.Box:
    """Box(-1, 1, (obs_size,), float32)."""
    size = obs_size(mode, patch_size, movers, layers)
    return spaces.Box(-1.0, 1.0, (size,), dtype=np.float32)


def observe_cell(
    grid: GridMap,
    cell: Cell,
    goal: Cell,
    mode: str,
    patch_size: int = DEFAULT_PATCH,
    t: int = 0,
) -> np.ndarray:
    """The observation of the drone sitting at the centre of `cell` at step t.

    On a mover map the movers' cells at step t count as occupied in `paper`'s o bit and in the
    blocked bits, `patch` appends a k×k mover channel after the occupancy patch, and every mode
    ends with the phase (t mod L)/L, so that (cell, phase) is the Markov state. A stack's
    cells are observed by observe_voxel.
    """
    if grid.height:
        return observe_voxel(grid, cell, goal, mode, patch_size)
    n1 = grid.size - 1
    x, y = cell
    gx, gy = goal
    movers = set(grid.movers_at(t)) if grid.movers else ()

    def blocked(c: Cell) -> bool:
        return not grid.is_free(c) or c in movers

    if mode == "paper":
        near = any(
            (x + dx, y + dy) in grid.obstacles or (x + dx, y + dy) in movers for dx, dy in MOVES
        )
        vec = [x / n1, y / n1, manhattan(cell, goal) / (2 * n1), float(near)]
    else:
        vec = [x / n1, y / n1, (gx - x) / n1, (gy - y) / n1]
        vec += [float(blocked((x + dx, y + dy))) for dx, dy in MOVES]
        if mode == "patch":
            r = patch_size // 2
            window = [
                (px, py) for py in range(y + r, y - r - 1, -1) for px in range(x - r, x + r + 1)
            ]
            vec += [float(not grid.is_free(c)) for c in window]
            if grid.movers:
                vec += [float(c in movers) for c in window]
    if grid.movers:
        vec.append((t % grid.period) / grid.period)
    return np.asarray(vec, dtype=np.float32)


def observe_voxel(
    grid: GridMap, cell: Cell, goal: Cell, mode: str, patch_size: int = DEFAULT_PATCH
) -> np.ndarray:
    """The observation of the drone at the centre of cell (x, y, z) of a stack (docs/design.md §2).

    `paper`: [x/(N−1), y/(N−1), z/(H−1), d/d_max, o], d the 3D Manhattan distance, d_max =
    2(N−1) + (H−1), o = 1 when one of the six neighbours is an obstacle. `relative`: the position,
    the goal offset (gx−x, gy−y)/(N−1), (gz−z)/(H−1) and six blocked bits (obstacle or off the
    stack) in action order. `patch`: `relative`, then the k×k occupancy of the layers z−1, z, z+1
    (bottom first, each north row first; off the stack blocked).
    """
    n1, h1 = grid.size - 1, grid.height - 1
    x, y, z = cell
    gx, gy, gz = goal
    around = [(x + dx, y + dy, z + dz) for dx, dy, dz in MOVES_3D]
    if mode == "paper":
        near = any(c in grid.obstacles for c in around)
        d = manhattan(cell, goal) / (2 * n1 + h1)
        return np.asarray([x / n1, y / n1, z / h1, d, float(near)], dtype=np.float32)
    vec = [x / n1, y / n1, z / h1, (gx - x) / n1, (gy - y) / n1, (gz - z) / h1]
    vec += [float(not grid.is_free(c)) for c in around]
    if mode == "patch":
        r = patch_size // 2
        vec += [
            float(not grid.is_free((px, py, pz)))
            for pz in (z - 1, z, z + 1)
            for py in range(y + r, y - r - 1, -1)
            for px in range(x - r, x + r + 1)
        ]
    return np.asarray(vec, dtype=np.float32)


def observation_table(
    grid: GridMap, goal: Cell, mode: str, patch_size: int = DEFAULT_PATCH, t: int = 0
) -> np.ndarray:
    """Observations of every cell for one goal at step t, indexed [y, x] (the grid world's fast path).

    A stack's table is indexed [z, y, x] (`table[cell[::-1]]` on either).
    """
    size = obs_size(mode, patch_size, bool(grid.movers), bool(grid.height))
    layers = (grid.height,) if grid.height else ()
    table = np.zeros((*layers, grid.size, grid.size, size), dtype=np.float32)
    for cell in grid.cells():
        table[cell[::-1]] = observe_cell(grid, cell, goal, mode, patch_size, t)
    return table


def retarget_table(base: np.ndarray, grid: GridMap, goal: Cell, mode: str) -> np.ndarray:
    """observation_table for `goal` from a movers-free map's table for another goal: a copy with
    only the goal terms (paper: the distance; else the offsets) recomputed, as observe_cell does."""
    table = base.copy()
    n1 = grid.size - 1
    coords = np.indices(base.shape[:-1])[::-1]  # x, y (, z) of every [.., y, x] entry
    offsets = [g - c for g, c in zip(goal, coords)]
    if mode == "paper":
        span = 2 * n1 + (grid.height - 1 if grid.height else 0)
        table[..., len(goal)] = sum(np.abs(d) for d in offsets) / span
        return table
    scales = [n1, n1, grid.height - 1] if grid.height else [n1, n1]
    for i, (d, scale) in enumerate(zip(offsets, scales)):
        table[..., len(goal) + i] = d / scale
    return table


def set_position(
    obs: np.ndarray,
    mode: str,
    x: float,
    y: float,
    goal: Cell,
    n: int,
    z: float | None = None,
    height: int = 0,
) -> None:
    """Overwrite the position terms of a cell observation with a continuous position (cell units).

    On a stack (`height` layers) `z` is the layer coordinate and the terms are those of
    observe_voxel.
    """
    n1 = n - 1
    obs[0] = min(max(x / n1, 0.0), 1.0)
    obs[1] = min(max(y / n1, 0.0), 1.0)
    if height:
        h1 = height - 1
        obs[2] = min(max(z / h1, 0.0), 1.0)
        if mode != "paper":
            obs[3] = min(max((goal[0] - x) / n1, -1.0), 1.0)
            obs[4] = min(max((goal[1] - y) / n1, -1.0), 1.0)
            obs[5] = min(max((goal[2] - z) / h1, -1.0), 1.0)
        return
    if mode != "paper":
        obs[2] = min(max((goal[0] - x) / n1, -1.0), 1.0)
        obs[3] = min(max((goal[1] - y) / n1, -1.0), 1.0)


def obs_scale(
    mode: str, n: int, patch_size: int = DEFAULT_PATCH, period: int = 0, height: int = 0
) -> np.ndarray:
    """Per-component factors that turn an observation into the integers of its cell features.

    `period` is L of a mover map (its phase feature times L is t mod L); 0 for a static map.
    `height` is H of a stack of layers (0 for a planar map).
    """
    n1 = n - 1
    if height:
        h1 = height - 1
        if mode == "paper":
            return np.array([n1, n1, h1, 2 * n1 + h1, 1], dtype=np.float64)
        scale = [n1, n1, h1, n1, n1, h1] + [1] * 6
        if mode == "patch":
            scale += [1] * (3 * patch_size * patch_size)
        return np.array(scale, dtype=np.float64)
    if mode == "paper":
        scale = [n1, n1, 2 * n1, 1]
    else:
        scale = [n1] * 4 + [1] * 4
        if mode == "patch":
            scale += [1] * (patch_size * patch_size * (2 if period else 1))
    if period:
        scale.append(period)
    return np.array(scale, dtype=np.float64)


def obs_key(obs: np.ndarray, scale: np.ndarray) -> bytes:
    """Hashable key of the discrete cell features behind an observation (for tabular agents)."""
    return np.rint(np.asarray(obs, dtype=np.float64) * scale).astype(np.int16).tobytes()


# ---------------------------------------------------------------- the task both worlds pose

START_GOAL_MODES = ("fixed", "random")


class NavTask:
    """What both worlds share: the map, reward config, observation model, time limit, start/goal."""

    def __init__(
        self,
        map: GridMap | str | Path,
        obs_mode: str = "paper",
        reward: RewardConfig | dict | None = None,
        max_episode_steps: int | None = None,
        start_goal: str = "fixed",
        patch_size: int = DEFAULT_PATCH,
        start: Cell | None = None,
        goal: Cell | None = None,
        exclude_pairs: Iterable[tuple[Cell, Cell]] | None = None,
        slip: float = 0.0,
        allow_wait: bool = False,
    ) -> None:
        from dronenav_mj.maps import load_map

        self.grid = load_map(map, start, goal)
        check_obs_mode(obs_mode, patch_size)
        self.obs_mode = obs_mode
        self.patch_size = patch_size
        if reward is None:
            reward = RewardConfig()
        elif isinstance(reward, dict):
            reward = RewardConfig.from_dict(reward)
        elif not isinstance(reward, RewardConfig):
            raise ValueError(
                f"reward must be a RewardConfig or a dict, got {type(reward).__name__}"
            )
        self.reward = reward
        n = self.grid.size
        if max_episode_steps is None:
            max_episode_steps = 4 * n * n
        if (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, int)
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer, got {max_episode_steps!r}"
            )
        self.max_episode_steps = max_episode_steps
        if start_goal not in START_GOAL_MODES:
            raise ValueError(f"unknown start_goal {start_goal!r} (choose from fixed, random)")
        self.start_goal = start_goal
        self.exclude_pairs = frozenset(
            (tuple(s), tuple(g))
            for s, g in (exclude_pairs or ())  # type: ignore[misc]
        )
        self.slip = check_slip(slip)
        if not isinstance(allow_wait, bool):
            raise ValueError(f"allow_wait must be true or false, got {allow_wait!r}")
        layers = bool(self.grid.height)
        if layers and allow_wait:
            raise ValueError("allow_wait (hover) is for planar maps; a 3D map has six moves")
        if layers and self.slip:
            raise ValueError(f"slip is for planar maps; a 3D map has none (got slip={slip!r})")
        self.allow_wait = allow_wait
        self.n_actions = n_actions(allow_wait, layers)
        self.action_space = action_space(allow_wait, layers)
        self.has_movers = bool(self.grid.movers)
        self.period = self.grid.period
        self.observation_space = observation_space(obs_mode, patch_size, self.has_movers, layers)
        self.obs_scale = obs_scale(
            obs_mode, n, patch_size, self.period if self.has_movers else 0, self.grid.height
        )
        self._component = sorted(self.grid.reachable_from(self.grid.start))
        self._tables: dict[Cell, np.ndarray] = {}
        self._base: np.ndarray | None = None
        self._checked: set[tuple[Cell, Cell]] = set()

    def observe(self, cell: Cell, goal: Cell, t: int) -> np.ndarray:
        """The observation of `cell` at step t (a fresh array)."""
        if self.has_movers:
            return observe_cell(self.grid, cell, goal, self.obs_mode, self.patch_size, t)
        return self.table(goal)[cell[::-1]].copy()

    def executed_action(self, action: int, rng: np.random.Generator) -> tuple[int, bool]:
        """The move executed for `action` and whether it slipped; draws from rng only if slip > 0."""
        if not self.slip:
            return action, False
        return slip_action(action, float(rng.random()), self.slip)

    def table(self, goal: Cell) -> np.ndarray:
        """Observation table of every cell for `goal` (cached)."""
        table = self._tables.get(goal)
        if table is None:
            if len(self._tables) > 256:
                self._tables.clear()
            if self._base is None:
                self._base = observation_table(
                    self.grid, self.grid.goal, self.obs_mode, self.patch_size
                )
            table = retarget_table(self._base, self.grid, goal, self.obs_mode)
            self._tables[goal] = table
        return table

    def sample_pair(
        self, rng: np.random.Generator, options: dict | None = None
    ) -> tuple[Cell, Cell]:
        """The episode's (start, goal): options override, else fixed or sampled with `rng`."""
        options = options or {}
        unknown = set(options) - {"start", "goal"}
        if unknown:
            raise ValueError(f"unknown reset option {sorted(unknown)[0]!r} (known: start, goal)")
        if self.start_goal == "random" and not ("start" in options and "goal" in options):
            start, goal = self._random_pair(rng)
        else:
            start, goal = self.grid.start, self.grid.goal
        dims = self.grid.dims
        start = _as_cell(options.get("start", start), "reset option start", dims)
        goal = _as_cell(options.get("goal", goal), "reset option goal", dims)
        if ("start" in options or "goal" in options) and (start, goal) not in self._checked:
            self.grid.check_pair(start, goal)  # a BFS: once per pair
            self._checked.add((start, goal))
        return start, goal

    def _random_pair(self, rng: np.random.Generator) -> tuple[Cell, Cell]:
        cells = self._component
        if len(cells) < 2:
            raise ValueError("the map has fewer than two connected free cells")
        occupied = set(self.grid.movers_at(0))
        for _ in range(10_000):
            i, j = rng.choice(len(cells), size=2, replace=False)
            pair = (cells[int(i)], cells[int(j)])
            if pair not in self.exclude_pairs and pair[0] not in occupied:
                return pair
        raise ValueError("every start/goal pair of the map is excluded")
