"""The physics world's rules, as pure functions both physics envs call (docs/design.md §3).

A flight is one grid action flown by the controller; these functions say what it means for the
MDP: the cell a position is in, the outcome of a flight, the clearance to the pillars along it,
the per-step info, and the seeded disturbance draws of an episode and of a flight, in the order
both envs draw them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from dronenav_mj import mdp
from dronenav_mj.maps import Cell, GridMap
from dronenav_mj.sim.airframe import DEFAULT_AIRFRAME
from dronenav_mj.sim.scene import Layers, SceneConfig, flight_config

CONTROL_SUBSTEPS = 5
"""Physics steps per controller tick at the default rates (500 Hz physics, 100 Hz control)."""
SETTLE_POSITION = 0.05
"""A flight has settled within this distance (m) of its target ..."""
SETTLE_SPEED = 0.1
"""... and below this speed (m/s)."""
MAX_TILT_DEG = 80.0
"""A tilt beyond this angle is a physical failure."""
TILT_LIMIT = math.sin(math.radians(MAX_TILT_DEG) / 2.0) ** 2
"""qx² + qy² of the body quaternion at MAX_TILT_DEG."""
GUST_TIME = 1.0
"""Correlation time (s) of the Ornstein–Uhlenbeck gust force."""
CLEARANCE_WINDOW = 3
"""min_clearance looks at pillars within this many cells (Chebyshev) of the action's start."""


def check_scalar(name: str, value: object, upper: float | None = None) -> float:
    """`value` as a finite float >= 0 (and below `upper`), or ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    if upper is not None and value >= upper:
        raise ValueError(f"{name} must be below {upper}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class PhysicsParams:
    """The physics world's settings a run chooses (`--set key=value`), shared by both physics envs.

    The disturbances are off by default and drawn from the env's seeded generators.
    """

    wind: float = 0.0
    """Steady horizontal force (N), in a random direction per episode."""
    gust: float = 0.0
    """Stationary std (N) of an Ornstein–Uhlenbeck horizontal force (GUST_TIME, every tick)."""
    mass_jitter: float = 0.0
    """Mass and inertia scaled by independent factors uniform in [1 − j, 1 + j] per episode."""
    sensor_noise: float = 0.0
    """Std (m) of the Gaussian noise of the position fix, filtered by sim.estimate."""
    max_action_time: float = 2.0
    """Longest flight (s) of one grid action; an off-grid action holds for all of it."""
    cell_size: float | None = None
    """Side of a cell (m); None: the airframe's (checked by SceneConfig)."""
    altitude: float | None = None
    """Flight altitude (m); None: the airframe's (checked by SceneConfig)."""
    airframe: str = DEFAULT_AIRFRAME
    """The drone flown (sim.airframe: quadrotor or cf2)."""
    physics_hz: int = 500
    """Physics rate (Hz)."""
    control_hz: int = 100
    """Controller rate (Hz); physics_hz must be a multiple of it."""
    drag_xy: float = 0.0
    """Linear body drag (N·s/m) across the rotor axis."""
    drag_z: float = 0.0
    """Linear body drag (N·s/m) along the rotor axis."""
    ground_effect: bool = False
    """Extra thrust near the floor (sim.airframe.ground_effect_gain)."""

    def __post_init__(self) -> None:
        for name in ("wind", "gust", "mass_jitter", "sensor_noise", "max_action_time"):
            upper = 1.0 if name == "mass_jitter" else None
            object.__setattr__(self, name, check_scalar(name, getattr(self, name), upper))
        for name in ("drag_xy", "drag_z"):
            object.__setattr__(self, name, check_scalar(name, getattr(self, name)))
        if not isinstance(self.ground_effect, bool):
            raise ValueError(f"ground_effect must be true or false, got {self.ground_effect!r}")

    @classmethod
    def of(cls, arguments: dict[str, Any]) -> PhysicsParams:
        """The params an env constructor was given: its `locals()` named like these fields."""
        return cls(**{f.name: arguments[f.name] for f in fields(cls)})

    def scene_config(self) -> tuple[SceneConfig, int]:
        """The scene config (the airframe's scale where unset) and physics steps per tick."""
        return flight_config(
            self.airframe, self.cell_size, self.altitude, self.physics_hz, self.control_hz
        )


