"""Several copies of a map's physics world in one MjModel, so that one mj_step steps them all.

Each world is the single-env scene of `sim.scene.build_spec`, attached with the name prefix
``w{i}/`` and stripped of what neither moves nor collides (lights, cameras, the goal marker,
visual-only geoms, textures, materials): its drone. The worlds overlap in space, every one at the
single env's coordinates, so each drone's arithmetic is the single env's to the last bit
(floating-point rounding depends on position, so offsetting the worlds would not give that), and
what does not move is the same in every world: world 0's floor and pillars (or boxes) are kept
and shared, the other worlds' dropped, which makes mj_step's kinematics and collision pass
cheaper per drone than one pillar set per world. Collision bitmasks keep the drones apart: world
i's drone geoms have conaffinity ``1 << i`` and contype 0 (drones never touch each other), the
floor and the pillars contype every world's bit, so a drone collides with the pillars, its own
world's movers (contype ``1 << i``) and the floor. That caps a model at MAX_WORLDS worlds.

Layout (checked at build time): world i's free joint is qpos[7i:7i+7] and qvel[6i:6i+6], its
motors are actuators 4i..4i+3, its drone body is body 1 + i.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np

from dronenav_mj.maps import GridMap, mover_name
from dronenav_mj.sim.scene import (
    GOAL_BODY,
    Scene,
    SceneConfig,
    build_scene,
    build_spec,
    drone_body_name,
)

MAX_WORLDS = 31
"""Worlds per model: one collision bit each (contype/conaffinity are 32-bit masks)."""
_PREFIX = re.compile(r"^w\d+/")


@dataclass
class BatchScene:
    """A compiled model of `worlds` copies of one map's world, and the single scene it copies."""

    model: mujoco.MjModel
    worlds: int
    single: Scene
    """The single-env scene of the same map and config (names, pillar cells, hover pose)."""
    drone_bodies: np.ndarray
    """Body id of each world's drone, shape (worlds,)."""
    geom_world: np.ndarray
    """World index of every drone collision geom, -1 for every other geom, shape (ngeom,)."""
    single_geom: np.ndarray
    """The single scene's id of every geom (same name without the world prefix), shape (ngeom,)."""
    movers: int = 0
    """Movers per world: world w's mover i is mocap w·movers + i (bodies after every drone)."""


def build_batch_scene(grid: GridMap, worlds: int, config: SceneConfig | None = None) -> BatchScene:
    """Compile `worlds` collision-separated copies of the map's world into one model."""
    if isinstance(worlds, bool) or not isinstance(worlds, (int, np.integer)):
        raise ValueError(f"worlds must be an integer in 1..{MAX_WORLDS}, got {worlds!r}")
    if not 1 <= worlds <= MAX_WORLDS:
        raise ValueError(f"worlds must be an integer in 1..{MAX_WORLDS}, got {worlds!r}")
    cfg = config or SceneConfig()
    single = build_scene(grid, cfg)
    spec = mujoco.MjSpec()
    spec.modelname = f"dronenav batch x{worlds} {grid.name or f'{grid.size}x{grid.size}'}"
    spec.option.timestep = cfg.timestep
    for w in range(int(worlds)):
        child = _world_spec(grid, cfg, w, keep_static=w == 0, all_bits=(1 << worlds) - 1)
        spec.attach(child, prefix=f"w{w}/", frame=spec.worldbody.add_frame())
    _add_world_movers(spec, grid, cfg, int(worlds))
    model = spec.compile()
    return _index(model, int(worlds), single)


def _add_world_movers(spec: mujoco.MjSpec, grid: GridMap, cfg: SceneConfig, worlds: int) -> None:
    """Every world's mover pillars as mocap bodies after all the drones, world w's bit each."""
    half = 0.5 * cfg.pillar_height  # type: ignore[operator]
    for w in range(worlds):
        for i, route in enumerate(grid.movers):
            x, y = ((route[0][0] + 0.5) * cfg.cell_size, (route[0][1] + 0.5) * cfg.cell_size)
            body = spec.worldbody.add_body(name=f"w{w}/{mover_name(i)}", mocap=True, pos=[x, y, 0])
            body.add_geom(
                name=f"w{w}/{mover_name(i)}",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[cfg.pillar_radius, half, 0.0],
                pos=[0.0, 0.0, half],
                contype=1 << w,
                conaffinity=0,
            )


