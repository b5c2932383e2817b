"""The multi-drone physics world: K quadrotors in one MuJoCo scene as a PettingZoo ParallelEnv.

The task (scenario, observations, rewards, time limit) is `MultiTask`'s, as in the grid world;
physics decides each drone's outcome. One step flies every present drone at once, each by its
own `QuadController`, to the centre of its commanded cell (an off-grid move or a hover holds the
drone's cell), and ends when every flying drone has settled (< 0.05 m, < 0.1 m/s) or after
`max_action_time`; when every drone holds, it lasts `max_action_time`, as for one drone. Any
contact of a drone ends its episode as a collision: a drone–drone contact for both drones
(`info["collision_with"]` names the other drones; a pillar is "pillar", the floor "floor").
A drone that collides, reaches its goal (settled in its goal cell) or becomes unstable (NaN,
a MuJoCo warning, tilt beyond 80°; truncated with `info["unstable"]`) leaves the scene at once:
its geoms stop colliding and it is parked off the map. Rotor downwash is not modelled.

Movers (`mover:` lines) are the single drone's mocap pillars (`sim.movers`): they glide to
their next cells over the first `MOVER_TIME` of every step, which lasts at least that long;
touching one is a collision, named in `info["collision_with"]` (`mover0`, ...).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from dronenav_mj import mdp
from dronenav_mj.envs.multi_core import (
    COLLISION,
    GOAL,
    MOVE,
    OFF_GRID,
    PILLAR,
    RESET,
    MultiDroneEnv,
    MultiTask,
)
from dronenav_mj.mapf import HOVER
from dronenav_mj.maps import Cell, GridMap
from dronenav_mj.sim.control import ControlGains, QuadController
from dronenav_mj.sim.movers import MoverTrack, min_ticks
from dronenav_mj.sim.multi_scene import build_multi_scene
from dronenav_mj.sim.rules import CONTROL_SUBSTEPS, MAX_TILT_DEG, SETTLE_POSITION, SETTLE_SPEED
from dronenav_mj.sim.scene import FLOOR, SceneConfig, cell_centre

_WARNING_IDS = range(int(mujoco.mjtWarning.mjNWARNING))
PARK_DISTANCE = 20.0
"""How far (m) beyond the map's south-west corner a drone that left the scene is parked."""


