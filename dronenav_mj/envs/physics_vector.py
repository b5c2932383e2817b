"""QuadNavVectorEnv: B copies of QuadNavEnv flown together, one mj_step for many drones.

Same MDP as QuadNavEnv (rewards, observations, info, time limit and start/goal all from
`dronenav_mj.mdp`), same physics: every copy's drone flies in its own world of a batch model
(`sim.batch_scene`: up to `worlds_per_model` collision-separated copies of the map in one MjModel,
at the single env's coordinates) under the vectorized controller of `sim.batch_control`, which
is the scalar law bit for bit. A copy reproduces a QuadNavEnv given the same actions exactly
(positions, observations, rewards, flags, cells, every info value), with disturbances too under
the seeding contract below. Only the drone state after a step that ends in a contact can differ
in the last bits (about 1e-15, from the contact solver), and no output of that step shows it.

**Stepping.** A vector step gives every copy its grid action at once and runs the 100 Hz loop:
one array pass of the controller for all flying drones, then `mj_step(..., nstep=5)` on each
batch model that holds one, the models split over `threads` threads (MuJoCo releases the GIL;
there are at least as many models as threads, so B = 8 on 2 cores is 2 models of 4 worlds). A copy's action ends, exactly as in QuadNavEnv, when it has settled,
touched something, tilted past 80° or reached `max_action_time`; from then on it must not fly, so
its state (qpos, qvel, warm start, controller integral, gust) is saved and it leaves the stepped
slots: the copies still flying are packed into the lowest slots (a slot is only a place to
simulate: all worlds are identical), and a batch model with no flying copy is not stepped at all.
The vector step returns when every copy's action has ended. A copy's state lives in arrays of
this env between steps and is loaded into a slot for each flight, so nothing a neighbour does
reaches it. Collisions are read per world: a contact of a copy's drone geom with anything (its
world's pillars or the floor; other worlds are masked off) ends its action; `collision_with` is
the single env's geom name.

**Physical failure** is per copy: a tilt beyond 80° or a bad state (NaN, infinite or beyond
1e10, MuJoCo's test) ends the copy's action as truncated with `info["unstable"]`, and a bad state
never reaches mj_step, because MuJoCo acts on a whole model: it resets all of it on a bad state
(disabled in the batch models) and zeroes every motor when one control is NaN. A MuJoCo warning
is charged to the copies of that model whose state went bad (to all its flying copies when none
did), which stop at the next tick. QuadNavEnv instead lets MuJoCo reset its drone and flies on to
the end of the action, so after such a failure only `physics_steps`, `action_time`, `sim_time` and
`tracking_error` can differ; reward, flags, observation and cell are the same.

**Autoreset** follows gymnasium 1.x as GridNavVectorEnv does: ``NEXT_STEP`` (default) resets a
finished copy on the next `step`, which ignores its action and returns its first observation with
reward 0; ``SAME_STEP`` resets it inside the finishing step and puts the last observation and step
info in ``info["final_obs"]`` / ``info["final_info"]``; ``DISABLED`` leaves it to
``reset(options={"reset_mask": ...})``. Info: one array per key with a boolean ``_key`` mask; the
step keys of QuadNavEnv (`is_success`, `collision`, `off_grid`, `reward_outcome`,
`reward_shaping`, `physics_steps`, `action_time`, `tracking_error`, `settled`, `min_clearance`,
`unstable`, `collision_with`) for copies that stepped, `cell` (int (B, 2)), `distance` and
`sim_time` for every copy, `goal` (int (B, 2)) for copies that were reset; `outcome` and
`TimeLimit.truncated` are left out, as in GridNavVectorEnv.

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
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dronenav_mj import mdp
from dronenav_mj.envs.physics import check_gains
from dronenav_mj.envs.vector_info import (
    check_actions,
    generator_from_state,
    masked,
    parse_autoreset_mode,
    restore,
    snapshot,
)
from dronenav_mj.maps import Cell, GridMap, mover_name
from dronenav_mj.sim import rules
from dronenav_mj.sim.airframe import get_airframe
from dronenav_mj.sim.batch_control import BatchQuadController
from dronenav_mj.sim.batch_scene import MAX_WORLDS, BatchScene, build_batch_scene
from dronenav_mj.sim.control import ControlGains
from dronenav_mj.sim.estimate import filter_gain
from dronenav_mj.sim.movers import MOVER_TIME, min_ticks, smoothstep
from dronenav_mj.sim.rules import DISTURBANCES, Flight, PhysicsParams
from dronenav_mj.sim.scene import cell_centre

DEFAULT_WORLDS_PER_MODEL = 8
"""mj_step's cost per drone grows with the worlds in a model (site transmissions are O(nu·nv)),
so copies are spread over several models of at most this many worlds (fastest at 4–8)."""
BAD_VALUE = 1e10
"""MuJoCo's mjMAXVAL: a state entry beyond it (or not finite) is a bad state."""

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


