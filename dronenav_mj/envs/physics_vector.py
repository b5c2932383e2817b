"""QuadNavVectorEnv: B copies of QuadNavEnv flown together, one mj_step for many drones.

Same MDP as QuadNavEnv (rewards, observations, info, time limit and start/goal all from
`dronenav_mj.mdp`), same physics: every copy's drone flies in its own world of a batch model
(`sim.batch_scene`: up to `worlds_per_model` collision-separated copies of the map in one MjModel,
at the single env's coordinates) under the vectorized controller of `sim.batch_control`, which
is the scalar law bit for bit. A copy reproduces a QuadNavEnv given the same actions exactly
(positions, observations, rewards, flags, cells, every info value), with disturbances too under
the seeding contract below. Only the drone state after a step that ends in a contact can differ
in the last bits (about 1e-15, from the contact solver), and no output of that step shows it.

**Stepping and failure** are `sim.batch_flight`'s: a vector step gives every copy its grid
action at once and flies them together, one array pass of the controller per tick for all flying
copies and one `mj_step` per batch model that holds one (`sim.batch_slots`), the copies split
over `threads` lanes of their own models and thread (`sim.batch_flight.Lanes`; by default one per
CPU with at least `MIN_LANE_COPIES` copies each); it returns when
every copy's action has ended. Between steps a copy's state lives in
arrays of this env and is loaded into a slot for each flight, so nothing a neighbour does
reaches it; `collision_with` is the single env's geom name.

**Autoreset** follows gymnasium 1.x as GridNavVectorEnv does: ``NEXT_STEP`` (default) resets a
finished copy on the next `step`, which ignores its action and returns its first observation with
reward 0; ``SAME_STEP`` resets it inside the finishing step and puts the last observation and step
info in ``info["final_obs"]`` / ``info["final_info"]``; ``DISABLED`` leaves it to
``reset(options={"reset_mask": ...})``, and there ``step(actions, active=mask)`` flies only the
copies of a boolean mask (the others neither fly nor change, their rewards and flags stay zero and
their info masks off), so copies that finished early wait without a flight. Info: one array per
key with a boolean ``_key`` mask; the step keys of QuadNavEnv (`is_success`, `collision`,
`off_grid`, `reward_outcome`, `reward_shaping`, `physics_steps`, `action_time`, `tracking_error`,
`settled`, `min_clearance`, `unstable`, `collision_with`) for copies that stepped, `cell` (int
(B, 2)), `distance` and `sim_time` for every copy, `goal` (int (B, 2)) for copies that were reset;
`outcome` and `TimeLimit.truncated` are left out, as in GridNavVectorEnv. With
``odometer=True``, `distance_flown` (B,) is every copy's horizontal distance flown since its
reset, summed tick by tick in the order and rounding of evaluate's odometer on a QuadNavEnv (not
part of `state_dict`).

**Seeding contract.** Every copy has its own generator and draws from it exactly what QuadNavEnv
draws from `np_random`, in the same order: the random start/goal pair, the episode's mass and
inertia factors, wind direction and initial gust, the sensor noise of each observation and, per
action, its sensor-noise and gust-increment arrays. ``reset(seed=s)`` gives copy i the generator
of ``QuadNavEnv.reset(seed=s + i)`` (``seed`` may also be a list of B seeds or None per copy);
autoresets continue a copy's stream as ``QuadNavEnv.reset()`` without a seed does. So copy i with
its actions replays a QuadNavEnv seeded s + i and reset without a seed after every episode, the
same contract as gymnasium's SyncVectorEnv over QuadNavEnvs. ``reset(seed=None)`` seeds copies
that have no generator yet from fresh entropy. (`exclude_pairs`, which QuadNavEnv lacks, makes
the random-pair sampler redraw excluded pairs, so those streams then differ.)
"""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode

from dronenav_mj import mdp
from dronenav_mj.envs.base import NavVectorEnv
from dronenav_mj.envs.physics import check_gains
from dronenav_mj.envs.vector_info import (
    check_actions,
    generator_from_state,
    masked,
    restore,
    snapshot,
)
from dronenav_mj.maps import Cell, GridMap, mover_name
from dronenav_mj.sim import rules
from dronenav_mj.sim.airframe import get_airframe
from dronenav_mj.sim.batch_control import BatchQuadController
from dronenav_mj.sim.batch_flight import BatchFlight, CopyStates, Lanes
from dronenav_mj.sim.batch_scene import MAX_WORLDS, BatchScene, build_batch_scene
from dronenav_mj.sim.batch_slots import SimClock, SlotPool
from dronenav_mj.sim.control import ControlGains
from dronenav_mj.sim.rules import DISTURBANCES, PhysicsParams
from dronenav_mj.sim.scene import cell_centre, flight_altitude, voxel_boxes