class MultiQuadEnv(MultiDroneEnv):
    """K quadrotors on one map in MuJoCo (agents drone_0, drone_1, ...); see the module docstring."""

    metadata = {
        "name": "dronenav_multi_quad_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        map: GridMap | str | Path = "open10",
        agents: int | None = None,
        scen: str | Path | None = None,
        render_mode: str | None = None,
        *,
        cell_size: float = 1.0,
        altitude: float = 1.0,
        max_action_time: float = 2.0,
        gains: ControlGains | None = None,
        render_width: int = 640,
        render_height: int = 480,
        render_camera: str = "overview",
        tick_hook: Any = None,
        **task_kwargs: Any,
    ) -> None:
        """`task_kwargs`: obs_mode, reward, max_episode_steps, allow_wait, patch_size, nearest;
        `tick_hook(env)` is called after every controller tick (video frames)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r} (choose from rgb_array)")
        self._setup_agents(MultiTask(map=map, agents=agents, scen=scen, **task_kwargs))
        sc = self.task.scenario
        cfg = SceneConfig(cell_size=cell_size, altitude=altitude)
        self.scene = build_multi_scene(sc.grid, sc.starts, sc.goals, cfg)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.cell_size, self.altitude = cfg.cell_size, cfg.altitude
        self.control_dt = CONTROL_SUBSTEPS * self.model.opt.timestep
        if (
            isinstance(max_action_time, bool)
            or not isinstance(max_action_time, (int, float))
            or not max_action_time >= self.control_dt
        ):
            raise ValueError(
                f"max_action_time must be at least {self.control_dt} s, got {max_action_time!r}"
            )
        self.max_ticks = max(1, round(max_action_time / self.control_dt))
        self._min_ticks = min_ticks(sc.grid, max_action_time, self.control_dt)
        self._movers: MoverTrack | None = None
        if sc.grid.movers:
            self._movers = MoverTrack(sc.grid, self.scene.mover_mocaps, cfg.cell_size)
        self._mover_geoms = self.scene.mover_geoms or {}
        single = self.scene.single
        self.controllers = [
            QuadController(single.model, single.drone_body, gains, self.control_dt)
            for _ in range(self.task.k)
        ]
        self._contype = self.model.geom_contype.copy()
        self._conaffinity = self.model.geom_conaffinity.copy()
        self.render_mode = render_mode
        self.render_size = (render_width, render_height)
        self.render_camera = render_camera
        self._renderer: Any = None
        self.tick_hook = tick_hook
        self.np_random = np.random.default_rng()
        k = self.task.k
        self.cells = np.zeros(k, dtype=np.intp)
        self.goals = np.zeros(k, dtype=np.intp)
        self.present = np.zeros(k, dtype=bool)
        self.dist = np.zeros(k, dtype=np.int64)
        self.steps = 0
        self._targets = np.zeros((k, 3))

    # ------------------------------------------------------------ episode

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        sc = self.task.draw(self.np_random)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        m.geom_contype[:] = self._contype
        m.geom_conaffinity[:] = self._conaffinity
        hover_q, hover_u = self.scene.single.hover_qpos, self.scene.single.hover_ctrl
        for i, (start, goal) in enumerate(zip(sc.starts, sc.goals)):
            x, y = cell_centre(start, self.cell_size)
            d.qpos[7 * i : 7 * i + 7] = hover_q
            d.qpos[7 * i : 7 * i + 3] = (x, y, self.altitude)
            d.ctrl[4 * i : 4 * i + 4] = hover_u
            gx, gy = cell_centre(goal, self.cell_size)
            d.mocap_pos[self.scene.goal_mocaps[i]] = (gx, gy, 0.0)
            self.controllers[i].reset()
        if self._movers is not None:
            self._movers.place(d.mocap_pos, 0)
        mujoco.mj_forward(m, d)
        self.cells = self.task.flat(sc.starts)
        self.goals = self.task.flat(sc.goals)
        self.present[:] = True
        self.dist = self.task.distance(self.cells, self.goals)
        self.steps = 0
        measured = d.qpos.reshape(-1, 7)[: self.task.k, :3].copy()
        obs = self._observe(self.cells, measured, np.ones(self.task.k, dtype=bool))
        return self._reset_dicts(obs, self.cells, self.goals, sim_time=0.0)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        act = self._joint_action(actions)
        k, lk, n = self.task.k, self.task.lookup, self.task.grid.size
        flying = self.present.copy()
        hold = np.zeros(k, dtype=bool)
        targets = np.zeros((k, 3))
        for i in np.flatnonzero(flying):
            x, y = int(lk.x[self.cells[i]]), int(lk.y[self.cells[i]])
            if act[i] == HOVER:
                dx = dy = 0
            else:
                dx, dy = mdp.MOVES[act[i]]
            hold[i] = act[i] == HOVER or not (0 <= x + dx < n and 0 <= y + dy < n)
            tx, ty = cell_centre((x, y) if hold[i] else (x + dx, y + dy), self.cell_size)
            targets[i] = (tx, ty, self.altitude)
        self._targets = targets
        if self._movers is not None:
            self._movers.start(self.steps)
        flight = self._fly(flying, hold, targets)
        code = np.full(k, RESET, dtype=np.int64)
        after = self.cells.copy()
        for i in np.flatnonzero(flying):
            if flight["crash"][i] is not None:
                code[i] = COLLISION
                after[i] = flight["crash_cell"][i]
            elif hold[i]:
                code[i] = MOVE if act[i] == HOVER else OFF_GRID
            else:
                after[i] = self._nearest(flight["pos"][i])
                goal = (
                    flight["settled"][i] and after[i] == self.goals[i] and not flight["unstable"][i]
                )
                code[i] = GOAL if goal else MOVE
        reward, base, d_after = self.task.rewards(code, self.dist, after, self.goals)
        terminated = (code == GOAL) | (code == COLLISION)
        self.cells = np.where(flying, after, self.cells)
        self.dist = np.where(flying, d_after, self.dist)
        self.steps += 1
        timeout = self.steps >= self.task.max_episode_steps
        unstable = flight["unstable"]
        truncated = flying & ~terminated & (unstable | timeout)
        self.present = flying & ~terminated & ~truncated
        for i in np.flatnonzero(flying & ~self.present):
            self._park(i)
        measured = flight["pos"].copy()
        hits = [c or [] for c in flight["crash"]]
        on_pillar = np.isin(after, list(self._pillar_flat()))
        on_mover = np.array([any(h in self.task.mover_names for h in hit) for hit in hits])
        show = flying & ~unstable & ~((code == COLLISION) & (on_pillar | on_mover))
        obs = self._observe(self.cells, measured, show)
        extra = [
            {
                "settled": bool(flight["settled"][i]),
                "unstable": bool(unstable[i]),
                "sim_time": float(self.data.time),
                "action_time": flight["ticks"] * self.control_dt,
            }
            for i in range(k)
        ]
        return self._step_dicts(obs, reward, terminated, truncated, code, after, base, hits, extra)

    # ------------------------------------------------------------ physics of one step

    def _fly(self, flying: np.ndarray, hold: np.ndarray, targets: np.ndarray) -> dict[str, Any]:
        """Fly every flying drone to its target; contacts, settling and tilt per drone."""
        m, d, k = self.model, self.data, self.task.k
        qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
        crash: list[list[str] | None] = [None] * k
        crash_cell = self.cells.copy()
        settled = np.zeros(k, dtype=bool)
        unstable = np.zeros(k, dtype=bool)
        active = flying.copy()
        all_hold = bool(hold[flying].all())
        tilt_limit = math.sin(math.radians(MAX_TILT_DEG) / 2.0) ** 2
        warn_before = self._warnings()
        pos = qpos.reshape(-1, 7)[:k, :3].copy()
        tick = 0
        while True:
            q = qpos.reshape(-1, 7)[:k]
            v = qvel.reshape(-1, 6)[:k]
            pos[active] = q[active, :3]
            if d.ncon:
                self._contacts(active, crash, crash_cell)
            for i in np.flatnonzero(active):
                qi = q[i]
                if qi[4] * qi[4] + qi[5] * qi[5] > tilt_limit or not np.isfinite(qi).all():
                    unstable[i] = True
                e = targets[i] - qi[:3]
                settled[i] = (
                    float(e @ e) < SETTLE_POSITION**2 and float(v[i] @ v[i]) < SETTLE_SPEED**2
                )
            if self._warnings() > warn_before:
                unstable[active] = True
            still = ~unstable & np.array([c is None for c in crash])
            for i in np.flatnonzero(active & ~still):
                self._park(i)
            active &= still
            if not active.any() or tick == self.max_ticks:
                break
            if not all_hold and settled[active].all() and tick >= self._min_ticks:
                break
            for i in np.flatnonzero(active):
                tx, ty, tz = targets[i]
                qi, vi = q[i].tolist(), v[i].tolist()
                ctrl[4 * i : 4 * i + 4] = self.controllers[i].command(
                    qi[0], qi[1], qi[2], qi, vi, tx, ty, tz
                )
            if self._movers is not None:
                self._movers.move(d.mocap_pos, (tick + 1) * self.control_dt)
            mujoco.mj_step(m, d, CONTROL_SUBSTEPS)
            self._hold_parked(flying & ~active)
            tick += 1
            if self.tick_hook is not None:
                self.tick_hook(self)
        settled &= active
        return {
            "crash": crash,
            "crash_cell": crash_cell,
            "settled": settled,
            "unstable": unstable & flying,
            "pos": pos,
            "ticks": tick,
        }

    def _warnings(self) -> int:
        return sum(int(self.data.warning[w].number) for w in _WARNING_IDS)

    def _contacts(self, active: np.ndarray, crash: list, crash_cell: np.ndarray) -> None:
        """Record this tick's contacts of active drones (drone–drone for both drones)."""
        owner = self.scene.geom_drone
        names = self.task.names
        for c in self.data.contact[: self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            d1, d2 = int(owner[g1]), int(owner[g2])
            for mine, other_drone, other_geom in ((d1, d2, g2), (d2, d1, g1)):
                if mine < 0 or not active[mine]:
                    continue
                hits = crash[mine] if crash[mine] is not None else []
                if other_drone >= 0:
                    label = names[other_drone]
                elif other_geom in self._mover_geoms:
                    label = self.task.mover_names[self._mover_geoms[other_geom]]
                elif other_geom in self.scene.pillar_cells:
                    label = PILLAR
                    x, y = self.scene.pillar_cells[other_geom]
                    crash_cell[mine] = y * self.task.grid.size + x
                else:
                    label = FLOOR if self.model.geom(other_geom).name == FLOOR else "geom"
                if label not in hits:
                    hits.append(label)
                crash[mine] = hits
                if label != PILLAR:  # the commanded cell, as in the grid world
                    crash_cell[mine] = self._nearest(self._targets[mine])

    def _park(self, i: int) -> None:
        """Take drone i out of the scene: no collisions, no thrust, parked off the map."""
        geoms = self.scene.drone_geoms[i]
        self.model.geom_contype[geoms] = 0
        self.model.geom_conaffinity[geoms] = 0
        self.data.ctrl[4 * i : 4 * i + 4] = 0.0
        self._hold_parked(np.arange(self.task.k) == i)

    def _hold_parked(self, parked: np.ndarray) -> None:
        for i in np.flatnonzero(parked):
            self.data.qpos[7 * i : 7 * i + 7] = (
                -PARK_DISTANCE - 2.0 * i,
                -PARK_DISTANCE,
                1.0,
                1,
                0,
                0,
                0,
            )
            self.data.qvel[6 * i : 6 * i + 6] = 0.0

    def _nearest(self, p: np.ndarray) -> int:
        n = self.task.grid.size
        x = min(max(round(p[0] / self.cell_size - 0.5), 0), n - 1)
        y = min(max(round(p[1] / self.cell_size - 0.5), 0), n - 1)
        return int(y * n + x)

    def _pillar_flat(self) -> set[int]:
        n = self.task.grid.size
        return {y * n + x for x, y in self.task.grid.obstacles}

    def _observe(self, cells: np.ndarray, measured: np.ndarray, show: np.ndarray) -> np.ndarray:
        """MultiTask's observations with each shown drone's position terms set from `measured`."""
        steps = np.array([self.steps])
        obs = self.task.observe(cells[None], self.present[None], self.goals[None], steps)[0]
        lk, n = self.task.lookup, self.task.grid.size
        for i in np.flatnonzero(show):
            u = measured[i, 0] / self.cell_size - 0.5
            w = measured[i, 1] / self.cell_size - 0.5
            goal: Cell = (int(lk.x[self.goals[i]]), int(lk.y[self.goals[i]]))
            mdp.set_position(obs[i], self.task.obs_mode, u, w, goal, n)
        return obs

    # ------------------------------------------------------------ rendering

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from dronenav_mj.render import MujocoFrames

            w, h = self.render_size
            self._renderer = MujocoFrames(self.model, self.data, w, h, self.render_camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