class _Slots:
    """One batch model and its data, with (worlds, ...) views of every world's drone state."""

    def __init__(self, model: mujoco.MjModel, worlds: int, movers: int = 0) -> None:
        self.model = model
        self.data = d = mujoco.MjData(model)
        k = worlds
        self.mocap = d.mocap_pos.reshape(k, movers, 3) if movers else None
        """Each world's mover positions (world, mover, xyz)."""
        self.qpos = d.qpos.reshape(k, 7)
        self.qvel = d.qvel.reshape(k, 6)
        self.warm = d.qacc_warmstart.reshape(k, 6)
        self.ctrl = d.ctrl.reshape(k, 4)
        self.xfrc = d.xfrc_applied[1 : k + 1]
        self.mass = model.body_mass[1 : k + 1]
        self.inertia = model.body_inertia[1 : k + 1]
        self.warnings = d.warning.number
        self.warned = self.warnings.tobytes()


class QuadNavVectorEnv(VectorEnv):
    """B copies of QuadNavEnv in batch MuJoCo models, stepped together (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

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
    ) -> None:
        for name, value, upper in (
            ("num_envs", num_envs, None),
            ("worlds_per_model", worlds_per_model, MAX_WORLDS),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
            if upper is not None and value > upper:
                raise ValueError(f"{name} must be at most {upper}, got {value!r}")
        if render_mode is not None:
            raise ValueError("QuadNavVectorEnv does not render; use QuadNavEnv for frames")
        self.autoreset_mode = parse_autoreset_mode(autoreset_mode)
        self.params = p = PhysicsParams(
            wind,
            gust,
            mass_jitter,
            sensor_noise,
            max_action_time,
            cell_size,
            altitude,
            airframe,
            physics_hz,
            control_hz,
            drag_xy,
            drag_z,
            ground_effect,
        )
        for name in DISTURBANCES:
            setattr(self, name, getattr(p, name))
        check_gains(gains)
        self.task = mdp.NavTask(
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
        self.grid = self.task.grid
        self.num_envs = b = int(num_envs)
        self.obs_mode = obs_mode
        self.max_episode_steps = self.task.max_episode_steps
        self.render_mode = None
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.single_action_space = self.task.action_space
        self.action_space = batch_space(self.single_action_space, b)
        self.single_observation_space = self.task.observation_space
        self.observation_space = batch_space(self.single_observation_space, b)

        if threads is None:
            threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        # the copies are spread evenly over the fewest models of at most worlds_per_model worlds,
        # and over at least one model per thread
        n_models = max(-(-b // int(worlds_per_model)), min(int(threads), b))
        self.worlds_per_model = k = -(-b // n_models)
        self.threads = min(int(threads), n_models)
        self._pool = ThreadPoolExecutor(self.threads - 1) if self.threads > 1 else None
        """Worker threads stepping models beside the main thread (mj_step releases the GIL)."""
        cfg, self.substeps = p.scene_config()
        self.airframe = cfg.airframe
        self._rotor_radius = get_airframe(cfg.airframe).rotor_radius
        self.physics_hz, self.control_hz = int(physics_hz), int(control_hz)
        self.scene: BatchScene = build_batch_scene(self.grid, k, cfg)
        self.cell_size = cfg.cell_size
        self.altitude = cfg.altitude
        model = self.scene.model
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self._models = [self.scene.model] + [copy.deepcopy(model) for _ in range(n_models - 1)]
        self._slots = [_Slots(m, k, self.scene.movers) for m in self._models]
        self.control_dt = self.substeps * model.opt.timestep
        self.max_ticks = rules.max_ticks(p, self.control_dt)
        self._min_ticks = min_ticks(self.grid, self.max_action_time, self.control_dt)
        self._mover_geoms = frozenset(
            self.scene.single.model.geom(mover_name(i)).id for i in range(len(self.grid.movers))
        )
        self._filter_gain = filter_gain(self.sensor_noise, self.control_dt)
        self._half_dt = 0.5 * self.control_dt
        single = self.scene.single
        self.controller = BatchQuadController(
            single.model,
            single.drone_body,
            gains or get_airframe(cfg.airframe).gains,
            self.control_dt,
        )
        self._mass0 = float(single.model.body_mass[single.drone_body])
        self._inertia0 = single.model.body_inertia[single.drone_body].copy()
        self._hover_qpos = single.hover_qpos.copy()
        self._hover_ctrl = single.hover_ctrl.copy()
        park = self._hover_qpos.copy()
        park[:3] = (*cell_centre(self.grid.start, self.cell_size), self.altitude)
        self._park_qpos = park
        self._pillars = rules.Pillars(
            {c: cell_centre(c, self.cell_size) for c in single.pillar_cells.values()},
            cfg.pillar_radius,  # type: ignore[arg-type]
        )
        s = self._slots[0].qpos.shape[0] * n_models
        self._qbuf = np.empty((s, 7))
        self._vbuf = np.empty((s, 6))
        self._times = np.zeros(1)
        """sim_time after n physics steps since reset: MuJoCo's repeated `time += timestep`."""

        # per-copy state between steps
        self._qpos = np.tile(self._park_qpos, (b, 1))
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
        self._flying = np.zeros(0, dtype=np.intp)
        self._needs_reset = np.zeros(b, dtype=bool)
        self._was_reset = False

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
        return np.array(self._cells, dtype=np.int64).reshape(self.num_envs, 2)

    @property
    def goals(self) -> np.ndarray:
        """Current episode goal (x, y) of every copy, shape (B, 2)."""
        return np.array(self._goals, dtype=np.int64).reshape(self.num_envs, 2)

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
        return [(slots.model, slots.data) for slots in self._slots]

    @property
    def obs_scale(self) -> np.ndarray:
        """Factors turning observations into the integer cell features (tabular keys)."""
        return self.task.obs_scale

    # ------------------------------------------------------------ reset

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all copies, or those of `options["reset_mask"]`; `start`/`goal` override pairs."""
        b = self.num_envs
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        unknown = set(options) - {"start", "goal"}
        if unknown:
            raise ValueError(
                f"unknown reset option {sorted(unknown)[0]!r} (known: start, goal, reset_mask)"
            )
        if mask is None:
            idx = np.arange(b)
        else:
            mask = np.asarray(mask)
            if mask.shape != (b,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a bool array of shape ({b},)")
            idx = np.flatnonzero(mask)
            if idx.size == 0:
                raise ValueError("reset_mask must select at least one copy")
        seeds = self._copy_seeds(seed)
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
        per_copy = {key: self._option_cells(options, key) for key in ("start", "goal")}
        for i in idx.tolist():
            if seeds is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(None if seeds is None else seeds[i])[0]
        obs = np.zeros((b, *self.single_observation_space.shape), dtype=np.float32)
        opts = [
            {key: cells[i] for key, cells in per_copy.items() if cells is not None}
            for i in idx.tolist()
        ]
        obs[idx] = self._reset_copies(idx, opts)
        self._needs_reset[idx] = False
        self._was_reset = True
        is_reset = np.zeros(b, dtype=bool)
        is_reset[idx] = True
        return obs, self._reset_info(is_reset)

    def _copy_seeds(self, seed: Any) -> list[int | None] | None:
        """Per-copy seeds (seed + i for an int seed), or None when no seed was given."""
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

    def _option_cells(self, options: dict, key: str) -> list[Cell] | None:
        """A start/goal option as one cell per copy (None if absent)."""
        if key not in options:
            return None
        value = np.asarray(options[key])
        b = self.num_envs
        if value.dtype.kind not in "iu" or value.shape not in ((2,), (b, 2)):
            raise ValueError(
                f"reset option {key!r} must be an integer (x, y) or an array of shape ({b}, 2), "
                f"got {options[key]!r}"
            )
        return [(int(x), int(y)) for x, y in np.broadcast_to(value, (b, 2))]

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
            q[:3] = (*cell_centre(cell, self.cell_size), self.altitude)
            self._qpos[i] = q
            self._qvel[i] = 0.0
            self._warm[i] = 0.0
            self._integral[i] = 0.0
            pos = rules.measure(rng, self.sensor_noise, q[:3].tolist())
            self._estimate[i] = pos
            rows.append(self._observe(i, cell, pos))
        self._probe_contacts(idx)
        return np.array(rows, dtype=np.float32).reshape(len(rows), -1)

    def _probe_contacts(self, idx: np.ndarray) -> None:
        """The contacts of the copies' reset poses (mj_forward in a scratch slot of model 0)."""
        slots = self._slots[0]
        k = slots.qpos.shape[0]
        for lo in range(0, idx.size, k):
            group = idx[lo : lo + k]
            m = group.size
            slots.qpos[:m] = self._qpos[group]
            slots.qpos[m:] = self._park_qpos
            slots.qvel[:] = 0.0
            if slots.mocap is not None:  # every copy starts at step 0
                slots.mocap[:, :, :2] = self._mover_xy(0)
            mujoco.mj_forward(slots.model, slots.data)
            found = self._contacts(slots, m)
            for j, i in enumerate(group.tolist()):
                self._fresh[i] = found.get(j)

    # ------------------------------------------------------------ step

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One grid action per copy, flown together; finished copies reset per `autoreset_mode`."""
        if not self._was_reset:
            raise RuntimeError("call reset() before step()")
        a = check_actions(actions, self.num_envs, self.task.n_actions)
        b = self.num_envs
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._needs_reset.any():
            i = int(np.argmax(self._needs_reset))
            raise RuntimeError(
                f"copy {i} finished its episode: reset it with options={{'reset_mask': ...}} "
                "before stepping it (autoreset_mode=DISABLED)"
            )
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
        info.update(masked(every, np.ones(b, dtype=bool)))
        if resetting is not None and resetting.any():
            info["goal"], info["_goal"] = self._goal_info(resetting)
        self._needs_reset = terminated | truncated
        return obs, reward, terminated, truncated, info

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
            target[j] = (*cell_centre(cell, self.cell_size), self.altitude)
            befores.append(before)
        flight = self._fly(fly, target, hold)
        self._physics_steps[fly] += flight["ticks"] * self.substeps
        sim_time = self._sim_time(self._physics_steps[fly])
        cfg, single = self.task.reward, self.scene.single
        for j, i in enumerate(fly.tolist()):
            before, goal = befores[j], self._goals[i]
            ticks, other = int(flight["ticks"][j]), int(flight["other"][j])
            xy = flight["xy"][j, : ticks + 1]
            pos = tuple(flight["pos"][j].tolist())
            done = Flight(
                ticks=ticks,
                settled=bool(flight["settled"][j]),
                other=other if other >= 0 else None,
                unstable=bool(flight["unstable"][j]),
                position=pos,  # type: ignore[arg-type]
                measured=tuple(flight["measured"][j].tolist()),  # type: ignore[arg-type]
                tracking_error=rules.tracking_error(target[j].tolist(), pos),
                min_clearance=self._pillars.clearance(before, xy[:, 0], xy[:, 1]),
            )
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
            row = {
                **step_info,
                **rules.flight_info(done, self.substeps, self.control_dt, single.geom_name),
            }
            for key in STEP_KEYS:
                values[key][i] = row[key]
            every["cell"][i] = after
            every["distance"][i] = step_info["distance"]
            every["sim_time"][i] = sim_time[j]

    # ------------------------------------------------------------ the batched flight

    def _fly(self, copies: np.ndarray, target: np.ndarray, hold: np.ndarray) -> dict:
        """Run the 100 Hz loop for `copies` until each has settled (unless holding), touched,
        tilted or reached the time cap; per-copy results in the order of `copies`."""
        n0 = copies.size
        t_max = self.max_ticks
        k = self.worlds_per_model
        # each copy's draws from its own generator, in rules.draw_flight's order
        draws = [
            rules.draw_flight(self._rngs[i], self.params, self.control_dt, t_max)  # type: ignore[arg-type]
            for i in copies.tolist()
        ]
        noise = gusts = None
        if self.sensor_noise:
            noise = np.array([d[0] for d in draws]).reshape(n0, t_max + 1, 3)
        if self.gust:
            gusts = np.array([d[1] for d in draws]).reshape(n0, t_max, 2)
        # working arrays indexed by slot; slot p flies copy copies[orig[p]]
        work = {
            "orig": np.arange(n0),
            "target": target.copy(),
            "hold": hold.copy(),
            "integral": self._integral[copies],
            "wind": self._wind[copies],
            "gust": self._gust[copies],
        }
        if noise is not None:
            work["noise"] = noise
            work["estimate"] = self._estimate[copies]
            work["last_v"] = np.zeros((n0, 3))
        if gusts is not None:
            work["gusts"] = gusts
        work["xy"] = np.zeros((n0, t_max + 1, 2))  # path of each slot's drone, for min_clearance
        if self.grid.movers:  # each copy's movers go from their step-t to their step-t+1 cells
            steps = self._steps[copies].tolist()
            work["mover_from"] = np.array([self._mover_xy(t) for t in steps])
            work["mover_to"] = np.array([self._mover_xy(t + 1) for t in steps])
        out = {
            "ticks": np.zeros(n0, dtype=np.int64),
            "settled": np.zeros(n0, dtype=bool),
            "unstable": np.zeros(n0, dtype=bool),
            "other": np.full(n0, -1, dtype=np.intp),
            "pos": np.zeros((n0, 3)),
            "measured": np.zeros((n0, 3)),
            "xy": np.zeros((n0, t_max + 1, 2)),
        }
        fresh = {j: self._fresh[i] for j, i in enumerate(copies.tolist()) if self._fresh[i]}
        for i in copies.tolist():
            self._fresh[i] = None
        self._flying = copies
        self._load(copies)
        # a bad state or a model warning stops a copy as unstable before it is stepped again
        broken = _bad_rows(self._qpos[copies], self._qvel[copies])
        settle_p2, settle_v2 = rules.SETTLE_POSITION**2, rules.SETTLE_SPEED**2
        tilt_limit = rules.TILT_LIMIT
        decay = rules.gust_decay(self.control_dt)
        controller = self.controller
        min_ticks = self._min_ticks
        n = n0
        tick = 0
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            while True:
                q, v = self._gather(n)
                m = self._measure(q, v, work, tick)
                work["xy"][:n, tick] = q[:, :2]
                hits = fresh if tick == 0 else self._all_contacts(n)
                # squared norms summed left to right, as QuadNavEnv's `ex * ex + ey * ey + ...`
                qx, qy = q[:, 4], q[:, 5]
                tilted = qx * qx
                tilted += qy * qy
                tilted = tilted > tilt_limit
                e = work["target"][:n] - m
                e *= e
                e2 = e[:, 0] + e[:, 1]
                e2 += e[:, 2]
                v2 = v[:, 0] * v[:, 0]
                v2 += v[:, 1] * v[:, 1]
                v2 += v[:, 2] * v[:, 2]
                settled = (e2 < settle_p2) & (v2 < settle_v2)
                done = tilted | broken[:n] | (settled & ~work["hold"][:n] & (tick >= min_ticks))
                touched = np.zeros(n, dtype=bool)
                if hits:  # a contact ends the action before the tilt test, as in QuadNavEnv
                    touched[list(hits)] = True
                    tilted &= ~touched
                    done |= touched
                if tick == t_max:
                    done[:] = True
                if done.any():
                    settled &= ~(touched | tilted)
                    self._finish(done, tick, q, v, m, settled, tilted | broken[:n], hits, work, out)
                    n = int(n - done.sum())
                    if n == 0:
                        break
                    self._compact(done, work, broken)
                    q, v = self._gather(n)
                    m = work["estimate"][:n] if "noise" in work else q[:, :3]
                forces = controller.command(m, q, v, work["target"][:n], work["integral"][:n])
                if gusts is not None:
                    g = work["gust"][:n]
                    g *= decay
                    g += work["gusts"][:n, tick]
                force = self._external_force(q, v, forces, work, n, gusts is not None)
                used = -(-n // k)
                if "mover_from" in work:  # MoverTrack.move's positions, copy by copy
                    s = smoothstep((tick + 1) * self.control_dt / MOVER_TIME)
                    a, b = work["mover_from"][:n], work["mover_to"][:n]
                    movers = a + s * (b - a)
                for c, lo in enumerate(range(0, n, k)):
                    slots, hi = self._slots[c], min(n, lo + k)
                    slots.ctrl[: hi - lo] = forces[:, lo:hi].T
                    if "mover_from" in work:
                        slots.mocap[: hi - lo, :, :2] = movers[lo:hi]
                    if force is not None:
                        slots.xfrc[: hi - lo, : force.shape[1]] = force[lo:hi]
                self._step_models(used)
                for c, lo in enumerate(range(0, n, k)):
                    slots, hi = self._slots[c], min(n, lo + k)
                    warnings = slots.warnings.tobytes()
                    if warnings != slots.warned:  # a warning: charge the copies that went bad
                        slots.warned = warnings
                        bad = _bad_rows(slots.qpos[: hi - lo], slots.qvel[: hi - lo])
                        broken[lo:hi] |= bad if bad.any() else True
                tick += 1
        return out

    def _step_models(self, used: int) -> None:
        """One controller tick of physics on models 0..used-1, split over the threads."""
        slots, substeps = self._slots[:used], self.substeps
        share = -(-used // self.threads)
        if self._pool is None or used <= share:
            _step_all(slots, substeps)
            return
        futures = [
            self._pool.submit(_step_all, slots[lo : lo + share], substeps)
            for lo in range(share, used, share)
        ]
        _step_all(slots[:share], substeps)
        for future in futures:
            future.result()

    def _external_force(
        self, q: np.ndarray, v: np.ndarray, forces: np.ndarray, work: dict, n: int, gusty: bool
    ) -> np.ndarray | None:
        """Wind, gust, body drag and ground effect on slots 0..n-1 as QuadNavEnv._fly computes
        them: (n, 2), or (n, 3) with drag or ground effect; None when nothing changes."""
        drag_xy, drag_dz = self.drag_xy, self.drag_z - self.drag_xy
        if not (drag_xy or drag_dz or self.ground_effect):
            return work["wind"][:n] + work["gust"][:n] if gusty else None
        qw, qx, qy, qz = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        b3 = np.empty((n, 3))
        b3[:, 0] = 2.0 * (qx * qz + qw * qy)
        b3[:, 1] = 2.0 * (qy * qz - qw * qx)
        b3[:, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)
        lin = v[:, :3]
        along = b3[:, 0] * lin[:, 0] + b3[:, 1] * lin[:, 1] + b3[:, 2] * lin[:, 2]
        along *= drag_dz
        drag = drag_xy * lin + along[:, None] * b3
        force = np.empty((n, 3))
        force[:, :2] = work["wind"][:n] + work["gust"][:n]
        force[:, 2] = 0.0
        force -= drag
        if self.ground_effect:  # ground_effect_gain of the hub height, on the thrust along b3
            r = self._rotor_radius
            height = np.maximum(q[:, 2], r)
            ratio = r / (4.0 * height)
            ratio *= ratio
            extra = 1.0 / (1.0 - ratio) - 1.0
            thrust = forces[0] + forces[1]
            thrust += forces[2]
            thrust += forces[3]
            extra *= thrust
            force += extra[:, None] * b3
        return force

    def _measure(self, q: np.ndarray, v: np.ndarray, work: dict, tick: int) -> np.ndarray:
        """Positions the controller and the observation see: the estimate of `sim.estimate`
        (QuadNavEnv._fly's operations in its order), the true position without sensor noise."""
        if "noise" not in work:
            return q[:, :3]
        n = q.shape[0]
        est, last_v = work["estimate"][:n], work["last_v"][:n]
        if tick:
            step = v[:, :3] + last_v
            step *= self._half_dt
            est += step
        fix = q[:, :3] + work["noise"][:n, tick]
        fix -= est
        fix *= self._filter_gain
        est += fix
        last_v[:] = v[:, :3]
        return est

    def _load(self, copies: np.ndarray) -> None:
        """Copies' saved states into slots 0..n-1; the rest of the stepped models parked."""
        k = self.worlds_per_model
        n = copies.size
        force = self._wind[copies] + self._gust[copies]
        for c, lo in enumerate(range(0, -(-n // k) * k, k)):
            slots, sel = self._slots[c], copies[lo : lo + k]
            m = sel.size
            slots.qpos[:m] = self._qpos[sel]
            slots.qvel[:m] = self._qvel[sel]
            slots.warm[:m] = self._warm[sel]
            slots.xfrc[:m] = 0.0
            slots.xfrc[:m, :2] = force[lo : lo + m]
            if self.mass_jitter:
                slots.mass[:m] = self._mass[sel]
                slots.inertia[:m] = self._inertia[sel]
            self._park(slots, m)
            slots.warned = slots.warnings.tobytes()

    def _park(self, slots: _Slots, start: int) -> None:
        """Slots `start`.. of a model hover, unmoving, at the start cell (never read)."""
        slots.qpos[start:] = self._park_qpos
        slots.qvel[start:] = 0.0
        slots.warm[start:] = 0.0
        slots.ctrl[start:] = self._hover_ctrl
        slots.xfrc[start:] = 0.0
        slots.mass[start:] = self._mass0
        slots.inertia[start:] = self._inertia0

    def _gather(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """qpos (n, 7) and qvel (n, 6) of slots 0..n-1 (views when one model holds them all)."""
        k = self.worlds_per_model
        if n <= k:
            return self._slots[0].qpos[:n], self._slots[0].qvel[:n]
        used = -(-n // k)
        np.concatenate([s.qpos for s in self._slots[:used]], out=self._qbuf[: used * k])
        np.concatenate([s.qvel for s in self._slots[:used]], out=self._vbuf[: used * k])
        return self._qbuf[:n], self._vbuf[:n]

    def _finish(
        self,
        done: np.ndarray,
        tick: int,
        q: np.ndarray,
        v: np.ndarray,
        m: np.ndarray,
        settled: np.ndarray,
        broken: np.ndarray,
        hits: dict[int, tuple[int, int]],
        work: dict,
        out: dict,
    ) -> None:
        """Record the results of the slots whose action ends at this tick and save their states."""
        k = self.worlds_per_model
        idx = np.flatnonzero(done)
        rows = work["orig"][idx]
        copies = self._flying[rows]
        unstable = broken[idx] | _bad_rows(q[idx], v[idx])
        out["ticks"][rows] = tick
        out["unstable"][rows] = unstable
        out["settled"][rows] = settled[idx] & ~unstable
        out["pos"][rows] = q[idx, :3]
        out["measured"][rows] = m[idx]
        out["xy"][rows] = work["xy"][idx]
        for p, r in zip(idx.tolist(), rows.tolist(), strict=True):
            hit = hits.get(p)
            if hit is not None:
                out["other"][r] = hit[1]
        self._qpos[copies] = q[idx]
        self._qvel[copies] = v[idx]
        self._warm[copies] = [self._slots[p // k].warm[p % k] for p in idx.tolist()]
        self._integral[copies] = work["integral"][idx]
        if "estimate" in work:
            self._estimate[copies] = work["estimate"][idx]
        self._gust[copies] = work["gust"][idx]

    def _compact(self, done: np.ndarray, work: dict, broken: np.ndarray) -> None:
        """Move flying slots from beyond the new active range into the holes the finished left."""
        k = self.worlds_per_model
        n = done.size
        n_new = n - int(done.sum())
        dst = np.flatnonzero(done[:n_new])
        src = np.flatnonzero(~done[n_new:]) + n_new
        for arr in work.values():
            arr[dst] = arr[src]
        broken[dst] = broken[src]
        for s, t in zip(src.tolist(), dst.tolist(), strict=True):
            a, i = self._slots[s // k], s % k
            z, j = self._slots[t // k], t % k
            z.qpos[j] = a.qpos[i]
            z.qvel[j] = a.qvel[i]
            z.warm[j] = a.warm[i]
            z.xfrc[j] = a.xfrc[i]
            z.mass[j] = a.mass[i]
            z.inertia[j] = a.inertia[i]
        broken[n_new:n] = False
        # the slots freed beyond the active range hover out of the way until the flight ends
        for c in range(n_new // k, -(-n // k)):
            self._park(self._slots[c], max(0, n_new - c * k))

    def _all_contacts(self, n: int) -> dict[int, tuple[int, int]]:
        """Contacts of flying slots 0..n-1 from their models' last physics step."""
        k = self.worlds_per_model
        hits: dict[int, tuple[int, int]] = {}
        for c, lo in enumerate(range(0, n, k)):
            slots = self._slots[c]
            if slots.data.ncon:
                for p, pair in self._contacts(slots, min(n, lo + k) - lo).items():
                    hits[lo + p] = pair
        return hits

    def _contacts(self, slots: _Slots, m: int) -> dict[int, tuple[int, int]]:
        """{slot: (drone geom, other geom)} of a model's first m slots, as single-scene geom ids;
        a pillar is preferred, as in QuadNavEnv._drone_contact."""
        world, single = self.scene.geom_world, self.scene.single_geom
        pillars = self.scene.single.pillar_cells
        found: dict[int, tuple[int, int]] = {}
        d = slots.data
        if not d.ncon:
            return found
        for g1, g2 in d.contact.geom[: d.ncon].tolist():
            w1, w2 = int(world[g1]), int(world[g2])
            if w1 >= 0:
                w, pair = w1, (int(single[g1]), int(single[g2]))
            elif w2 >= 0:
                w, pair = w2, (int(single[g2]), int(single[g1]))
            else:
                continue
            if w >= m:
                continue
            prev = found.get(w)
            if prev is None or (prev[1] not in pillars and pair[1] in pillars):
                found[w] = pair
        return found

    # ------------------------------------------------------------ observation and info

    def _mover_xy(self, t: int) -> np.ndarray:
        """World (x, y) of every mover at step t, shape (movers, 2)."""
        cells = np.array(self.grid.movers_at(t), dtype=np.float64).reshape(-1, 2)
        return (cells + 0.5) * self.cell_size

    def _observe(self, i: int, cell: Cell, measured: Any) -> np.ndarray:
        """Copy i's observation of a cell, position terms from the measured position if given."""
        step = int(self._steps[i])
        return rules.observe(self.task, cell, self._goals[i], step, measured, self.cell_size)

    def _sim_time(self, steps: np.ndarray) -> np.ndarray:
        """MuJoCo's `data.time` after `steps` physics steps from a reset, exactly."""
        need = int(steps.max(initial=0)) + 1
        if need > self._times.size:
            extra = max(need - self._times.size, self._times.size)
            dt = float(self._models[0].opt.timestep)
            chain = np.concatenate([self._times[-1:], np.full(extra, dt)])
            self._times = np.concatenate([self._times, np.cumsum(chain)[1:]])
        return self._times[steps]

    def _empty_every(self) -> dict[str, np.ndarray]:
        """Zeroed cell (B, 2), distance and sim_time arrays."""
        b = self.num_envs
        return {
            "cell": np.zeros((b, 2), dtype=np.int64),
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
        goal = np.zeros((self.num_envs, 2), dtype=np.int64)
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
        final_obs = np.full(self.num_envs, None, dtype=object)
        final_obs[idx] = list(obs[idx])
        info: dict[str, Any] = {
            "final_obs": final_obs,
            "_final_obs": done.copy(),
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
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __repr__(self) -> str:
        return (
            f"QuadNavVectorEnv({self.grid.name or f'{self.grid.size}x{self.grid.size}'}, "
            f"num_envs={self.num_envs}, obs_mode={self.obs_mode!r}, "
            f"start_goal={self.task.start_goal!r}, autoreset_mode={self.autoreset_mode.value}, "
            f"models={len(self._models)}x{self.worlds_per_model} worlds)"
        )


def _step_all(slots: list[_Slots], substeps: int) -> None:
    """mj_step each model's data `substeps` times (releases the GIL while MuJoCo runs)."""
    for s in slots:
        mujoco.mj_step(s.model, s.data, substeps)


def _bad_rows(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Rows with a NaN, infinite or huge (> BAD_VALUE) entry, MuJoCo's test of a bad state."""
    with np.errstate(invalid="ignore"):
        good = (np.abs(qpos) <= BAD_VALUE).all(axis=1) & (np.abs(qvel) <= BAD_VALUE).all(axis=1)
    return ~good