DEFAULT_WORLDS_PER_MODEL = 4
"""mj_step's cost per drone grows with the worlds in a model (site transmissions are O(nu·nv)),
and a model is stepped until its last copy's action ends, its finished worlds parked but
stepped, so copies are spread over several models of at most this many worlds. With the ticks
compiled 4 is the fastest: B = 32 on one lane, CPU time, median of 4 rounds at load 8.3–8.9,
439k / 485k / 429k physics steps/s at 2 / 4 / 8 worlds a model."""
MIN_LANE_COPIES = 16
"""By default a second thread (lane) takes over only from this many copies a lane. With the ticks
compiled a lane's fixed cost is small, but B = 8 still flew faster on one lane than on two in
both measurements (scripts/bench_scale.py, medians of 5 rounds: 1.35x vs 1.13x a single env at
load 9.8, 1.30x vs 0.89x at load 3.5, where this machine gave the process one core)."""

STEP_KEYS: dict[str, Any] = {
    "is_success": np.bool_,
    "collision": np.bool_,
    "off_grid": np.bool_,
    "reward_outcome": np.float64,
    "reward_shaping": np.float64,
    "physics_steps": np.int64,
    "action_time": np.float64,
    "tracking_error": np.float64,
    "settled": np.bool_,
    "min_clearance": np.float64,
    "unstable": np.bool_,
    "collision_with": object,
    "slipped": np.bool_,
}
"""Info keys of a copy that stepped, and their dtypes."""