def _world_spec(
    grid: GridMap, cfg: SceneConfig, w: int, keep_static: bool, all_bits: int
) -> mujoco.MjSpec:
    """The single-env spec reduced to the drone, with world w's collision bits (and, if
    `keep_static`, the floor and pillars that every world collides with)."""
    child = build_spec(grid, cfg)
    for element in [*child.keys, *child.lights, *child.cameras]:
        child.delete(element)
    child.delete(child.body(GOAL_BODY))
    for i in range(len(grid.movers)):  # added after every world's drone (_add_world_movers)
        child.delete(child.body(mover_name(i)))
    bit = 1 << w
    drone_body = child.body(drone_body_name(cfg.airframe))
    for geom in list(child.geoms):
        if geom.contype == 0 and geom.conaffinity == 0:
            child.delete(geom)
            continue
        geom.material = ""
        if geom.parent.name == drone_body.name:
            geom.contype, geom.conaffinity = 0, bit
        elif keep_static:
            geom.contype, geom.conaffinity = all_bits, 0
        else:
            child.delete(geom)
    for element in [*child.materials, *child.textures]:
        child.delete(element)
    return child


def _index(model: mujoco.MjModel, worlds: int, single: Scene) -> BatchScene:
    """Ids of the compiled batch model, after checking its layout and that it copies `single`."""
    name = drone_body_name(single.config.airframe)
    bodies = np.array([model.body(f"w{w}/{name}").id for w in range(worlds)])
    sm = single.model
    sb = single.drone_body
    for w, body in enumerate(bodies):
        joint = model.body_jntadr[body]
        acts = np.flatnonzero(model.site_bodyid[model.actuator_trnid[:, 0]] == body)
        if (
            body != 1 + w
            or model.jnt_qposadr[joint] != 7 * w
            or model.jnt_dofadr[joint] != 6 * w
            or not np.array_equal(acts, np.arange(4 * w, 4 * w + 4))
        ):
            raise RuntimeError(f"unexpected layout of world {w} in the batch model")
        same = (
            model.body_mass[body] == sm.body_mass[sb]
            and np.array_equal(model.body_inertia[body], sm.body_inertia[sb])
            and np.array_equal(model.body_ipos[body], sm.body_ipos[sb])
            and np.array_equal(model.actuator_gear[4 * w : 4 * w + 4], sm.actuator_gear)
            and np.array_equal(model.actuator_ctrlrange[4 * w : 4 * w + 4], sm.actuator_ctrlrange)
        )
        if not same:
            raise RuntimeError(f"world {w}'s drone differs from the single scene's")
    movers = len(single.grid.movers)
    mocaps = [
        int(model.body_mocapid[model.body(f"w{w}/{mover_name(i)}").id])
        for w in range(worlds)
        for i in range(movers)
    ]
    if mocaps != list(range(worlds * movers)):
        raise RuntimeError("unexpected mocap layout of the movers in the batch model")
    if model.nq != 7 * worlds or model.nu != 4 * worlds or model.nmocap != worlds * movers:
        raise RuntimeError("the batch model has joints, actuators or bodies beyond the drones")
    for name in ("timestep", "gravity", "integrator", "cone", "solver", "iterations"):
        if not np.array_equal(getattr(model.opt, name), getattr(sm.opt, name)):
            raise RuntimeError(f"the batch model's option {name} differs from the single scene's")
    world_of = {b: w for w, b in enumerate(bodies.tolist())}
    geom_world = np.array(
        [world_of.get(int(model.geom_bodyid[g]), -1) for g in range(model.ngeom)], dtype=np.intp
    )
    single_geom = np.array(
        [sm.geom(_PREFIX.sub("", model.geom(g).name)).id for g in range(model.ngeom)],
        dtype=np.intp,
    )
    return BatchScene(model, worlds, single, bodies, geom_world, single_geom, movers)
