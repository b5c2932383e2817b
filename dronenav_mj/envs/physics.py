"""QuadNavEnv: the grid MDP flown by a MuJoCo quadrotor under a cascaded PD controller.

The MDP (rewards, observations, time limit, start/goal) is `mdp.NavTask`'s, exactly as in
GridNavEnv; physics only decides the outcome of an action and the cell it ends in.

World convention (see `dronenav_mj.sim.scene`): the map's south-west corner is the world
origin and cell (x, y) has its centre at ((x + 0.5)·cell_size, (y + 0.5)·cell_size); the
drone's cell is the nearest cell centre.

One step flies to the centre of the commanded neighbour cell at flight altitude until the drone
has settled (position error < 0.05 m, speed < 0.1 m/s) or `max_action_time` has passed. An
off-grid action holds the current cell for the full `max_action_time`. Any contact of a drone
geom ends the episode as a collision; a NaN state, a MuJoCo warning or a tilt beyond 80° ends it
as truncated with `info["unstable"]`. Beyond the grid world's keys, `info` carries:

- `sim_time`: simulated seconds since reset; `action_time`, `physics_steps`: this step's share;
- `tracking_error`: distance (m) from the drone to the target at the end of the step;
- `settled`: whether the step ended settled;
- `min_clearance`: smallest horizontal distance (m) from the drone's centre to a pillar's
  surface at the controller ticks of the step, over pillars within 3 cells of the start cell
  (inf when there are none); the drone's own radius (0.145 m) is not subtracted;
- `unstable`: physical failure; `collision_with`: name of the geom hit, or None.

Disturbances, all off by default and drawn from the env's seeded `np_random`: `wind` is a steady
horizontal force (N) in a random direction per episode, `gust` the stationary std (N) of an
Ornstein–Uhlenbeck horizontal force (1 s correlation time, updated at 100 Hz), `mass_jitter`
scales mass and inertia by independent factors uniform in [1 − j, 1 + j] per episode, and
`sensor_noise` is the std (m) of the Gaussian noise of the position fix; the controller, the
settle test and the observation read the position estimate of `sim.estimate` (the true
position when there is no noise). Set `env._tick_hook = f` to have f(env) called after every
controller tick.

Movers (`mover:` lines) are mocap pillars of the static pillars' size that glide to their next
cell over the first `sim.movers.MOVER_TIME` (0.9 s) of every action (see `sim.movers`); an
action on a mover map lasts at least that long, and touching a mover is a collision that
reports the commanded cell, as the grid world does. `slip=p` turns the commanded move into a
perpendicular one (mdp.slip_action, drawn first in the step) and the drone flies there;
`allow_wait=True` adds the hover action (id 4): fly to the own cell's centre.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import mujoco
import numpy as np

from dronenav_mj import mdp
from dronenav_mj.maps import Cell, GridMap, mover_name
from dronenav_mj.sim.airframe import DEFAULT_AIRFRAME, get_airframe
from dronenav_mj.sim.control import ControlGains, QuadController
from dronenav_mj.sim.estimate import filter_gain
from dronenav_mj.sim.movers import MoverTrack, min_ticks
from dronenav_mj.sim.scene import build_scene, cell_centre, flight_config

CONTROL_SUBSTEPS = 5
"""Physics steps per controller tick at the default rates (500 Hz physics, 100 Hz control)."""
SETTLE_POSITION = 0.05
SETTLE_SPEED = 0.1
MAX_TILT_DEG = 80.0
GUST_TIME = 1.0
"""Correlation time (s) of the Ornstein–Uhlenbeck gust force."""
CLEARANCE_WINDOW = 3
"""min_clearance looks at pillars within this many cells (Chebyshev) of the action's start."""
_WARNINGS = tuple(w for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING")
"""Every MuJoCo warning counts as a physical failure (a bad state, a full buffer, ...)."""


class Flight(NamedTuple):
    """What one grid action did in the physics world."""

    ticks: int
    settled: bool
    contact: tuple[int, int] | None
    """(drone geom, other geom) of the first contact, or None."""
    unstable: bool
    position: tuple[float, float, float]
    measured: tuple[float, float, float]
    tracking_error: float
    min_clearance: float


def _check_scalar(name: str, value: object, upper: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    if upper is not None and value >= upper:
        raise ValueError(f"{name} must be below {upper}, got {value!r}")
    return float(value)


def _check_camera(model: mujoco.MjModel, camera: object) -> str | int:
    """The camera name or id if the scene has it (-1 is MuJoCo's free camera), else ValueError."""
    if isinstance(camera, str):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) >= 0:
            return camera
    elif isinstance(camera, (int, np.integer)) and not isinstance(camera, bool):
        if -1 <= camera < model.ncam:
            return int(camera)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
    known = ", ".join(n for n in names if n) or "none"
    raise ValueError(f"unknown render_camera {camera!r} (this scene has: {known})")


class QuadNavEnv(gym.Env):
    """Grid navigation flown by a quadrotor in MuJoCo: Discrete(4) actions, the MDP of mdp.py."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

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
        *,
        cell_size: float | None = None,
        altitude: float | None = None,
        max_action_time: float = 2.0,
        wind: float = 0.0,
        gust: float = 0.0,
        mass_jitter: float = 0.0,
        sensor_noise: float = 0.0,
        gains: ControlGains | None = None,
        airframe: str = DEFAULT_AIRFRAME,
        physics_hz: int = 500,
        control_hz: int = 100,
        drag_xy: float = 0.0,
        drag_z: float = 0.0,
        ground_effect: bool = False,
        render_width: int = 640,
        render_height: int = 480,
        render_camera: str = "overview",
        exclude_pairs: list[tuple[Cell, Cell]] | None = None,
        slip: float = 0.0,
        allow_wait: bool = False,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r} (choose from rgb_array)")
        self.wind = _check_scalar("wind", wind)
        self.gust = _check_scalar("gust", gust)
        self.mass_jitter = _check_scalar("mass_jitter", mass_jitter, upper=1.0)
        self.sensor_noise = _check_scalar("sensor_noise", sensor_noise)
        self.max_action_time = _check_scalar("max_action_time", max_action_time)
        self.drag_xy = _check_scalar("drag_xy", drag_xy)
        self.drag_z = _check_scalar("drag_z", drag_z)
        if not isinstance(ground_effect, bool):
            raise ValueError(f"ground_effect must be true or false, got {ground_effect!r}")
        self.ground_effect = ground_effect
        if gains is not None and not isinstance(gains, ControlGains):
            raise ValueError(f"gains must be a ControlGains, got {type(gains).__name__}")
        for name, value in (("render_width", render_width), ("render_height", render_height)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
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
        self.obs_mode = obs_mode
        self.max_episode_steps = self.task.max_episode_steps
        self.render_mode = render_mode
        self.render_width, self.render_height = render_width, render_height
        self.action_space = self.task.action_space
        self.observation_space = self.task.observation_space

        config, self.substeps = flight_config(airframe, cell_size, altitude, physics_hz, control_hz)
        self.airframe = config.airframe
        self._rotor_radius = get_airframe(config.airframe).rotor_radius
        self.physics_hz, self.control_hz = int(physics_hz), int(control_hz)
        self.scene = build_scene(self.grid, config)
        self.cell_size = self.scene.config.cell_size
        self.altitude = self.scene.config.altitude
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.render_camera = _check_camera(self.model, render_camera)
        self.control_dt = self.substeps * self.model.opt.timestep
        self.max_ticks = max(1, round(self.max_action_time / self.control_dt))
        if self.max_action_time < self.control_dt:
            raise ValueError(
                f"max_action_time must be at least one controller tick ({self.control_dt} s), "
                f"got {max_action_time!r}"
            )
        self._min_ticks = min_ticks(self.grid, self.max_action_time, self.control_dt)
        self._movers: MoverTrack | None = None
        if self.grid.movers:
            self._movers = MoverTrack(self.grid, self.scene.mover_mocaps, self.cell_size)
        self._mover_names = {mover_name(i) for i in range(len(self.grid.movers))}
        self._mover_geoms = frozenset(
            self.model.geom(mover_name(i)).id for i in range(len(self.grid.movers))
        )
        body = self.scene.drone_body
        gains = gains or get_airframe(self.airframe).gains
        self.controller = QuadController(self.model, body, gains, self.control_dt)
        self._body = body
        self._mass0 = float(self.model.body_mass[body])
        self._inertia0 = self.model.body_inertia[body].copy()
        self._pillar_xy = {
            cell: cell_centre(cell, self.cell_size) for cell in self.scene.pillar_cells.values()
        }
        self._near_pillars: dict[Cell, np.ndarray] = {}
        self._pillar_radius = float(self.scene.config.pillar_radius)  # type: ignore[arg-type]
        self._bind_data()
        self._tick_hook: Any = None
        """Called as hook(env) once per controller tick inside an action (None: no call)."""
        self._renderer: Any = None

        self._cell: Cell = self.grid.start
        self._goal: Cell = self.grid.goal
        self._table = self.task.table(self._goal)
        self._steps = 0
        self._trail: list[Cell] = [self._cell]
        self._broken = False
        self._wind_xy = (0.0, 0.0)
        self._gust_xy = (0.0, 0.0)
        self._filter_gain = filter_gain(self.sensor_noise, self.control_dt)
        self._estimate = (0.0, 0.0, 0.0)
        """The position estimate (sim.estimate) at the last controller tick."""
        self._last_obs = self.task.observe(self._cell, self._goal, 0)
        self._place(self._cell)

    # ------------------------------------------------------------ public surface

    @property
    def obs_scale(self) -> np.ndarray:
        """Factors turning observations into the integer cell features (tabular keys)."""
        return self.task.obs_scale

    @property
    def cell(self) -> Cell:
        """The drone's current cell (kept at the last cell before a collision, as in the grid)."""
        return self._cell

    @property
    def goal(self) -> Cell:
        """The current episode's goal cell."""
        return self._goal

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._cell, self._goal = self.task.sample_pair(self.np_random, options)
        self._table = self.task.table(self._goal)
        self._steps = 0
        self._trail = [self._cell]
        self._broken = False
        self._draw_episode()
        self._place(self._cell)
        measured = self._measure(self.data.qpos[:3].tolist())
        self._estimate = measured
        obs = self._observe(self._cell, measured)
        info = {
            "cell": self._cell,
            "goal": self._goal,
            "distance": mdp.manhattan(self._cell, self._goal),
            "sim_time": float(self.data.time),
        }
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = mdp.check_action(action, self.task.n_actions)
        before = self._cell
        if self._broken:
            return self._frozen_step(before)
        a, slipped = self.task.executed_action(a, self.np_random)
        dx, dy = mdp.MOVES[a] if a != mdp.HOVER else (0, 0)
        nxt = (before[0] + dx, before[1] + dy)
        off_grid = not self.grid.in_bounds(nxt)
        target = before if off_grid else nxt
        tx, ty = cell_centre(target, self.cell_size)
        if self._movers is not None:
            self._movers.start(self._steps)
        flight = self._fly(tx, ty, self.altitude, hold=off_grid)
        outcome, after, collision_with = self._outcome(flight, before, off_grid, target)
        reward, terminated, info = mdp.step_reward_and_info(
            self.task.reward, outcome, before, after, self._goal, slipped
        )
        if outcome != mdp.COLLISION and not flight.unstable:
            self._cell = after
        self._steps += 1
        timeout = not terminated and self._steps >= self.max_episode_steps
        truncated = timeout or flight.unstable
        self._broken = flight.unstable
        self._trail.append(after)
        info.update(self._flight_info(flight, collision_with))
        info["TimeLimit.truncated"] = timeout
        # a pillar or mover hit reports the commanded cell, as the grid world does: its plain
        # observation
        pillar_hit = outcome == mdp.COLLISION and (
            after in self.grid.obstacles or info["collision_with"] in self._mover_names
        )
        obs = self._observe(after, None if flight.unstable or pillar_hit else flight.measured)
        self._last_obs = obs
        return obs.copy(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from dronenav_mj.render import MujocoFrames

            self._renderer = MujocoFrames(
                self.model, self.data, self.render_width, self.render_height, self.render_camera
            )
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------ episode set-up

    def _bind_data(self) -> None:
        d = self.data
        self._qpos_list = d.qpos.tolist
        self._qvel_list = d.qvel.tolist
        self._xfrc = d.xfrc_applied[self._body]
        self._warnings = [d.warning[int(w)] for w in _WARNINGS]

    def _draw_episode(self) -> None:
        """Seeded per-episode disturbances; nothing is drawn for those that are off."""
        rng = self.np_random
        model, body = self.model, self._body
        if self.mass_jitter:
            u = rng.uniform(-self.mass_jitter, self.mass_jitter, size=2)
            model.body_mass[body] = self._mass0 * (1.0 + u[0])
            model.body_inertia[body] = self._inertia0 * (1.0 + u[1])
        if self.wind:
            angle = rng.uniform(0.0, 2.0 * math.pi)
            self._wind_xy = (self.wind * math.cos(angle), self.wind * math.sin(angle))
        if self.gust:
            gx, gy = rng.normal(0.0, self.gust, size=2).tolist()
            self._gust_xy = (gx, gy)

    def _place(self, cell: Cell) -> None:
        """Hover at a cell centre: hover keyframe shifted there, zero velocity, forward."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        x, y = cell_centre(cell, self.cell_size)
        qpos = self.scene.hover_qpos.copy()
        qpos[:3] = (x, y, self.altitude)
        d.qpos[:7] = qpos
        d.ctrl[:] = self.scene.hover_ctrl
        gx, gy = cell_centre(self._goal, self.cell_size)
        d.mocap_pos[self.scene.goal_mocap] = (gx, gy, 0.0)
        if self._movers is not None:
            self._movers.place(d.mocap_pos, self._steps)
        self._xfrc[0] = self._wind_xy[0] + self._gust_xy[0]
        self._xfrc[1] = self._wind_xy[1] + self._gust_xy[1]
        self.controller.reset()
        mujoco.mj_forward(m, d)

    def _measure(self, pos: list[float]) -> tuple[float, float, float]:
        if not self.sensor_noise:
            return pos[0], pos[1], pos[2]
        nx, ny, nz = self.np_random.normal(0.0, self.sensor_noise, size=3).tolist()
        return pos[0] + nx, pos[1] + ny, pos[2] + nz

    # ------------------------------------------------------------ one grid action

    def _fly(self, tx: float, ty: float, tz: float, hold: bool) -> Flight:
        """Run the 100 Hz loop until settled (unless holding), a contact, a tilt or the time cap."""
        m, d = self.model, self.data
        step, command = mujoco.mj_step, self.controller.command
        qpos_list, qvel_list, ctrl, xfrc = self._qpos_list, self._qvel_list, d.ctrl, self._xfrc
        hook, max_ticks, min_ticks = self._tick_hook, self.max_ticks, self._min_ticks
        movers, mocap_pos, dt = self._movers, d.mocap_pos, self.control_dt
        substeps = self.substeps
        warn_before = sum(w.number for w in self._warnings)
        settle_p2, settle_v2 = SETTLE_POSITION**2, SETTLE_SPEED**2
        tilt_limit = math.sin(math.radians(MAX_TILT_DEG) / 2.0) ** 2
        noise = self._noise(max_ticks + 1)
        gusts = self._gust_noise(max_ticks)
        gain, half_dt = self._filter_gain, 0.5 * self.control_dt
        drag_xy, drag_dz = self.drag_xy, self.drag_z - self.drag_xy
        ground, rotor_r = self.ground_effect, self._rotor_radius
        aero = bool(drag_xy or drag_dz or ground)
        hx, hy, hz = self._estimate
        lvx = lvy = lvz = 0.0
        gx, gy = self._gust_xy
        wind_x, wind_y = self._wind_xy
        decay = 1.0 - self.control_dt / GUST_TIME
        xs: list[float] = []
        ys: list[float] = []
        xs_append, ys_append = xs.append, ys.append
        settled = tilted = False
        contact = None
        tick = 0
        while True:
            q = qpos_list()
            v = qvel_list()
            px, py, pz, qw, qx, qy, qz = q
            xs_append(px)
            ys_append(py)
            if noise is None:
                mx, my, mz = px, py, pz
            else:  # the position estimate (sim.estimate): odometry, then the noisy fix
                nx, ny, nz = noise[tick]
                if tick:
                    hx += half_dt * (v[0] + lvx)
                    hy += half_dt * (v[1] + lvy)
                    hz += half_dt * (v[2] + lvz)
                hx += gain * (px + nx - hx)
                hy += gain * (py + ny - hy)
                hz += gain * (pz + nz - hz)
                mx, my, mz = hx, hy, hz
                lvx, lvy, lvz = v[0], v[1], v[2]
            if d.ncon:
                contact = self._drone_contact()
                if contact is not None:
                    settled = False
                    break
            if qx * qx + qy * qy > tilt_limit:
                settled, tilted = False, True
                break
            ex, ey, ez = tx - mx, ty - my, tz - mz
            settled = (
                ex * ex + ey * ey + ez * ez < settle_p2
                and v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < settle_v2
            )
            if (settled and not hold and tick >= min_ticks) or tick == max_ticks:
                break
            f0, f1, f2, f3 = command(mx, my, mz, q, v, tx, ty, tz)
            ctrl[0], ctrl[1], ctrl[2], ctrl[3] = f0, f1, f2, f3
            if movers is not None:
                movers.move(mocap_pos, (tick + 1) * dt)
            if gusts is not None:
                ux, uy = gusts[tick]
                gx = gx * decay + ux
                gy = gy * decay + uy
            if aero:  # linear body drag −R·D·Rᵀ·v = −d_xy·v − (d_z − d_xy)·(b3·v)·b3
                b3x, b3y = 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx)
                b3z = 1.0 - 2.0 * (qx * qx + qy * qy)
                along = drag_dz * (b3x * v[0] + b3y * v[1] + b3z * v[2])
                fx = wind_x + gx
                fy = wind_y + gy
                fz = 0.0
                fx -= drag_xy * v[0] + along * b3x
                fy -= drag_xy * v[1] + along * b3y
                fz -= drag_xy * v[2] + along * b3z
                if ground:  # ground_effect_gain of the hub height, on the thrust along b3
                    height = pz if pz > rotor_r else rotor_r
                    ratio = rotor_r / (4.0 * height)
                    ratio *= ratio
                    extra = (1.0 / (1.0 - ratio) - 1.0) * (f0 + f1 + f2 + f3)
                    fx += extra * b3x
                    fy += extra * b3y
                    fz += extra * b3z
                xfrc[0], xfrc[1], xfrc[2] = fx, fy, fz
            elif gusts is not None:
                xfrc[0] = wind_x + gx
                xfrc[1] = wind_y + gy
            step(m, d, substeps)
            tick += 1
            if hook is not None:
                hook(self)
        self._gust_xy = (gx, gy)
        self._estimate = (mx, my, mz)
        unstable = (
            tilted
            or sum(w.number for w in self._warnings) > warn_before
            or not all(math.isfinite(value) for value in q)
        )
        return Flight(
            ticks=tick,
            settled=settled and not unstable,
            contact=contact,
            unstable=unstable,
            position=(px, py, pz),
            measured=(mx, my, mz),
            tracking_error=math.sqrt((tx - px) ** 2 + (ty - py) ** 2 + (tz - pz) ** 2),
            min_clearance=self._clearance(xs, ys),
        )

    def _noise(self, count: int) -> list[list[float]] | None:
        if not self.sensor_noise:
            return None
        return self.np_random.normal(0.0, self.sensor_noise, size=(count, 3)).tolist()

    def _gust_noise(self, count: int) -> list[list[float]] | None:
        if not self.gust:
            return None
        # OU increments whose stationary standard deviation is `gust`
        scale = self.gust * math.sqrt(2.0 * self.control_dt / GUST_TIME)
        return self.np_random.normal(0.0, scale, size=(count, 2)).tolist()

    def _drone_contact(self) -> tuple[int, int] | None:
        """(drone geom, other geom) of a contact, preferring pillars; None if the drone is free."""
        drone = self.scene.drone_geoms
        pillars = self.scene.pillar_cells
        found = None
        for c in self.data.contact:
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 in drone:
                pair = (g1, g2)
            elif g2 in drone:
                pair = (g2, g1)
            else:
                continue
            if pair[1] in pillars:
                return pair
            found = found or pair
        return found

    def _clearance(self, xs: list[float], ys: list[float]) -> float:
        """Smallest horizontal distance from the drone centre to a pillar surface over a path."""
        start = self._cell
        near = self._near_pillars.get(start)
        if near is None:
            r = CLEARANCE_WINDOW
            near = np.array(
                [
                    xy
                    for c, xy in self._pillar_xy.items()
                    if abs(c[0] - start[0]) <= r and abs(c[1] - start[1]) <= r
                ],
                dtype=np.float64,
            ).reshape(-1, 2)
            self._near_pillars[start] = near
        if not len(near):
            return math.inf
        dx = np.subtract.outer(np.array(xs), near[:, 0])
        dy = np.subtract.outer(np.array(ys), near[:, 1])
        return math.sqrt(float((dx * dx + dy * dy).min())) - self._pillar_radius

    # ------------------------------------------------------------ outcome and observation

    def _outcome(
        self, flight: Flight, before: Cell, off_grid: bool, target: Cell
    ) -> tuple[str, Cell, str | None]:
        """The MDP outcome of a flight, the cell it reports and the name of the geom hit."""
        if flight.unstable:
            return (mdp.OFF_GRID if off_grid else mdp.MOVE), before, None
        if flight.contact is not None:
            other = flight.contact[1]
            name = self.scene.geom_name(other)
            if other in self._mover_geoms:
                return mdp.COLLISION, target, name
            pillar = self.scene.pillar_cells.get(other)
            return mdp.COLLISION, pillar or self._nearest_cell(flight.position), name
        if off_grid:
            return mdp.OFF_GRID, before, None
        cell = self._nearest_cell(flight.position)
        if flight.settled and cell == self._goal:
            return mdp.GOAL, cell, None
        return mdp.MOVE, cell, None

    def _nearest_cell(self, pos: tuple[float, float, float]) -> Cell:
        n1 = self.grid.size - 1
        x = min(max(round(pos[0] / self.cell_size - 0.5), 0), n1)
        y = min(max(round(pos[1] / self.cell_size - 0.5), 0), n1)
        return int(x), int(y)

    def _observe(self, cell: Cell, measured: tuple[float, float, float] | None) -> np.ndarray:
        """The cell's observation, its position terms overwritten with the measured position."""
        obs = self.task.observe(cell, self._goal, self._steps)
        if measured is not None:
            u = measured[0] / self.cell_size - 0.5
            w = measured[1] / self.cell_size - 0.5
            mdp.set_position(obs, self.obs_mode, u, w, self._goal, self.grid.size)
        return obs

    def _flight_info(self, flight: Flight, collision_with: str | None) -> dict[str, Any]:
        return {
            "sim_time": float(self.data.time),
            "physics_steps": flight.ticks * self.substeps,
            "action_time": flight.ticks * self.control_dt,
            "tracking_error": flight.tracking_error,
            "settled": flight.settled,
            "min_clearance": flight.min_clearance,
            "unstable": flight.unstable,
            "collision_with": collision_with,
        }

    def _frozen_step(self, cell: Cell) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """A step after a physical failure: nothing moves and the episode stays truncated."""
        reward, _, info = mdp.step_reward_and_info(
            self.task.reward, mdp.MOVE, cell, cell, self._goal
        )
        frozen = Flight(0, False, None, True, (math.nan,) * 3, (math.nan,) * 3, math.nan, math.nan)
        info.update(self._flight_info(frozen, None))
        info["TimeLimit.truncated"] = False
        return self._last_obs.copy(), reward, False, True, info