DISTURBANCES = (
    "wind",
    "gust",
    "mass_jitter",
    "sensor_noise",
    "max_action_time",
    "drag_xy",
    "drag_z",
    "ground_effect",
)
"""The PhysicsParams fields both physics envs also show as attributes of their own."""


def max_ticks(params: PhysicsParams, control_dt: float) -> int:
    """Controller ticks of the longest flight, or ValueError when it is shorter than one tick."""
    if params.max_action_time < control_dt:
        raise ValueError(
            f"max_action_time must be at least one controller tick ({control_dt} s), "
            f"got {params.max_action_time!r}"
        )
    return max(1, round(params.max_action_time / control_dt))


# ---------------------------------------------------------------- positions and cells


def nearest_cell(pos: Any, cell_size: float, size: int, layers: Layers | None = None) -> Cell:
    """The cell whose centre is nearest to world position `pos`, clamped to the grid (and the
    stack of `layers` on a 3D map)."""
    n1 = size - 1
    x = min(max(round(pos[0] / cell_size - 0.5), 0), n1)
    y = min(max(round(pos[1] / cell_size - 0.5), 0), n1)
    if layers is not None:
        return int(x), int(y), layers.nearest(pos[2])
    return int(x), int(y)


def observe(
    task: mdp.NavTask,
    cell: Cell,
    goal: Cell,
    step: int,
    measured: Any,
    cell_size: float,
    layers: Layers | None = None,
) -> np.ndarray:
    """A cell's observation at a step, its position terms from `measured` (world m) if given."""
    obs = task.observe(cell, goal, step)
    if measured is not None:
        u = measured[0] / cell_size - 0.5
        w = measured[1] / cell_size - 0.5
        if layers is None:
            mdp.set_position(obs, task.obs_mode, u, w, goal, task.grid.size)
        else:
            v = layers.units(measured[2])
            mdp.set_position(obs, task.obs_mode, u, w, goal, task.grid.size, v, layers.height)
    return obs


class Pillars:
    """Pillar centres of a map, for the clearance of a flight to the nearest pillar surface."""

    def __init__(self, centres: dict[Cell, tuple[float, float]], radius: float) -> None:
        self.centres, self.radius = centres, float(radius)
        self._near: dict[Cell, np.ndarray] = {}

    def near(self, start: Cell) -> np.ndarray:
        """(k, 2) centres of the pillars within CLEARANCE_WINDOW cells of `start` (cached)."""
        near = self._near.get(start)
        if near is None:
            r = CLEARANCE_WINDOW
            near = np.array(
                [
                    xy
                    for c, xy in self.centres.items()
                    if abs(c[0] - start[0]) <= r and abs(c[1] - start[1]) <= r
                ],
                dtype=np.float64,
            ).reshape(-1, 2)
            self._near[start] = near
        return near

    def clearance(self, start: Cell, xs: Any, ys: Any, zs: Any = None) -> float:
        """Smallest horizontal distance from the drone centre to a pillar surface over a path
        that began in `start` (inf when no pillar is near); `zs` is for Boxes' signature."""
        near = self.near(start)
        if not len(near):
            return math.inf
        xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
        return math.sqrt(min_square_distance(xs, ys, near)) - self.radius


@njit(cache=True)
def min_square_distance(xs: np.ndarray, ys: np.ndarray, centres: np.ndarray) -> float:
    """min over points i and centres k of (x_i − c_k,x)² + (y_i − c_k,y)² (inf without points)."""
    best = np.inf
    for i in range(xs.size):
        for k in range(centres.shape[0]):
            dx, dy = xs[i] - centres[k, 0], ys[i] - centres[k, 1]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
    return best


