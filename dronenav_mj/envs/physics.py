"""QuadNavEnv: the grid MDP flown by a MuJoCo quadrotor under a cascaded PD controller.

The MDP (rewards, observations, time limit, start/goal) is `mdp.NavTask`'s, exactly as in
GridNavEnv; physics only decides the outcome of an action and the cell it ends in, by the rules
of `sim.rules` (docs/design.md §3), which QuadNavVectorEnv follows too.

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

The physics settings (`wind`, `gust`, `mass_jitter`, `sensor_noise`, the aerodynamic extras,
airframe, rates, scale) are the fields of `sim.rules.PhysicsParams`; the disturbances are off by
default and drawn from the env's seeded `np_random`. The controller, the settle test and the
observation read the position estimate of `sim.estimate` (the true position when there is no
noise). The flight is public: `record_trajectory=True` adds `info["trajectory"]`, a float array
(ticks + 1, 4) of (sim_time, x, y, z), the drone's true position at every controller tick of the
step from where it started to where it ended; `on_tick(env)`, when set (a constructor argument
or attribute), is called after every controller tick (the hook for mid-flight frames).

Movers (`mover:` lines) are mocap pillars of the static pillars' size that glide to their next
cell over the first `sim.movers.MOVER_TIME` (0.9 s) of every action (see `sim.movers`); an
action on a mover map lasts at least that long, and touching a mover is a collision that
reports the commanded cell, as the grid world does. `slip=p` turns the commanded move into a
perpendicular one (mdp.slip_action, drawn first in the step) and the drone flies there;
`allow_wait=True` adds the hover action (id 4): fly to the own cell's centre.

On a 3D map (a stack of layers; `Discrete(6)`) the drone flies layer z at its centre's altitude
(`sim.scene.Layers`), ascend and descend fly one layer up or down under the same controller and
settle rule, every vertical run of obstacle voxels is one box, any contact with a box ends the
episode, the observation's z term comes from the measured height and `min_clearance` is the
3D distance from the drone's centre to the nearest box surface.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from dronenav_mj import mdp
from dronenav_mj.envs.base import NavEnv
from dronenav_mj.maps import Cell, GridMap, mover_name
from dronenav_mj.sim import flight_kernel as kernel
from dronenav_mj.sim import rules
from dronenav_mj.sim.airframe import get_airframe
from dronenav_mj.sim.control import ControlGains, QuadController, law_constants
from dronenav_mj.sim.estimate import filter_gain
from dronenav_mj.sim.mjc import scalar_views
from dronenav_mj.sim.movers import MoverTrack, min_ticks
from dronenav_mj.sim.rules import DISTURBANCES, Flight, PhysicsParams
from dronenav_mj.sim.scene import build_scene, cell_centre, flight_altitude, voxel_boxes

_NO_MOVERS = np.zeros((0, 2))
_NO_NOISE = np.zeros((0, 3))
_NO_GUSTS = np.zeros((0, 2))


def check_camera(model: mujoco.MjModel, camera: object) -> str | int:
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


def check_gains(gains: object) -> None:
    """ValueError unless `gains` is None or a ControlGains."""
    if gains is not None and not isinstance(gains, ControlGains):
        raise ValueError(f"gains must be a ControlGains, got {type(gains).__name__}")


class QuadNavEnv(NavEnv):
    """Grid navigation flown by a quadrotor in MuJoCo: Discrete(4) actions (6 on a 3D map), mdp.py's MDP."""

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
        cell_size: float | None = PhysicsParams.cell_size,
        altitude: float | None = PhysicsParams.altitude,
        max_action_time: float = PhysicsParams.max_action_time,
        wind: float = PhysicsParams.wind,
        gust: float = PhysicsParams.gust,
        mass_jitter: float = PhysicsParams.mass_jitter,
        sensor_noise: float = PhysicsParams.sensor_noise,
        gains: ControlGains | None = None,
        airframe: str = PhysicsParams.airframe,
        physics_hz: int = PhysicsParams.physics_hz,
        control_hz: int = PhysicsParams.control_hz,
        drag_xy: float = PhysicsParams.drag_xy,
        drag_z: float = PhysicsParams.drag_z,
        ground_effect: bool = PhysicsParams.ground_effect,
        render_width: int = 640,
        render_height: int = 480,
        render_camera: str = "overview",
        exclude_pairs: list[tuple[Cell, Cell]] | None = None,
        slip: float = 0.0,
        allow_wait: bool = False,
        record_trajectory: bool = False,
        on_tick: Callable[[QuadNavEnv], None] | None = None,
    ) -> None:
        self._check_render_mode(render_mode)
        self.params = p = PhysicsParams.of(locals())
        for name in DISTURBANCES:
            setattr(self, name, getattr(p, name))
        check_gains(gains)
        for name, value in (("render_width", render_width), ("render_height", render_height)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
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
        self.render_width, self.render_height = render_width, render_height

        config, self.substeps = p.scene_config()
        self.airframe = config.airframe
        self._rotor_radius = get_airframe(config.airframe).rotor_radius
        self.physics_hz, self.control_hz = int(physics_hz), int(control_hz)
        self.scene = build_scene(self.grid, config)
        self.cell_size = self.scene.config.cell_size
        self.altitude = self.scene.config.altitude
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.render_camera = check_camera(self.model, render_camera)
        self.control_dt = self.substeps * self.model.opt.timestep
        self.max_ticks = rules.max_ticks(p, self.control_dt)
        self._min_ticks = min_ticks(self.grid, self.max_action_time, self.control_dt)
        self._movers: MoverTrack | None = None
        if self.grid.movers:
            self._movers = MoverTrack(self.grid, self.scene.mover_mocaps, self.cell_size)
        self._mover_geoms = frozenset(
            self.model.geom(mover_name(i)).id for i in range(len(self.grid.movers))
        )
        body = self.scene.drone_body
        gains = gains or get_airframe(self.airframe).gains
        self.controller = QuadController(self.model, body, gains, self.control_dt)
        self._body = body
        self._mass0 = float(self.model.body_mass[body])
        self._inertia0 = self.model.body_inertia[body].copy()
        self._layers = self.scene.layers
        self._pillars: rules.Pillars | rules.Boxes = rules.Pillars(
            {c: cell_centre(c, self.cell_size) for c in self.scene.pillar_cells.values()},
            self.scene.config.pillar_radius,  # type: ignore[arg-type]
        )
        if self._layers is not None:
            self._pillars = rules.Boxes(voxel_boxes(self.grid, self.scene.config))
        self._bind_data()
        self.record_trajectory = bool(record_trajectory)
        """Whether each step's info carries the per-tick `trajectory`."""
        self.on_tick = on_tick
        """Called as on_tick(env) after every controller tick of a step (None: no call)."""
        self._trajectory = np.zeros((0, 4))
        self._renderer: Any = None

        self._broken = False
        self._wind_xy = (0.0, 0.0)
        self._state = np.zeros(kernel.STATE_SIZE)
        """What the flight loop carries from tick to tick and action to action: the position
        estimate (sim.estimate) at the last controller tick, the integrals, the gust force."""
        self._spec = self._flight_spec()
        self._last_obs = self.task.observe(self._cell, self._goal, 0)
        self._place(self._cell)

    # ------------------------------------------------------------ public surface

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        info = self._new_episode(seed, options)
        self._broken = False
        self._draw_episode()
        self._place(self._cell)
        measured = rules.measure(self.np_random, self.sensor_noise, self.data.qpos[:3].tolist())
        self._state[kernel.HX : kernel.HX + 3] = measured
        obs = self._observe(self._cell, measured)
        info["sim_time"] = float(self.data.time)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = mdp.check_action(action, self.task.n_actions)
        before = self._cell
        if self._broken:
            return self._frozen_step(before)
        a, slipped = self.task.executed_action(a, self.np_random)
        target, off_grid = rules.flight_target(before, a, self.grid)
        tx, ty = cell_centre(target, self.cell_size)
        if self._movers is not None:
            self._movers.start(self._steps)
        flight = self._fly(tx, ty, flight_altitude(target, self.scene.config), hold=off_grid)
        outcome, after = rules.flight_outcome(
            flight,
            before,
            target,
            self._goal,
            off_grid,
            self.scene.pillar_cells,
            self._mover_geoms,
            self.cell_size,
            self.grid.size,
            self._layers,
            self.scene.block_cells,
        )
        reward, terminated, info = mdp.step_reward_and_info(
            self.task.reward, outcome, before, after, self._goal, slipped
        )
        if outcome != mdp.COLLISION and not flight.unstable:
            self._cell = after
        timeout = self._count_step(terminated)
        truncated = timeout or flight.unstable
        self._broken = flight.unstable
        self._trail.append(after)
        info.update(self._flight_info(flight))
        info["TimeLimit.truncated"] = timeout
        if self.record_trajectory:
            info["trajectory"] = self._trajectory
        measured = rules.reported_position(
            flight, outcome, after, self.grid.obstacles, self._mover_geoms
        )
        obs = self._observe(after, measured)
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
        m, d = self.model, self.data
        self._xfrc = d.xfrc_applied[self._body]
        self._qpos = d.qpos
        self._warning_numbers = d.warning.number
        """A view of every warning's count: any MuJoCo warning is a physical failure."""
        mocaps = self._movers.mocaps if self._movers is not None else []
        ncon, time = scalar_views(d)
        self._kernel_data = (
            m._address, d._address, d.qpos, d.qvel, d.ctrl, self._xfrc, ncon, time,
            d.mocap_pos, np.array(mocaps, dtype=np.int64),
        )  # fmt: skip
        """fly_ticks' first arguments: the model, the data and the views of what it reads."""
        self._law_constants = law_constants(self.controller)
        self._path = np.zeros((self.max_ticks + 1, 4))
        """(time, x, y, z) at the start of every tick of the last flight."""

    def _flight_spec(self) -> np.ndarray:
        """The flight loop's constants (kernel.FlightSpec); the target is set per flight."""
        return kernel.FlightSpec(
            tx=0.0, ty=0.0, tz=0.0, hold=0.0, min_ticks=self._min_ticks,
            max_ticks=self.max_ticks, substeps=self.substeps,
            gain=filter_gain(self.sensor_noise, self.control_dt), half_dt=0.5 * self.control_dt,
            drag_xy=self.drag_xy, drag_dz=self.drag_z - self.drag_xy,
            ground=float(self.ground_effect), rotor_radius=self._rotor_radius,
            wind_x=self._wind_xy[0], wind_y=self._wind_xy[1],
            decay=rules.gust_decay(self.control_dt), dt=self.control_dt,
            settle_p2=rules.SETTLE_POSITION**2, settle_v2=rules.SETTLE_SPEED**2,
            tilt_limit=rules.TILT_LIMIT, noisy=float(self.sensor_noise > 0),
            gusty=float(self.gust > 0), movers=float(self._movers is not None),
        ).array()  # fmt: skip

    def _draw_episode(self) -> None:
        """Seeded per-episode disturbances; nothing is drawn for those that are off."""
        draws = rules.draw_episode(self.np_random, self.params)
        if draws.mass_scale is not None:
            self.model.body_mass[self._body] = self._mass0 * draws.mass_scale
            self.model.body_inertia[self._body] = self._inertia0 * draws.inertia_scale
        if draws.wind_xy is not None:
            self._wind_xy = draws.wind_xy
            self._spec[kernel.WIND : kernel.WIND + 2] = draws.wind_xy
        if draws.gust_xy is not None:
            self._state[kernel.GX : kernel.GX + 2] = draws.gust_xy

    def _place(self, cell: Cell) -> None:
        """Hover at a cell centre: hover keyframe shifted there, zero velocity, forward."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        x, y = cell_centre(cell, self.cell_size)
        qpos = self.scene.hover_qpos.copy()
        qpos[:3] = (x, y, flight_altitude(cell, self.scene.config))
        d.qpos[:7] = qpos
        d.ctrl[:] = self.scene.hover_ctrl
        gx, gy = cell_centre(self._goal, self.cell_size)
        lift = flight_altitude(self._goal, self.scene.config) - self.altitude
        d.mocap_pos[self.scene.goal_mocap] = (gx, gy, lift)
        if self._movers is not None:
            self._movers.place(d.mocap_pos, self._steps)
        gust = self._state[kernel.GX : kernel.GX + 2].tolist()
        self._xfrc[0] = self._wind_xy[0] + gust[0]
        self._xfrc[1] = self._wind_xy[1] + gust[1]
        self.controller.reset()
        self._state[kernel.IX : kernel.IX + 3] = 0.0
        mujoco.mj_forward(m, d)

    # ------------------------------------------------------------ one grid action

    def _fly(self, tx: float, ty: float, tz: float, hold: bool) -> Flight:
        """Run the 100 Hz loop until settled (unless holding), a contact, a tilt or the time cap.

        The ticks run compiled (`sim.flight_kernel.fly_ticks`); Python names a contact's geom
        and, with an `on_tick` hook, calls it after every tick.
        """
        warnings = self._warning_numbers
        warn_before = sum(warnings.tolist())
        noise, gusts = rules.draw_flight(
            self.np_random, self.params, self.control_dt, self.max_ticks
        )
        spec, state = self._spec, self._state
        spec[kernel.TARGET : kernel.TARGET + 4] = tx, ty, tz, hold
        state[kernel.LVX : kernel.LVX + 3] = 0.0  # no odometry before the action's first tick
        mover_from, mover_to = _NO_MOVERS, _NO_MOVERS
        if self._movers is not None:
            mover_from, mover_to = self._movers.segment()
        path, hook = self._path, self.on_tick
        args = (
            *self._kernel_data, mover_from, mover_to, self._law_constants, spec, state,
            _NO_NOISE if noise is None else noise, _NO_GUSTS if gusts is None else gusts, path,
        )  # fmt: skip
        tick, resume, other = 0, False, None
        while True:
            what, tick, settled = kernel.fly_ticks(*args, tick, resume, hook is not None)
            resume = False
            if what == kernel.TICKED:
                hook(self)  # type: ignore[misc]
                continue
            if what == kernel.CONTACT:
                other = self._drone_contact()
                if other is None:  # a contact of other geoms: the tick goes on
                    resume = True
                    continue
            break
        ticks = tick + 1
        if self.record_trajectory:
            self._trajectory = path[:ticks].copy()
        q = self._qpos.tolist()
        px, py, pz = q[0], q[1], q[2]
        unstable = (
            what == kernel.TILTED
            or sum(warnings.tolist()) > warn_before
            or not all(math.isfinite(value) for value in q)
        )
        mx, my, mz = state[kernel.MX : kernel.MX + 3].tolist()
        return Flight(
            ticks=tick,
            settled=what == kernel.ENDED and settled and not unstable,
            other=other,
            unstable=unstable,
            position=(px, py, pz),
            measured=(mx, my, mz),
            tracking_error=rules.tracking_error((tx, ty, tz), (px, py, pz)),
            min_clearance=self._pillars.clearance(
                self._cell, path[:ticks, 1], path[:ticks, 2], path[:ticks, 3]
            ),
        )

    def _drone_contact(self) -> int | None:
        """The geom a drone geom touches, preferring pillars; None if the drone is free."""
        drone = self.scene.drone_geoms
        pillars = self.scene.pillar_cells
        found = None
        for c in self.data.contact:
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 in drone:
                other = g2
            elif g2 in drone:
                other = g1
            else:
                continue
            if other in pillars:
                return other
            found = other if found is None else found
        return found

    # ------------------------------------------------------------ observation and info

    def _observe(self, cell: Cell, measured: Any) -> np.ndarray:
        """The cell's observation, its position terms overwritten with the measured position."""
        return rules.observe(
            self.task, cell, self._goal, self._steps, measured, self.cell_size, self._layers
        )

    def _flight_info(self, flight: Flight) -> dict[str, Any]:
        info = rules.flight_info(flight, self.substeps, self.control_dt, self.scene.geom_name)
        return {"sim_time": float(self.data.time), **info}

    def _frozen_step(self, cell: Cell) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """A step after a physical failure: nothing moves and the episode stays truncated."""
        reward, _, info = mdp.step_reward_and_info(
            self.task.reward, mdp.MOVE, cell, cell, self._goal
        )
        info.update(self._flight_info(rules.FROZEN))
        info["TimeLimit.truncated"] = False
        if self.record_trajectory:
            info["trajectory"] = np.zeros((0, 4))
        return self._last_obs.copy(), reward, False, True, info
