"""GridNavVectorEnv: B copies of the grid world stepped at once with numpy array arithmetic.

Same MDP, rewards and observations as GridNavEnv (all from `dronenav_mj.mdp`); the state of the
copies is a handful of integer arrays (cell, goal, distance, step counter) and every step is a
fixed number of array operations on them, whatever B is.

Autoreset follows gymnasium 1.x: ``NEXT_STEP`` (the default, as in gymnasium) resets a finished
copy on the following ``step`` call, which ignores that copy's action and returns its first
observation with reward 0; ``SAME_STEP`` resets it inside the finishing step and puts the last
observation and step info in ``info["final_obs"]`` / ``info["final_info"]``; ``DISABLED`` leaves
resetting to ``reset(options={"reset_mask": ...})``. Infos follow the vector convention: one
array per key plus a boolean ``_key`` mask, laid out exactly as SyncVectorEnv over GridNavEnvs
lays them out (step keys for copies that stepped, ``cell``/``goal``/``distance`` for copies that
were reset), except that ``cell`` and ``goal`` are int arrays of shape (B, 2) rather than object
arrays of tuples, and the string ``outcome`` and ``TimeLimit.truncated`` are left out.

Seeding: one generator, ``self.np_random``, seeded by ``reset(seed=...)``, draws every random
start/goal pair, for the copies being reset in increasing copy order. Pairs are uniform over the
ordered distinct pairs of the start's connected component minus ``exclude_pairs``, the same
distribution GridNavEnv samples from but not the same stream as B GridNavEnvs with seeds
``seed + i``. Whenever a copy is reset, its start is ``info["cell"]`` and its goal
``info["goal"]`` (both masked by ``info["_goal"]``), so a GridNavEnv reset with
``options={"start": ..., "goal": ...}`` replays it exactly. With ``start_goal="fixed"`` no
randomness is used at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from dronenav_mj import mdp
from dronenav_mj.envs.base import NavVectorEnv
from dronenav_mj.envs.vector_info import check_actions, masked, restore, snapshot
from dronenav_mj.maps import HOVER, Cell, GridMap, mover_name, obstacle_name

# Outcome codes, ordered so that `code <= COLLISION` means "terminated"; RESET marks a copy whose
# step call only resets it (NEXT_STEP autoreset): no reward, no step info.
GOAL, COLLISION, OFF_GRID, MOVE, RESET = 0, 1, 2, 3, 4
CODE_OUTCOMES = (mdp.GOAL, mdp.COLLISION, mdp.OFF_GRID, mdp.MOVE)
KEEPS_DISTANCE = np.array([o not in mdp.DISPLACING for o in CODE_OUTCOMES] + [True])
"""Whether the distance to the goal is unchanged after an outcome code (the drone stays put)."""

STEP_INFO_KEYS = (
    "is_success",
    "collision",
    "off_grid",
    "cell",
    "distance",
    "reward_outcome",
    "reward_shaping",
    "slipped",
)
RESET_INFO_KEYS = ("cell", "goal", "distance")

ALLOWED_PAIRS_LIMIT = 1 << 22
"""Largest number of ordered pairs for which exclusions are handled with an explicit allowed list."""


class GridLookup:
    """Per-map lookup arrays over flat cell indices c = y·N + x: moves, outcomes, observations.

    On a 3D map (H layers) c = (z·N + y)·N + x, there are six moves, the coordinate arrays hold
    (x, y, z) and the goal-dependent observation terms take the goal's z too (`gz`).

    With A actions, move tables are indexed A·c + a. On a mover map (period L) the outcome
    and observation tables hold L phases one after the other: outcome of (c, a) at phase p at
    index p·A·N² + A·c + a, the observation of c at phase p at row p·N² + c.
    """

    def __init__(
        self,
        grid: GridMap,
        mode: str,
        patch_size: int = mdp.DEFAULT_PATCH,
        allow_wait: bool = False,
    ) -> None:
        mdp.check_obs_mode(mode, patch_size)
        n = grid.size
        self.n = n
        self.height = h = grid.height
        self.mode = mode
        self.actions = k = mdp.n_actions(allow_wait, bool(h))
        self.movers = bool(grid.movers)
        self.period = grid.period
        self.cell_count = n * n * (h or 1)
        cells = np.arange(self.cell_count, dtype=np.intp)
        self.x = cells % n
        self.y = (cells // n) % n
        self.z = cells // (n * n)
        coords = [self.x, self.y, self.z] if h else [self.x, self.y]
        self.xy = np.stack(coords, axis=1).astype(np.int64)
        """Coordinates of every cell, (x, y), or (x, y, z) on a 3D map."""
        occ = grid.occupancy()
        self.obstacle = occ.reshape(-1)
        nxt = np.empty((self.cell_count, k), dtype=np.intp)
        code = np.empty((self.cell_count, k), dtype=np.int8)
        for a, move in enumerate(grid.moves):
            dx, dy, dz = (*move, 0)[:3]
            nx, ny, nz = self.x + dx, self.y + dy, self.z + dz
            inside = (nx >= 0) & (nx < n) & (ny >= 0) & (ny < n) & (nz >= 0) & (nz < (h or 1))
            target = np.where(inside, (nz * n + ny) * n + nx, cells)
            nxt[:, a] = target
            code[:, a] = np.where(
                inside, np.where(self.obstacle[target], COLLISION, MOVE), OFF_GRID
            )
        if allow_wait:
            nxt[:, HOVER] = cells
            code[:, HOVER] = MOVE
        self.next_cell = nxt.reshape(-1)
        """Cell reached by action a from cell c, at index A·c + a (the cell itself when off-grid)."""
        self.land_cell = np.where(code == COLLISION, cells[:, None], nxt).reshape(-1)
        """Cell the drone is in after action a from cell c (a collision leaves it in c)."""
        self.move_code = code.reshape(-1)
        """Outcome code of action a from cell c ignoring the goal (and movers), at index A·c + a."""
        n1 = n - 1
        self.dist_lut = (np.arange(2 * n - 1) / (2 * n1)).astype(np.float32)
        self.rel_lut = (np.arange(-n1, n1 + 1) / n1).astype(np.float32)
        if h:
            h1 = h - 1
            self.dist_lut = (np.arange(2 * n1 + h1 + 1) / (2 * n1 + h1)).astype(np.float32)
            self.rel_z_lut = (np.arange(-h1, h1 + 1) / h1).astype(np.float32)
            table = mdp.observation_table(grid, grid.goal, mode, patch_size)
            self.static_obs = table.reshape(self.cell_count, -1)
            """Observation of every cell; the goal-dependent components are overwritten."""
        elif self.movers:
            self._mover_tables(grid, patch_size)
        else:
            self.static_obs = self._static_obs(occ, mode, patch_size)
            """Observation of every cell with the goal-dependent components left at 0."""

    def index(self, cell: Cell) -> int:
        """The flat index of a cell."""
        c = cell[1] * self.n + cell[0]
        return c + cell[2] * self.n * self.n if self.height else c

    def _mover_tables(self, grid: GridMap, patch_size: int) -> None:
        """Per-phase outcome codes, hit movers and observations (from mdp's rules, cell by cell)."""
        n, k, period = self.n, self.actions, self.period
        code = np.tile(self.move_code, period)
        hit = np.full(code.shape, -1, dtype=np.int16)
        rows = []
        for p in range(period):
            for c in range(n * n):
                cell = (int(self.x[c]), int(self.y[c]))
                if self.obstacle[c]:
                    continue
                for a in range(k):
                    i = p * k * n * n + k * c + a
                    if code[i] == COLLISION:
                        continue
                    after = tuple(self.xy[self.next_cell[k * c + a]])
                    m = grid.mover_hit(cell, after, p)  # type: ignore[arg-type]
                    if m is not None:
                        code[i], hit[i] = COLLISION, m
            table = mdp.observation_table(grid, (0, 0), self.mode, patch_size, p)
            rows.append(table.reshape(n * n, -1))
        self.phase_code = code
        """Outcome code of (c, a) at phase p ignoring the goal, movers included."""
        self.phase_hit = hit
        """Index of the mover hit by (c, a) at phase p, or -1."""
        self.static_obs = np.concatenate(rows)
        """Observation of every (phase, cell) row with the goal-dependent components left over."""

    def _static_obs(self, occ: np.ndarray, mode: str, patch_size: int) -> np.ndarray:
        n, n1 = self.n, self.n - 1
        table = np.zeros((n * n, mdp.obs_size(mode, patch_size)), dtype=np.float32)
        table[:, 0] = (self.x / n1).astype(np.float32)
        table[:, 1] = (self.y / n1).astype(np.float32)
        r = max(1, patch_size // 2)
        # obstacles padded with off-grid cells: free for `paper`, blocked for the other modes
        pad = np.pad(occ, r, constant_values=mode != "paper")
        px, py = self.x + r, self.y + r
        around = [pad[py + dy, px + dx] for dx, dy in mdp.MOVES]
        if mode == "paper":
            table[:, 3] = np.logical_or.reduce(around)
            return table
        table[:, 4:8] = np.stack(around, axis=1)
        if mode == "patch":
            h = patch_size // 2
            col = 8
            for oy in range(h, -h - 1, -1):
                for ox in range(-h, h + 1):
                    table[:, col] = pad[py + oy, px + ox]
                    col += 1
        return table

    def distance(
        self, cells: np.ndarray, gx: np.ndarray, gy: np.ndarray, gz: np.ndarray | None = None
    ) -> np.ndarray:
        """Manhattan distance (int64) from each cell to its goal (gx, gy), or (gx, gy, gz) in 3D."""
        dx = self.x.take(cells)
        dx -= gx
        dy = self.y.take(cells)
        dy -= gy
        d = np.abs(dx, out=dx) + np.abs(dy, out=dy)
        if gz is not None:
            d += np.abs(self.z.take(cells) - gz)
        return d

    def observe(
        self,
        cells: np.ndarray,
        gx: np.ndarray,
        gy: np.ndarray,
        dist: np.ndarray | None = None,
        phase: np.ndarray | None = None,
        gz: np.ndarray | None = None,
    ) -> np.ndarray:
        """Observations (float32, one row per cell) of cells with goals (gx, gy); dist if known."""
        rows = cells if phase is None else cells + phase * (self.n * self.n)
        obs = self.static_obs.take(rows, axis=0)
        if self.height:
            if self.mode == "paper":
                if dist is None:
                    dist = self.distance(cells, gx, gy, gz)
                obs[:, 3] = self.dist_lut.take(dist)
            else:
                n1, h1 = self.n - 1, self.height - 1
                obs[:, 3] = self.rel_lut.take(gx + n1 - self.x.take(cells))
                obs[:, 4] = self.rel_lut.take(gy + n1 - self.y.take(cells))
                obs[:, 5] = self.rel_z_lut.take(gz + h1 - self.z.take(cells))
            return obs
        if self.mode == "paper":
            if dist is None:
                dist = self.distance(cells, gx, gy)
            obs[:, 2] = self.dist_lut.take(dist)
        else:
            n1 = self.n - 1
            obs[:, 2] = self.rel_lut.take(gx + n1 - self.x.take(cells))
            obs[:, 3] = self.rel_lut.take(gy + n1 - self.y.take(cells))
        return obs

    def goal_tables(self, goal: int) -> tuple[np.ndarray, np.ndarray]:
        """Observation of every (phase,) cell row and distance of every cell for one goal."""
        cells = np.arange(self.cell_count, dtype=np.intp)
        gx = np.full(cells.shape, self.x[goal])
        gy = np.full(cells.shape, self.y[goal])
        gz = np.full(cells.shape, self.z[goal]) if self.height else None
        dist = self.distance(cells, gx, gy, gz)
        if not self.movers:
            return self.observe(cells, gx, gy, dist, gz=gz), dist
        obs = [
            self.observe(cells, gx, gy, dist, np.full_like(cells, p)) for p in range(self.period)
        ]
        return np.concatenate(obs), dist

    def move_tables(self, goal: int, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outcome code and distance after each move (index [p·A·N² +] A·c + a) for one goal."""
        nxt = self.next_cell
        if self.movers:
            code = self.phase_code.copy()
            nxt = np.tile(nxt, self.period)
            code[(nxt == goal) & (code != COLLISION)] = GOAL
        else:
            code = self.move_code.copy()
            code[nxt == goal] = GOAL
        before = np.tile(np.repeat(dist, self.actions), self.period if self.movers else 1)
        after = np.where(KEEPS_DISTANCE.take(code), before, dist.take(nxt))
        return code, after


class GridNavVectorEnv(NavVectorEnv):
    """B copies of GridNavEnv stepped together as integer arrays (see the module docstring)."""

    single_env_name = "GridNavEnv"

    def __init__(
        self,
        num_envs: int,
        map: GridMap | str | Path = "paper10",
        obs_mode: str = "paper",
        reward: mdp.RewardConfig | dict | None = None,
        max_episode_steps: int | None = None,
        start_goal: str = "fixed",
        patch_size: int = mdp.DEFAULT_PATCH,
        start: Cell | None = None,
        goal: Cell | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        exclude_pairs: list[tuple[Cell, Cell]] | None = None,
        render_mode: str | None = None,
        slip: float = 0.0,
        allow_wait: bool = False,
    ) -> None:
        self._check_count("num_envs", num_envs)
        self._init_mode(render_mode, autoreset_mode)
        self._init_task(
            num_envs,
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

        self._lk = GridLookup(self.grid, obs_mode, patch_size, allow_wait)
        self._movers = self._lk.movers
        self._slip = self.task.slip
        self._perp = np.array([*mdp.PERPENDICULAR, (HOVER, HOVER)][: self._lk.actions])
        cfg = self.task.reward
        self._reward_by_code = np.array([*(mdp.outcome_reward(cfg, o) for o in CODE_OUTCOMES), 0.0])
        self._shaping = cfg.distance_shaping
        self._fixed_start = self._lk.index(self.grid.start)
        self._fixed_goal = self._lk.index(self.grid.goal)
        self._fixed_obs, self._fixed_dist = self._lk.goal_tables(self._fixed_goal)
        self._fixed_code, self._fixed_after = self._lk.move_tables(
            self._fixed_goal, self._fixed_dist
        )
        self._labels: np.ndarray | None = None
        self._setup_sampling()

        b = self.num_envs
        self._pos = np.full(b, self._fixed_start, dtype=np.intp)
        self._gpos = np.full(b, self._fixed_goal, dtype=np.intp)
        self._gx = self._lk.x[self._gpos]
        self._gy = self._lk.y[self._gpos]
        self._gz = self._lk.z[self._gpos] if self.grid.height else None
        """The goals' layers on a 3D map (None on a 2D map)."""
        if self.grid.height:
            self._STATE_ARRAYS = (*self._STATE_ARRAYS, "_gz")
        self._dist = self._fixed_dist[self._pos]
        self._steps = np.zeros(b, dtype=np.int64)
        self._obs_cell = self._pos.copy()
        self._all_fixed_goal = True

    # ------------------------------------------------------------ public state

    _STATE_ARRAYS = ("_pos", "_gpos", "_gx", "_gy", "_dist", "_steps", "_obs_cell", "_needs_reset")
    _STATE_VALUES = ("_all_fixed_goal", "_was_reset")

    def state_dict(self) -> dict[str, Any]:
        """The copies' state between two steps, with the RNG (resume checkpoints)."""
        return snapshot(self, self._STATE_ARRAYS, self._STATE_VALUES)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from state_dict() of an env built with the same arguments."""
        restore(self, state, self._STATE_ARRAYS, self._STATE_VALUES)

    @property
    def cells(self) -> np.ndarray:
        """Current cell (x, y) of every copy, shape (B, 2) ((x, y, z), (B, 3) on a 3D map)."""
        return self._lk.xy[self._pos]

    @property
    def goals(self) -> np.ndarray:
        """Current episode goal (x, y) of every copy, shape (B, 2) ((B, 3) on a 3D map)."""
        return self._lk.xy[self._gpos]

    # ------------------------------------------------------------ reset

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all copies, or those of `options["reset_mask"]`; `start`/`goal` override pairs."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"seed must be an integer or None, got {seed!r}")
        super().reset(seed=None if seed is None else int(seed))
        idx, options = self._reset_selection(options)
        b = self.num_envs
        start = self._option_cells(options, "start", idx)
        goal = self._option_cells(options, "goal", idx)
        self._dist = self._dist.copy()  # the last step's info["distance"] must not change
        self._reset_copies(idx, start, goal)
        self._needs_reset[idx] = False
        self._was_reset = True
        obs = self._observe(self._obs_cell)
        is_reset = np.zeros(b, dtype=bool)
        is_reset[idx] = True
        info: dict[str, Any] = {}
        self._add_reset_info(info, is_reset, idx)
        return obs, info

    def _option_cells(self, options: dict, key: str, idx: np.ndarray) -> np.ndarray | None:
        """Flat cell indices of a start/goal option for the copies `idx` (None if absent)."""
        value = self._option_xy(options, key)
        if value is None:
            return None
        xy = value[idx].astype(np.int64)
        n = self.grid.size
        inside = np.all((xy >= 0) & (xy < n), axis=1)
        if self.grid.height:
            inside &= xy[:, 2] < self.grid.height
        if not inside.all():
            cell = tuple(int(v) for v in xy[np.argmin(inside)])
            raise ValueError(f"{key} {cell} lies outside the {self.grid.shape_text} grid")
        flat = xy[:, 1] * n + xy[:, 0]
        if self.grid.height:
            flat += xy[:, 2] * n * n
        return flat.astype(np.intp)

    def _reset_copies(
        self, idx: np.ndarray, start: np.ndarray | None = None, goal: np.ndarray | None = None
    ) -> None:
        """New episodes for copies `idx`: state set, start/goal sampled or taken from options."""
        k = idx.size
        fixed = self.task.start_goal == "fixed"
        if fixed and start is None and goal is None and self._all_fixed_goal:
            # the common autoreset: goal arrays already hold the fixed goal
            self._pos[idx] = self._fixed_start
            self._obs_cell[idx] = self._fixed_start
            self._dist[idx] = self._fixed_dist[self._fixed_start]
            self._steps[idx] = 0
            return
        if not fixed and (start is None or goal is None):
            s, g = self._sample_pairs(k)
        else:
            s = np.full(k, self._fixed_start, dtype=np.intp)
            g = np.full(k, self._fixed_goal, dtype=np.intp)
        if start is not None:
            s = start
        if goal is not None:
            g = goal
        if start is not None or goal is not None:
            self._check_pairs(s, g)
        self._pos[idx] = s
        self._obs_cell[idx] = s
        self._gpos[idx] = g
        gx, gy = self._lk.x[g], self._lk.y[g]
        self._gx[idx] = gx
        self._gy[idx] = gy
        gz = None
        if self._gz is not None:
            gz = self._lk.z[g]
            self._gz[idx] = gz
        self._dist[idx] = self._lk.distance(s, gx, gy, gz)
        self._steps[idx] = 0
        if not fixed:
            self._all_fixed_goal = False
        else:
            self._all_fixed_goal = bool(np.all(self._gpos == self._fixed_goal))

    def _check_pairs(self, s: np.ndarray, g: np.ndarray) -> None:
        """ValueError (GridMap.check_pair's message) unless every pair is free, distinct, connected."""
        labels = self._component_labels()
        bad = (labels[s] < 0) | (labels[g] < 0) | (s == g) | (labels[s] != labels[g])
        if bad.any():
            i = int(np.argmax(bad))
            xy = self._lk.xy
            self.grid.check_pair(tuple(map(int, xy[s[i]])), tuple(map(int, xy[g[i]])))
            raise ValueError(f"invalid start/goal pair {xy[s[i]]} -> {xy[g[i]]}")

    def _component_labels(self) -> np.ndarray:
        """Connected-component label of every cell (-1 on obstacles), computed once."""
        if self._labels is None:
            lk = self._lk
            labels = np.where(lk.obstacle, -1, -2)
            label = 0
            for c in np.flatnonzero(labels == -2):
                if labels[c] != -2:
                    continue
                comp = self.grid.reachable_from(tuple(int(v) for v in lk.xy[c]))
                labels[[lk.index(cell) for cell in comp]] = label
                label += 1
            self._labels = labels
        return self._labels

    # ------------------------------------------------------------ random pairs

    def _setup_sampling(self) -> None:
        """Component of the map's start and the excluded pairs, as index arrays."""
        lk = self._lk
        comp = np.array(
            sorted(lk.index(c) for c in self.grid.reachable_from(self.grid.start)),
            dtype=np.intp,
        )
        self._comp = comp
        k = comp.size
        where = np.full(lk.cell_count, -1, dtype=np.int64)
        where[comp] = np.arange(k)
        codes = []
        dims = self.grid.dims
        for s, g in self.task.exclude_pairs:
            if len(s) == len(g) == dims and self.grid.in_bounds(s) and self.grid.in_bounds(g):
                i, j = where[lk.index(s)], where[lk.index(g)]
                if i >= 0 and j >= 0 and i != j:
                    codes.append(i * k + j)
        excluded = np.unique(np.array(codes, dtype=np.int64))
        self._excluded = excluded if excluded.size else None
        self._all_excluded = excluded.size == k * (k - 1)
        self._allowed: np.ndarray | None = None
        if self._excluded is not None and not self._all_excluded and k * k <= ALLOWED_PAIRS_LIMIT:
            allowed = np.arange(k * k, dtype=np.int64)
            allowed = allowed[(allowed // k) != (allowed % k)]
            self._allowed = np.setdiff1d(allowed, excluded, assume_unique=True)

    def _sample_pairs(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """m (start, goal) flat-index pairs, uniform over the allowed ordered pairs."""
        k = self._comp.size
        if k < 2:
            raise ValueError("the map has fewer than two connected free cells")
        if self._all_excluded:
            raise ValueError("every start/goal pair of the map is excluded")
        rng = self.np_random
        if self._allowed is not None:
            code = self._allowed[rng.integers(self._allowed.size, size=m)]
            i, j = code // k, code % k
        else:
            i, j = self._distinct_pairs(rng, m, k)
            if self._excluded is not None:
                for _ in range(10_000):
                    bad = np.flatnonzero(np.isin(i * k + j, self._excluded))
                    if bad.size == 0:
                        break
                    i[bad], j[bad] = self._distinct_pairs(rng, bad.size, k)
                else:
                    raise ValueError("every start/goal pair of the map is excluded")
        return self._comp[i], self._comp[j]

    @staticmethod
    def _distinct_pairs(rng: np.random.Generator, m: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """m uniform ordered pairs (i, j) of distinct indices in 0..k-1."""
        i = rng.integers(k, size=m)
        j = rng.integers(k - 1, size=m)
        j += j >= i
        return i, j

    # ------------------------------------------------------------ step

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One action per copy; finished copies are reset per `autoreset_mode`."""
        self._check_steppable()
        a = check_actions(actions, self.num_envs, self._lk.actions)
        lk = self._lk
        mode = self.autoreset_mode
        reset_now = self._needs_reset
        reset_idx = reset_now.nonzero()[0] if mode == AutoresetMode.NEXT_STEP else _NONE
        slipped = None
        if self._slip:
            a, slipped = self._slipped(a, reset_now)
        pos = self._pos
        if lk.actions == 4:
            move = pos << 2
            move += a
        else:
            move = pos * lk.actions + a
        nxt = lk.next_cell.take(move)
        # a mover map's outcome tables hold every phase: offset by the phase of this step
        at = move + (self._steps % lk.period) * (lk.actions * lk.n * lk.n) if self._movers else move
        d_before = self._dist
        d_next = None
        if self._all_fixed_goal:  # the goal is in the per-move tables
            code = self._fixed_code.take(at)
            d_after = self._fixed_after.take(at)
            if reset_idx.size:
                code[reset_idx] = RESET
                d_after[reset_idx] = d_before.take(reset_idx)
        else:
            code = (lk.phase_code if self._movers else lk.move_code).take(at)
            code[(nxt == self._gpos) & (code != COLLISION)] = GOAL
            if reset_idx.size:
                code[reset_idx] = RESET
            d_next = lk.distance(nxt, self._gx, self._gy, self._gz)
            d_after = np.where(KEEPS_DISTANCE.take(code), d_before, d_next)
        base = self._reward_by_code.take(code)
        if self._shaping:
            shaping = self._shaping * (d_before - d_after)
            reward = base + shaping
        else:
            shaping = np.zeros(self.num_envs)
            reward = base.copy()
        terminated = code <= COLLISION
        collided = code == COLLISION
        hits = self._collision_names(collided, nxt, at) if collided.any() else None
        self._pos = np.where(collided, pos, nxt) if self._movers else lk.land_cell.take(move)
        self._obs_cell = nxt
        self._dist = d_after
        self._steps += 1
        if reset_idx.size:
            self._reset_copies(reset_idx)  # writes the new starts into nxt and d_after
            if d_next is not None:
                d_next[reset_idx] = d_after.take(reset_idx)
        truncated = np.greater(self._steps >= self.max_episode_steps, terminated)
        obs = self._observe(nxt, d_next)
        values = {
            "is_success": code == GOAL,
            "collision": collided,
            "off_grid": code == OFF_GRID,
            "reward_outcome": base,
            "reward_shaping": shaping,
            "slipped": np.zeros(self.num_envs, dtype=bool) if slipped is None else slipped,
        }
        if mode == AutoresetMode.SAME_STEP:
            done = terminated | truncated
            if done.any():
                info = self._same_step_reset(obs, values, done, hits)
                self._needs_reset = np.zeros(self.num_envs, dtype=bool)
                return obs, reward, terminated, truncated, info
        # NEXT_STEP copies being reset have code RESET, so their step values are all zero
        info = {}
        if reset_idx.size < self.num_envs:
            stepped = ~reset_now
            for key, value in values.items():
                info[key], info["_" + key] = value, stepped.copy()
        if hits is not None:
            info["collision_with"], info["_collision_with"] = hits, collided.copy()
        everyone = np.ones(self.num_envs, dtype=bool)
        info["cell"], info["_cell"] = lk.xy.take(nxt, axis=0), everyone
        info["distance"], info["_distance"] = d_after.copy(), everyone.copy()
        if reset_idx.size:
            goal = np.zeros((self.num_envs, self.grid.dims), dtype=np.int64)
            goal[reset_idx] = lk.xy.take(self._gpos.take(reset_idx), axis=0)
            info["goal"], info["_goal"] = goal, reset_now.copy()
        self._needs_reset = terminated | truncated
        return obs, reward, terminated, truncated, info

    def _observe(self, cells: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
        """Observations of the copies at `cells` (their own goals); `dist` their goal distances."""
        lk = self._lk
        phase = self._steps % lk.period if self._movers else None
        if self._all_fixed_goal:
            rows = cells if phase is None else cells + phase * (lk.n * lk.n)
            return self._fixed_obs.take(rows, axis=0)
        return lk.observe(cells, self._gx, self._gy, dist, phase, self._gz)

    def _slipped(self, a: np.ndarray, resetting: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The executed actions (mdp.slip_action, one uniform draw per copy) and who slipped."""
        u = self.np_random.random(self.num_envs)
        slipped = (u < self._slip) & (a != HOVER) & ~resetting
        side = (u >= 0.5 * self._slip).astype(np.intp)
        executed = a.copy()
        executed[slipped] = self._perp[a[slipped], side[slipped]]
        return executed, slipped

    def _collision_names(self, collided: np.ndarray, nxt: np.ndarray, at: np.ndarray) -> np.ndarray:
        """`info["collision_with"]` of the colliding copies: a pillar's or a mover's name."""
        names = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(collided):
            cell = nxt[i]
            if self._lk.obstacle[cell]:
                names[i] = obstacle_name(self.grid, tuple(int(v) for v in self._lk.xy[cell]))
            else:
                names[i] = mover_name(int(self._lk.phase_hit[at[i]]))
        return names

    def _same_step_reset(
        self,
        obs: np.ndarray,
        values: dict[str, np.ndarray],
        done: np.ndarray,
        hits: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """SAME_STEP: final_obs/final_info of the finished copies, which are reset into `obs`."""
        lk = self._lk
        idx = np.flatnonzero(done)
        values = {
            **values,
            "cell": lk.xy.take(self._obs_cell, axis=0),
            "distance": self._dist.copy(),
        }
        info: dict[str, Any] = {
            **self._final_obs(obs, done),
            "final_info": masked(values, done),
            "_final_info": done.copy(),
        }
        if hits is not None:
            final = info["final_info"]
            final["collision_with"], final["_collision_with"] = hits, hits != None  # noqa: E711
        self._reset_copies(idx)
        obs[idx] = self._reset_obs(idx)
        if idx.size < self.num_envs:
            info.update(masked({k: values[k] for k in values if k not in RESET_INFO_KEYS}, ~done))
        everyone = np.ones(self.num_envs, dtype=bool)
        info["cell"], info["_cell"] = lk.xy.take(self._obs_cell, axis=0), everyone
        info["distance"], info["_distance"] = self._dist.copy(), everyone.copy()
        goal = np.zeros((self.num_envs, self.grid.dims), dtype=np.int64)
        goal[idx] = lk.xy.take(self._gpos.take(idx), axis=0)
        info["goal"], info["_goal"] = goal, done.copy()
        return info

    def _reset_obs(self, idx: np.ndarray) -> np.ndarray:
        """First observations of copies `idx`, which have just been reset (phase 0)."""
        s = self._pos[idx]
        if self._all_fixed_goal:
            return self._fixed_obs.take(s, axis=0)
        phase = np.zeros_like(s) if self._movers else None
        gz = None if self._gz is None else self._gz[idx]
        return self._lk.observe(s, self._gx[idx], self._gy[idx], self._dist[idx], phase, gz)

    def _add_reset_info(self, info: dict[str, Any], mask: np.ndarray, idx: np.ndarray) -> None:
        """Reset keys (cell = start, goal, distance) for copies `idx`, merged into `info`."""
        b, dims = self.num_envs, self.grid.dims
        cell = np.zeros((b, dims), dtype=np.int64)
        distance = np.zeros(b, dtype=np.int64)
        goal = np.zeros((b, dims), dtype=np.int64)
        cell[idx] = self._lk.xy[self._pos[idx]]
        distance[idx] = self._dist[idx]
        goal[idx] = self._lk.xy[self._gpos[idx]]
        info["cell"], info["_cell"] = cell, mask.copy()
        info["distance"], info["_distance"] = distance, mask.copy()
        info["goal"], info["_goal"] = goal, mask.copy()

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release: the copies are plain arrays."""


_NONE = np.zeros(0, dtype=np.intp)