class Boxes:
    """A 3D map's obstacle boxes, for the clearance of a flight to the nearest box surface."""

    def __init__(self, boxes: list[tuple[Any, Any, Any, tuple[Cell, ...]]]) -> None:
        self.boxes = [(voxels[0][:2], np.subtract(c, h), np.add(c, h)) for _, c, h, voxels in boxes]
        self._near: dict[Cell, tuple[np.ndarray, np.ndarray]] = {}

    def near(self, start: Cell) -> tuple[np.ndarray, np.ndarray]:
        """(k, 3) lower and upper corners of the boxes within CLEARANCE_WINDOW cells (cached)."""
        key = start[:2]
        near = self._near.get(key)
        if near is None:
            r = CLEARANCE_WINDOW
            chosen = [
                (lo, hi)
                for (x, y), lo, hi in self.boxes
                if abs(x - key[0]) <= r and abs(y - key[1]) <= r
            ]
            lo = np.array([c[0] for c in chosen], dtype=np.float64).reshape(-1, 3)
            hi = np.array([c[1] for c in chosen], dtype=np.float64).reshape(-1, 3)
            near = self._near[key] = (lo, hi)
        return near

    def clearance(self, start: Cell, xs: Any, ys: Any, zs: Any = None) -> float:
        """Smallest distance from the drone centre to a box surface over a path that began in
        `start` (inf when no box is near)."""
        lo, hi = self.near(start)
        if not len(lo):
            return math.inf
        pts = np.stack([np.asarray(xs), np.asarray(ys), np.asarray(zs)], axis=1)
        return float(box_distance(lo, hi, pts).min())


