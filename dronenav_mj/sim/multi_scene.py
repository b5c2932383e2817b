"""K quadrotors in one map's MuJoCo scene: the single scene with its drone attached K times.

`build_multi_scene` takes the single scene's spec (`sim.scene.build_spec`), removes its drone
and goal marker, and attaches `models/quadrotor.xml` once per drone with `MjSpec` under the
prefixes `drone_0/`, `drone_1/`, ...; drone i's canopy and goal pad share a colour. Drone geoms
collide with each other, the pillars, the movers (the single scene's mocap pillars) and the
floor. Layout (checked): drone i's free joint is
qpos[7i:7i+7], qvel[6i:6i+6], its motors actuators 4i..4i+3. Rotor downwash between drones is
not modelled: MuJoCo applies no aerodynamic force from one body on another.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dronenav_mj.maps import Cell, GridMap, mover_name
from dronenav_mj.sim.scene import (
    DRONE_BODY,
    GOAL_BODY,
    QUADROTOR_XML,
    Scene,
    SceneConfig,
    build_scene,
    build_spec,
    cell_centre,
    pillar_name,
)

COLOURS = (
    (0.85, 0.2, 0.15),
    (0.15, 0.45, 0.9),
    (0.95, 0.75, 0.1),
    (0.2, 0.75, 0.3),
    (0.7, 0.3, 0.85),
    (0.1, 0.8, 0.8),
    (0.95, 0.5, 0.1),
    (0.9, 0.9, 0.9),
)


def drone_prefix(i: int) -> str:
    """Name prefix of drone i's elements."""
    return f"drone_{i}/"


@dataclass
class MultiScene:
    """The compiled K-drone scene and the ids the multi-drone physics env needs."""

    model: mujoco.MjModel
    single: Scene
    """The single-drone scene of the same map (its model sizes the controller)."""
    drone_bodies: np.ndarray
    geom_drone: np.ndarray
    """Drone index of every drone collision geom, -1 for every other geom, shape (ngeom,)."""
    drone_geoms: list[np.ndarray]
    """Collision geom ids of each drone."""
    pillar_cells: dict[int, Cell]
    goal_mocaps: np.ndarray
    mover_mocaps: tuple[int, ...] = ()
    """Mocap index of each mover's body (the map's mover order)."""
    mover_geoms: dict[int, int] | None = None
    """Mover index of each mover geom id."""


def build_multi_scene(
    grid: GridMap,
    starts: tuple[Cell, ...],
    goals: tuple[Cell, ...],
    config: SceneConfig | None = None,
) -> MultiScene:
    """Compile the map's scene with one drone per start cell (and a goal pad per goal)."""
    cfg = config or SceneConfig()
    single = build_scene(grid, cfg)
    spec = build_spec(grid, cfg)
    spec.delete(spec.body(DRONE_BODY))
    spec.delete(spec.body(GOAL_BODY))
    for i, (start, goal) in enumerate(zip(starts, goals)):
        colour = [*COLOURS[i % len(COLOURS)], 1.0]
        child = mujoco.MjSpec.from_file(str(QUADROTOR_XML))
        child.material("canopy").rgba = colour
        x, y = cell_centre(start, cfg.cell_size)
        frame = spec.worldbody.add_frame(pos=[x, y, cfg.altitude - 1.0])
        frame.attach_body(child.body("quadrotor"), drone_prefix(i), "")
        gx, gy = cell_centre(goal, cfg.cell_size)
        pad = spec.worldbody.add_body(name=f"goal_{i}", mocap=True, pos=[gx, gy, 0.0])
        pad.add_geom(
            name=f"goal_pad_{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.3 * cfg.cell_size, 0.005, 0.0],
            pos=[0.0, 0.0, 0.005 + 0.001 * i],
            contype=0,
            conaffinity=0,
            group=2,
            rgba=[*COLOURS[i % len(COLOURS)], 0.6],
        )
    model = spec.compile()
    k = len(starts)
    bodies = np.array([model.body(drone_prefix(i) + "quadrotor").id for i in range(k)])
    geom_drone = np.full(model.ngeom, -1, dtype=np.intp)
    drone_geoms = []
    for i, body in enumerate(bodies):
        ids = [
            g
            for g in range(model.ngeom)
            if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
        ]
        geom_drone[ids] = i
        drone_geoms.append(np.array(ids, dtype=np.intp))
    for i in range(k):
        joint = model.body_jntadr[bodies[i]]
        if (
            model.jnt_qposadr[joint] != 7 * i
            or model.jnt_dofadr[joint] != 6 * i
            or model.actuator(f"{drone_prefix(i)}thrust_fl").id != 4 * i
        ):
            raise AssertionError("unexpected multi-drone model layout")
    pillars = {model.geom(pillar_name(c)).id: c for c in sorted(grid.obstacles)}
    mocaps = np.array([model.body_mocapid[model.body(f"goal_{i}").id] for i in range(k)])
    movers = range(len(grid.movers))
    mover_mocaps = tuple(int(model.body_mocapid[model.body(mover_name(i)).id]) for i in movers)
    mover_geoms = {int(model.geom(mover_name(i)).id): i for i in movers}
    return MultiScene(
        model, single, bodies, geom_drone, drone_geoms, pillars, mocaps, mover_mocaps, mover_geoms
    )