class QuadNavVectorEnv(NavVectorEnv):
    """B copies of QuadNavEnv in batch MuJoCo models, stepped together (see the module docstring)."""

    single_env_name = "QuadNavEnv"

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
        *,
        cell_size: float | None = PhysicsParams.cell_size,
        altitude: float | None = PhysicsParams.altitude,
        max_action_time: float = PhysicsParams.max_action_time,
        wind: float = PhysicsParams.wind,
        gust: float = PhysicsParams.gust,
        mass_jitter: float = PhysicsParams.mass_jitter,
        sensor_noise: float = PhysicsParams.sensor_noise,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        exclude_pairs: list[tuple[Cell, Cell]] | None = None,
        gains: ControlGains | None = None,
        airframe: str = PhysicsParams.airframe,
        physics_hz: int = PhysicsParams.physics_hz,
        control_hz: int = PhysicsParams.control_hz,
        drag_xy: float = PhysicsParams.drag_xy,
        drag_z: float = PhysicsParams.drag_z,
        ground_effect: bool = PhysicsParams.ground_effect,
        worlds_per_model: int = DEFAULT_WORLDS_PER_MODEL,
        threads: int | None = None,
        render_mode: str | None = None,
        slip: float = 0.0,
        allow_wait: bool = False,
        odometer: bool = False,
    ) -> None:
        self._check_count("num_envs", num_envs)
        self._check_count("worlds_per_model", worlds_per_model, MAX_WORLDS)
        self._init_mode(render_mode, autoreset_mode)
        self.params = p = PhysicsParams.of(locals())
        for name in DISTURBANCES:
            setattr(self, name, getattr(p, name))
        check_gains(gains)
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
        b = self.num_envs

        if threads is None:  # a lane per CPU, but no lane with fewer than MIN_LANE_COPIES copies
            cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
            threads = max(1, min(cpus, b // MIN_LANE_COPIES))
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        # the copies are spread evenly over the fewest models of at most worlds_per_model worlds,
        # and over at least one model per thread
        n_models = max(-(-b // int(worlds_per_model)), min(int(threads), b))
        self.worlds_per_model = k = -(-b // n_models)
        self.threads = min(int(threads), n_models)
        cfg, self.substeps = p.scene_config()
        self.airframe = cfg.airframe
        self.physics_hz, self.control_hz = int(physics_hz), int(control_hz)
        self.scene: BatchScene = build_batch_scene(self.grid, k, cfg)
        self.cell_size = cfg.cell_size
        self.altitude = cfg.altitude
        model = self.scene.model
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self._models = [self.scene.model] + [copy.deepcopy(model) for _ in range(n_models - 1)]
        self.control_dt = self.substeps * model.opt.timestep
        self.max_ticks = rules.max_ticks(p, self.control_dt)
        single = self.scene.single
        self._mover_geoms = frozenset(
            single.model.geom(mover_name(i)).id for i in range(len(self.grid.movers))
        )
        frame = get_airframe(cfg.airframe)
        self.controller = BatchQuadController(
            single.model, single.drone_body, gains or frame.gains, self.control_dt
        )
        self._hover_qpos = single.hover_qpos.copy()
        park = self._hover_qpos.copy()
        park[:3] = (
            *cell_centre(self.grid.start, self.cell_size),
            flight_altitude(self.grid.start, cfg),
        )
        # one lane (a pool of models flown by one thread) per thread, the models dealt evenly
        cuts = [round(i * n_models / self.threads) for i in range(self.threads + 1)]
        self._pools = [
            SlotPool(self.scene, self._models[lo:hi], park, self.substeps)
            for lo, hi in zip(cuts[:-1], cuts[1:])
        ]
        self._pool = self._pools[0]
        self._layers = single.layers
        pillars: rules.Pillars | rules.Boxes = rules.Pillars(
            {c: cell_centre(c, self.cell_size) for c in single.pillar_cells.values()},
            cfg.pillar_radius,  # type: ignore[arg-type]
        )
        if self._layers is not None:
            pillars = rules.Boxes(voxel_boxes(self.grid, cfg))
        flights = [
            BatchFlight(
                pool,
                self.controller,
                p,
                self.grid,
                self.cell_size,
                self.control_dt,
                self.max_ticks,
                frame.rotor_radius,
                pillars,
            )
            for pool in self._pools
        ]
        self._flight = Lanes(flights)
        self._mass0, self._inertia0 = self._pool.mass0, self._pool.inertia0
        self._sim_time = SimClock(float(model.opt.timestep))

        # per-copy state between steps
        self._qpos = np.tile(park, (b, 1))
        self._qvel = np.zeros((b, 6))
        self._warm = np.zeros((b, 6))
        self._integral = np.zeros((b, 3))
        self._estimate = np.zeros((b, 3))
        """Each copy's position estimate (sim.estimate) at its last controller tick."""
        self._wind = np.zeros((b, 2))
        self._gust = np.zeros((b, 2))
        self._mass = np.full(b, self._mass0)
        self._inertia = np.tile(self._inertia0, (b, 1))
        self._physics_steps = np.zeros(b, dtype=np.int64)
        self._steps = np.zeros(b, dtype=np.int64)
        self._cells: list[Cell] = [self.grid.start] * b
        self._goals: list[Cell] = [self.grid.goal] * b
        self._fresh: list[tuple[int, int] | None] = [None] * b
        """Contact (single-scene geom ids) at a copy's reset pose, seen by its first tick."""
        self._rngs: list[np.random.Generator | None] = [None] * b
        self._distance: np.ndarray | None = np.zeros(b) if odometer else None

    # ------------------------------------------------------------ public state

    _STATE_ARRAYS = (
        "_qpos", "_qvel", "_warm", "_integral", "_estimate", "_wind", "_gust", "_mass", "_inertia",
        "_physics_steps", "_steps", "_needs_reset",
    )  # fmt: skip

    def state_dict(self) -> dict[str, Any]:
        """The copies' state between two steps, with every RNG (resume checkpoints).

        Between steps the MuJoCo slots hold nothing of their own: each step loads them from
        these arrays.
        """
        state = snapshot(self, self._STATE_ARRAYS, ("_was_reset",))
        state["cells"] = [list(c) for c in self._cells]
        state["goals"] = [list(c) for c in self._goals]
        state["fresh"] = [None if f is None else list(f) for f in self._fresh]
        state["copy_rngs"] = [None if r is None else r.bit_generator.state for r in self._rngs]
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from state_dict() of an env built with the same arguments."""
        restore(self, state, self._STATE_ARRAYS, ("_was_reset",))
        try:
            lists = [state[k] for k in ("cells", "goals", "fresh", "copy_rngs")]
        except KeyError as exc:
            raise ValueError(f"not a QuadNavVectorEnv state ({exc!r})") from None
        if any(len(v) != self.num_envs for v in lists):
            raise ValueError(f"state is for another number of copies than {self.num_envs}")
        cells, goals, fresh, rngs = lists
        self._cells = [(int(x), int(y)) for x, y in cells]
        self._goals = [(int(x), int(y)) for x, y in goals]
        self._fresh = [None if f is None else (int(f[0]), int(f[1])) for f in fresh]
        self._rngs = [None if s is None else generator_from_state(s) for s in rngs]

    @property
    def cells(self) -> np.ndarray:
        """Current cell (x, y) of every copy, shape (B, 2)."""
        return np.array(self._cells, dtype=np.int64).reshape(self.num_envs, self.grid.dims)

    @property
    def goals(self) -> np.ndarray:
        """Current episode goal (x, y) of every copy, shape (B, 2)."""
        return np.array(self._goals, dtype=np.int64).reshape(self.num_envs, self.grid.dims)

    @property
    def distance_flown(self) -> np.ndarray:
        """Horizontal distance (m) every copy has flown since its reset, shape (B,) (a copy;
        needs odometer=True)."""
        if self._distance is None:
            raise RuntimeError("distance_flown needs QuadNavVectorEnv(..., odometer=True)")
        return self._distance.copy()

    @property
    def positions(self) -> np.ndarray:
        """Drone position (x, y, z) of every copy at the end of its last action, shape (B, 3)."""
        return self._qpos[:, :3].copy()

    @property
    def qpos(self) -> np.ndarray:
        """Free-joint qpos of every copy's drone, shape (B, 7) (a copy)."""
        return self._qpos.copy()

    @property
    def batch_models(self) -> list[tuple[mujoco.MjModel, mujoco.MjData]]:
        """The batch models and their data, `worlds_per_model` drones each (for benchmarks)."""
        return [(slots.model, slots.data) for pool in self._pools for slots in pool.slots]

    # ------------------------------------------------------------ reset

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all copies, or those of `options["reset_mask"]`; `start`/`goal` override pairs."""
        b = self.num_envs
        idx, options = self._reset_selection(options)
        seeds = self._copy_seeds(seed)
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
        per_copy = {key: self._option_xy(options, key) for key in ("start", "goal")}
        for i in idx.tolist():
            if seeds is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(None if seeds is None else seeds[i])[0]
        obs = np.zeros((b, *self.single_observation_space.shape), dtype=np.float32)
        opts = [
            {key: (int(xy[i, 0]), int(xy[i, 1])) for key, xy in per_copy.items() if xy is not None}
            for i in idx.tolist()
        ]
        obs[idx] = self._reset_copies(idx, opts)
        self._needs_reset[idx] = False
        self._was_reset = True
        is_reset = np.zeros(b, dtype=bool)
        is_reset[idx] = True
        return obs, self._reset_info(is_reset)

    def _reset_copies(self, idx: np.ndarray, options: list[dict]) -> np.ndarray:
        """New episodes for copies `idx`, each drawing from its own generator as QuadNavEnv does."""
        rows = []
        for i, opts in zip(idx.tolist(), options, strict=True):
            rng = self._rngs[i]
            assert rng is not None
            cell, goal = self.task.sample_pair(rng, opts)
            self._cells[i], self._goals[i] = cell, goal
            self._steps[i] = 0
            self._physics_steps[i] = 0
            if self._distance is not None:
                self._distance[i] = 0.0
            draws = rules.draw_episode(rng, self.params)
            if draws.mass_scale is not None:
                self._mass[i] = self._mass0 * draws.mass_scale
                self._inertia[i] = self._inertia0 * draws.inertia_scale
            if draws.wind_xy is not None:
                self._wind[i] = draws.wind_xy
            if draws.gust_xy is not None:
                self._gust[i] = draws.gust_xy
            # hover at the cell centre, everything else zero
            q = self._hover_qpos.copy()
            q[:3] = (
                *cell_centre(cell, self.cell_size),
                flight_altitude(cell, self.scene.single.config),
            )
            self._qpos[i] = q
            self._qvel[i] = 0.0
            self._warm[i] = 0.0
            self._integral[i] = 0.0
            pos = rules.measure(rng, self.sensor_noise, q[:3].tolist())
            self._estimate[i] = pos
            rows.append(self._observe(i, cell, pos))
        movers = self._flight.mover_xy(0) if self.grid.movers else None  # every copy at step 0
        for i, pair in zip(idx.tolist(), self._pool.probe(self._qpos[idx], movers), strict=True):
            self._fresh[i] = pair
        return np.array(rows, dtype=np.float32).reshape(len(rows), -1)

    # ------------------------------------------------------------ step

    def step(
        self, actions: Any, *, active: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One grid action per copy, flown together; finished copies reset per `autoreset_mode`.
        `active` (DISABLED autoreset only): the copies that fly, a boolean mask."""
        b = self.num_envs
        mode = self.autoreset_mode
        if active is not None:
            active = self._active_mask(active)
            self._check_steppable(~active)
        else:
            self._check_steppable()
        a = check_actions(actions, self.num_envs, self.task.n_actions)
        obs = np.zeros((b, *self.single_observation_space.shape), dtype=np.float32)
        reward = np.zeros(b)
        terminated = np.zeros(b, dtype=bool)
        truncated = np.zeros(b, dtype=bool)
        values = {key: np.zeros(b, dtype=dtype) for key, dtype in STEP_KEYS.items()}
        values["collision_with"][:] = None
        every = self._empty_every()
        resetting = self._needs_reset.copy() if mode == AutoresetMode.NEXT_STEP else None
        if resetting is not None and resetting.any():
            idx = np.flatnonzero(resetting)
            obs[idx] = self._reset_copies(idx, [{} for _ in idx])
            self._fill_reset_every(every, idx)
        stepped = ~resetting if resetting is not None else np.ones(b, dtype=bool)
        if active is not None:
            stepped = active
        fly = np.flatnonzero(stepped)
        if fly.size:
            outputs = (obs, reward, terminated, truncated, values, every)
            self._step_copies(fly, a[fly], *outputs)
        if mode == AutoresetMode.SAME_STEP:
            done = terminated | truncated
            if done.any():
                info = self._same_step_reset(obs, values, every, done)
                self._needs_reset[:] = False
                return obs, reward, terminated, truncated, info
        info: dict[str, Any] = masked(values, stepped)
        info.update(masked(every, np.ones(b, dtype=bool) if active is None else active))
        if resetting is not None and resetting.any():
            info["goal"], info["_goal"] = self._goal_info(resetting)
        if active is None:
            self._needs_reset = terminated | truncated
        else:
            self._needs_reset[active] = (terminated | truncated)[active]
        return obs, reward, terminated, truncated, info

    def _active_mask(self, active: Any) -> np.ndarray:
        """`active` as a (B,) boolean mask, or a one-line ValueError."""
        if self.autoreset_mode != AutoresetMode.DISABLED:
            raise ValueError("step(active=...) needs autoreset_mode=DISABLED")
        mask = np.asarray(active)
        if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(
                f"active must be a boolean array of shape ({self.num_envs},), "
                f"got {mask.dtype} {mask.shape}"
            )
        return mask.copy()

    def _step_copies(
        self,
        fly: np.ndarray,
        actions: np.ndarray,
        obs: np.ndarray,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        values: dict[str, np.ndarray],
        every: dict[str, np.ndarray],
    ) -> None:
        """Fly copies `fly`, then write their MDP steps (QuadNavEnv.step's, copy by copy) out."""
        n = fly.size
        target = np.empty((n, 3))
        hold = np.zeros(n, dtype=bool)
        befores: list[Cell] = []
        targets: list[Cell] = []
        slips: list[bool] = []
        for j, (i, act) in enumerate(zip(fly.tolist(), actions.tolist(), strict=True)):
            before = self._cells[i]
            # the slip is the step's first draw from the copy's generator, as in QuadNavEnv
            act, slipped = self.task.executed_action(act, self._rngs[i])  # type: ignore[arg-type]
            slips.append(slipped)
            cell, hold[j] = rules.flight_target(before, act, self.grid)
            targets.append(cell)
            target[j] = (
                *cell_centre(cell, self.cell_size),
                flight_altitude(cell, self.scene.single.config),
            )
            befores.append(before)
        # a guess of each flight's length for dealing the copies over the lanes: a refused
        # move holds for the whole time, a flight into a pillar ends at it, others settle
        length = 2 * hold + np.array([c not in self.grid.obstacles for c in targets])
        states = CopyStates(*(getattr(self, "_" + name) for name in CopyStates._fields))
        rngs: list[np.random.Generator] = self._rngs  # type: ignore[assignment]
        flights = self._flight.fly(states, fly, target, hold, befores, rngs, self._fresh, length)
        self._physics_steps[fly] += [f.ticks * self.substeps for f in flights]
        sim_time = self._sim_time(self._physics_steps[fly])
        cfg, single = self.task.reward, self.scene.single
        rows, afters = [], []
        for j, (i, done) in enumerate(zip(fly.tolist(), flights, strict=True)):
            before, goal = befores[j], self._goals[i]
            outcome, after = rules.flight_outcome(
                done,
                before,
                targets[j],
                goal,
                bool(hold[j]),
                single.pillar_cells,
                self._mover_geoms,
                self.cell_size,
                self.grid.size,
                self._layers,
                single.block_cells,
            )
            r, term, step_info = mdp.step_reward_and_info(
                cfg, outcome, before, after, goal, slips[j]
            )
            if outcome != mdp.COLLISION and not done.unstable:
                self._cells[i] = after
            self._steps[i] += 1
            timeout = not term and self._steps[i] >= self.max_episode_steps
            reward[i], terminated[i], truncated[i] = r, term, timeout or done.unstable
            measured = rules.reported_position(
                done, outcome, after, self.grid.obstacles, self._mover_geoms
            )
            obs[i] = self._observe(i, after, measured)
            rows.append(
                {
                    **step_info,
                    **rules.flight_info(done, self.substeps, self.control_dt, single.geom_name),
                }
            )
            afters.append(after)
        for key in STEP_KEYS:
            values[key][fly] = [row[key] for row in rows]
        every["cell"][fly] = afters
        every["distance"][fly] = [row["distance"] for row in rows]
        every["sim_time"][fly] = sim_time

    # ------------------------------------------------------------ observation and info

    def _observe(self, i: int, cell: Cell, measured: Any) -> np.ndarray:
        """Copy i's observation of a cell, position terms from the measured position if given."""
        step = int(self._steps[i])
        return rules.observe(
            self.task, cell, self._goals[i], step, measured, self.cell_size, self._layers
        )

    def _altitude_of(self, cell: Cell) -> float:
        """The altitude (m) a cell is flown at (its layer's on a 3D map)."""
        return flight_altitude(cell, self.scene.single.config)

    def _empty_every(self) -> dict[str, np.ndarray]:
        """Zeroed cell (B, 2) ((B, 3) on a 3D map), distance and sim_time arrays."""
        b = self.num_envs
        return {
            "cell": np.zeros((b, self.grid.dims), dtype=np.int64),
            "distance": np.zeros(b, dtype=np.int64),
            "sim_time": np.zeros(b),
        }

    def _fill_reset_every(self, every: dict[str, np.ndarray], idx: np.ndarray) -> None:
        """A reset copy's cell (its start), distance to its goal and sim_time (0)."""
        for i in idx.tolist():
            every["cell"][i] = self._cells[i]
            every["distance"][i] = mdp.manhattan(self._cells[i], self._goals[i])
            every["sim_time"][i] = 0.0

    def _goal_info(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Goals (B, 2) of the copies in `mask` (zero elsewhere) and the mask."""
        goal = np.zeros((self.num_envs, self.grid.dims), dtype=np.int64)
        for i in np.flatnonzero(mask).tolist():
            goal[i] = self._goals[i]
        return goal, mask.copy()

    def _reset_info(self, mask: np.ndarray) -> dict[str, Any]:
        """Reset info: cell (the start), goal, distance and sim_time of the copies in `mask`."""
        every = self._empty_every()
        self._fill_reset_every(every, np.flatnonzero(mask))
        info = masked(every, mask)
        info["goal"], info["_goal"] = self._goal_info(mask)
        return info

    def _same_step_reset(
        self,
        obs: np.ndarray,
        values: dict[str, np.ndarray],
        every: dict[str, np.ndarray],
        done: np.ndarray,
    ) -> dict[str, Any]:
        """SAME_STEP: final_obs/final_info of the finished copies, which are reset into `obs`."""
        idx = np.flatnonzero(done)
        info: dict[str, Any] = {
            **self._final_obs(obs, done),
            "final_info": masked({**values, **every}, done),
            "_final_info": done.copy(),
        }
        obs[idx] = self._reset_copies(idx, [{} for _ in idx])
        self._fill_reset_every(every, idx)
        if idx.size < self.num_envs:
            info.update(masked(values, ~done))
        info.update(masked(every, np.ones(self.num_envs, dtype=bool)))
        info["goal"], info["_goal"] = self._goal_info(done)
        return info

    def close_extras(self, **kwargs: Any) -> None:
        """Stop the stepping threads."""
        self._flight.close()

    def _repr_extra(self) -> str:
        return f", models={len(self._models)}x{self.worlds_per_model} worlds"