def box_distance(lo: np.ndarray, hi: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each of (m, 3) points to the nearest of the boxes with (k, 3) corners."""
    p = np.asarray(points, dtype=np.float64)[:, None, :]
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.sqrt((gap * gap).sum(axis=2)).min(axis=1, initial=np.inf)


# ---------------------------------------------------------------- one flight's outcome


class Flight(NamedTuple):
    """What one grid action did in the physics world."""

    ticks: int
    settled: bool
    other: int | None
    """Geom the drone touched first (a pillar preferred), or None."""
    unstable: bool
    position: tuple[float, float, float]
    measured: tuple[float, float, float]
    tracking_error: float
    min_clearance: float


FROZEN = Flight(0, False, None, True, (math.nan,) * 3, (math.nan,) * 3, math.nan, math.nan)
"""The flight of a step after a physical failure: nothing moves."""


def flight_target(before: Cell, action: int, grid: GridMap) -> tuple[Cell, bool]:
    """The cell an action flies to and whether it is refused as off-grid (then it holds `before`)."""
    if grid.height:
        nxt = tuple(c + d for c, d in zip(before, mdp.MOVES_3D[action]))
        off_grid = not grid.in_bounds(nxt)
        return (before if off_grid else nxt), off_grid
    dx, dy = mdp.MOVES[action] if action != mdp.HOVER else (0, 0)
    nxt = (before[0] + dx, before[1] + dy)
    off_grid = not grid.in_bounds(nxt)
    return (before if off_grid else nxt), off_grid


def tracking_error(target: Any, position: Any) -> float:
    """Distance (m) from the drone to its target."""
    (tx, ty, tz), (px, py, pz) = target, position
    return math.sqrt((tx - px) ** 2 + (ty - py) ** 2 + (tz - pz) ** 2)


def flight_outcome(
    flight: Flight,
    before: Cell,
    target: Cell,
    goal: Cell,
    off_grid: bool,
    pillar_cells: dict[int, Cell],
    mover_geoms: Collection[int],
    cell_size: float,
    size: int,
    layers: Layers | None = None,
    blocks: dict[int, frozenset[Cell]] | None = None,
) -> tuple[str, Cell]:
    """The MDP outcome of a flight and the cell it reports.

    A failure keeps the cell; a contact is a collision reported in the pillar's cell, the
    commanded cell for a mover (as the grid world does), the nearest cell for anything else;
    the goal needs the drone settled in the goal cell. On a 3D map (`layers`) a box holds a
    vertical run of voxels (`blocks`): a hit reports the commanded cell when it is in the box,
    else the box's voxel nearest to the drone.
    """
    if flight.unstable:
        return (mdp.OFF_GRID if off_grid else mdp.MOVE), before
    if flight.other is not None:
        if flight.other in mover_geoms:
            return mdp.COLLISION, target
        pillar = pillar_cells.get(flight.other)
        if pillar is not None and blocks:
            run = blocks[flight.other]
            z = layers.nearest(flight.position[2]) if layers is not None else 0
            pillar = target if target in run else min(run, key=lambda c: abs(c[2] - z))
        return mdp.COLLISION, pillar or nearest_cell(flight.position, cell_size, size, layers)
    if off_grid:
        return mdp.OFF_GRID, before
    cell = nearest_cell(flight.position, cell_size, size, layers)
    if flight.settled and cell == goal:
        return mdp.GOAL, cell
    return mdp.MOVE, cell


def flight_info(
    flight: Flight, substeps: int, control_dt: float, geom_name: Callable[[int], str]
) -> dict[str, Any]:
    """The physics keys of a step's info (sim_time aside)."""
    collision_with = None
    if flight.other is not None and not flight.unstable:
        collision_with = geom_name(flight.other)
    return {
        "physics_steps": flight.ticks * substeps,
        "action_time": flight.ticks * control_dt,
        "tracking_error": flight.tracking_error,
        "settled": flight.settled,
        "min_clearance": flight.min_clearance,
        "unstable": flight.unstable,
        "collision_with": collision_with,
    }


def reported_position(
    flight: Flight, outcome: str, after: Cell, obstacles: Any, mover_geoms: Collection[int]
) -> Any:
    """The measured position the step's observation shows, or None for the plain cell's.

    After a failure, and after a pillar or mover hit (which reports that cell, as the grid
    world does), the observation is the cell's own.
    """
    hit = outcome == mdp.COLLISION and (after in obstacles or flight.other in mover_geoms)
    return None if flight.unstable or hit else flight.measured


# ---------------------------------------------------------------- seeded draws


class EpisodeDraws(NamedTuple):
    """An episode's disturbances; None where that disturbance is off (nothing was drawn)."""

    mass_scale: Any
    inertia_scale: Any
    wind_xy: tuple[float, float] | None
    gust_xy: tuple[float, float] | None


def draw_episode(rng: np.random.Generator, params: PhysicsParams) -> EpisodeDraws:
    """Mass and inertia factors, wind force and initial gust force, drawn in that order."""
    mass = inertia = wind_xy = gust_xy = None
    if params.mass_jitter:
        u = rng.uniform(-params.mass_jitter, params.mass_jitter, size=2)
        mass, inertia = 1.0 + u[0], 1.0 + u[1]
    if params.wind:
        angle = rng.uniform(0.0, 2.0 * math.pi)
        wind_xy = (params.wind * math.cos(angle), params.wind * math.sin(angle))
    if params.gust:
        gx, gy = rng.normal(0.0, params.gust, size=2).tolist()
        gust_xy = (gx, gy)
    return EpisodeDraws(mass, inertia, wind_xy, gust_xy)


def measure(rng: np.random.Generator, sensor_noise: float, pos: list[float]) -> list[float]:
    """A position fix as the sensor reads it (one draw of 3 normals when there is noise)."""
    if not sensor_noise:
        return [pos[0], pos[1], pos[2]]
    nx, ny, nz = rng.normal(0.0, sensor_noise, size=3).tolist()
    return [pos[0] + nx, pos[1] + ny, pos[2] + nz]


def draw_flight(
    rng: np.random.Generator, params: PhysicsParams, control_dt: float, ticks: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A flight's sensor noise (ticks + 1, 3) and OU gust increments (ticks, 2), in that order."""
    noise = gusts = None
    if params.sensor_noise:
        noise = rng.normal(0.0, params.sensor_noise, size=(ticks + 1, 3))
    if params.gust:
        # increments whose stationary standard deviation is `gust`
        scale = params.gust * math.sqrt(2.0 * control_dt / GUST_TIME)
        gusts = rng.normal(0.0, scale, size=(ticks, 2))
    return noise, gusts


def gust_decay(control_dt: float) -> float:
    """Factor of the OU gust force per controller tick."""
    return 1.0 - control_dt / GUST_TIME
