"""The MuJoCo scene of a GridMap, built with MjSpec: floor, pillars, goal marker, cameras, drone.

A scene starts from models/world.xml (its look: headlight, free camera, sky, materials) and adds
what the map decides; docs/design.md §3.

World convention: the map's south-west corner is the world origin, x points east, y north, and
cell (x, y) is the square [x·c, (x+1)·c] × [y·c, (y+1)·c] with its centre at
((x + 0.5)·c, (y + 0.5)·c) for cell size c. A world position p is (p / c − 0.5) in *cell units*,
so rounding cell units gives the cell whose centre is nearest.

On a 3D map (a stack of H layers) layer z is flown at `base + (z + ½)·layer_height`, with
`layer_height` the cell size and `base = altitude − ½·layer_height` by default, so layer 0 is
flown at the 2D altitude (1 m, then 2 m, 3 m, ... for the quadrotor's 1 m cells). Each vertical
run of obstacle voxels is one box filling its cells' volume (a run from layer 0 stands on the
floor); 2D maps keep their cylinder pillars.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dronenav_mj.maps import Cell, GridMap, block_name, mover_name, pillar_name, vertical_runs
from dronenav_mj.sim.airframe import DEFAULT_AIRFRAME, get_airframe


def _models_dir() -> Path:
    """models/ of a source checkout, else the copy a wheel installs as dronenav_mj/models."""
    package = Path(__file__).resolve().parents[1]
    source = package.parent / "models"
    return source if (source / "quadrotor.xml").is_file() else package / "models"


MODELS_DIR = _models_dir()
QUADROTOR_XML = MODELS_DIR / "quadrotor.xml"
WORLD_XML = MODELS_DIR / "world.xml"
"""The look of every scene (headlight, free camera, sky, floor, pillar, mover and goal materials)."""
DRONE_PREFIX = "drone/"
DRONE_BODY = DRONE_PREFIX + "quadrotor"
GOAL_BODY = "goal"
FLOOR = "floor"


@dataclass(frozen=True)
class SceneConfig:
    """Geometry of the physics world; None radius/height mean 0.3·cell and altitude + one cell."""

    cell_size: float = 1.0
    altitude: float = 1.0
    pillar_radius: float | None = None
    pillar_height: float | None = None
    timestep: float = 0.002
    airframe: str = DEFAULT_AIRFRAME
    """The drone (`sim.airframe.AIRFRAMES`)."""
    layer_height: float | None = None
    """Height (m) of a layer of a 3D map; None: the cell size."""

    def __post_init__(self) -> None:
        get_airframe(self.airframe)
        for name in ("cell_size", "altitude", "timestep"):
            _check_positive(name, getattr(self, name))
        if self.layer_height is None:
            object.__setattr__(self, "layer_height", self.cell_size)
        _check_positive("layer_height", self.layer_height)
        if self.pillar_radius is None:
            object.__setattr__(self, "pillar_radius", 0.3 * self.cell_size)
        if self.pillar_height is None:
            object.__setattr__(self, "pillar_height", self.altitude + self.cell_size)
        _check_positive("pillar_radius", self.pillar_radius)
        _check_positive("pillar_height", self.pillar_height)
        if self.pillar_radius >= 0.5 * self.cell_size:  # type: ignore[operator]
            raise ValueError(
                f"pillar_radius must be below half the cell size {self.cell_size}, "
                f"got {self.pillar_radius}"
            )
        if self.altitude < 0.3:
            raise ValueError(f"altitude must be at least 0.3 m, got {self.altitude}")
        if self.pillar_height <= self.altitude + 0.1:  # type: ignore[operator]
            raise ValueError(
                f"pillar_height must exceed the altitude {self.altitude} by more than 0.1 m, "
                f"got {self.pillar_height}"
            )


def _check_positive(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


def cell_centre(cell: Cell, cell_size: float = 1.0) -> tuple[float, float]:
    """World (x, y) of a cell's centre."""
    return (cell[0] + 0.5) * cell_size, (cell[1] + 0.5) * cell_size


def to_cell_units(x: float, y: float, cell_size: float = 1.0) -> tuple[float, float]:
    """World (x, y) in cell units: cell (i, j)'s centre is (i, j)."""
    return x / cell_size - 0.5, y / cell_size - 0.5


@dataclass(frozen=True)
class Layers:
    """Where a 3D map's layers are flown: layer z at altitude + z·layer_height (its centre)."""

    altitude: float
    """Flight altitude (m) of layer 0, base + ½·layer_height."""
    layer_height: float
    """Height (m) of one layer."""
    height: int
    """Number of layers H."""

    @classmethod
    def of(cls, grid: GridMap, config: SceneConfig) -> Layers | None:
        """The layers of a 3D map's scene; None for a 2D map."""
        if not grid.height:
            return None
        return cls(config.altitude, float(config.layer_height), grid.height)  # type: ignore[arg-type]

    @property
    def base(self) -> float:
        """Bottom (m) of layer 0."""
        return self.altitude - 0.5 * self.layer_height

    def flight_altitude(self, z: int) -> float:
        """Altitude (m) of the centre of layer z."""
        return self.altitude + z * self.layer_height

    def units(self, height_m: float) -> float:
        """A world height in layer units: layer z's centre is z."""
        return (height_m - self.altitude) / self.layer_height

    def nearest(self, height_m: float) -> int:
        """The layer whose centre is nearest to a world height, clamped to the stack."""
        return int(min(max(round(self.units(height_m)), 0), self.height - 1))

    @property
    def top(self) -> float:
        """Top (m) of the highest layer."""
        return self.base + self.height * self.layer_height


def flight_altitude(cell: Cell, config: SceneConfig) -> float:
    """Altitude (m) at which a cell is flown: the config's, or on a 3D map its layer's centre."""
    if len(cell) == 3:
        return config.altitude + cell[2] * config.layer_height  # type: ignore[operator]
    return config.altitude


def voxel_boxes(
    grid: GridMap, config: SceneConfig
) -> list[tuple[str, tuple[float, float, float], tuple[float, float, float], tuple[Cell, ...]]]:
    """The boxes of a 3D map: per vertical run, (name, centre, half sizes, voxels), in metres.

    A box fills its cells' volume; a run that starts at layer 0 reaches down to the floor.
    """
    layers = Layers.of(grid, config)
    if layers is None:
        return []
    c, h = config.cell_size, layers.layer_height
    boxes = []
    for x, y, z0, z1 in vertical_runs(grid):
        bottom = 0.0 if z0 == 0 else layers.base + z0 * h
        top = layers.base + (z1 + 1) * h
        centre = ((x + 0.5) * c, (y + 0.5) * c, 0.5 * (bottom + top))
        half = (0.5 * c, 0.5 * c, 0.5 * (top - bottom))
        voxels = tuple((x, y, z) for z in range(z0, z1 + 1))
        boxes.append((block_name(x, y, z0, z1), centre, half, voxels))
    return boxes


@dataclass
class Scene:
    """A compiled scene and the ids the physics env needs."""

    model: mujoco.MjModel
    grid: GridMap
    config: SceneConfig
    drone_body: int
    drone_geoms: frozenset[int]
    pillar_cells: dict[int, Cell]
    goal_mocap: int
    hover_qpos: np.ndarray
    hover_ctrl: np.ndarray
    names: dict[int, str] = field(default_factory=dict)
    mover_mocaps: tuple[int, ...] = ()
    """Mocap index of each mover's body (the map's mover order)."""
    block_cells: dict[int, frozenset[Cell]] = field(default_factory=dict)
    """On a 3D map: each box geom's voxels (`pillar_cells` gives its lowest)."""
    layers: Layers | None = None
    """Where a 3D map's layers are flown (None for a 2D map)."""

    def geom_name(self, geom: int) -> str:
        """Name of a geom id (its id as text when unnamed)."""
        return self.names.get(geom) or f"geom{geom}"


def build_spec(grid: GridMap, config: SceneConfig | None = None) -> mujoco.MjSpec:
    """The MjSpec of the whole scene for a map (drone at the start cell, hovering)."""
    cfg = config or SceneConfig()
    spec = mujoco.MjSpec.from_file(str(WORLD_XML))
    spec.modelname = f"dronenav {grid.name or grid.shape_text}"
    spec.option.timestep = cfg.timestep
    # one checker square per cell
    spec.material("floor").texrepeat = [1.0 / cfg.cell_size, 1.0 / cfg.cell_size]
    world = spec.worldbody
    span = grid.size * cfg.cell_size
    cx = cy = 0.5 * span
    world.add_light(
        name="sun",
        pos=[cx, cy, 4.0 * cfg.pillar_height],  # type: ignore[operator]
        dir=[0.3, 0.4, -1.0],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.6, 0.6, 0.6],
        castshadow=True,
    )
    # the checker starts at the plane's centre: put it on a cell corner so squares match cells
    half_cells = math.ceil(grid.size / 2)
    floor_c, floor_half = half_cells * cfg.cell_size, (half_cells + 1) * cfg.cell_size
    world.add_geom(
        name=FLOOR,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        # the third size only spaces the plane's render grid: one square a cell draws the same
        # picture as finer ones, which cost llvmpipe 40% of a frame
        size=[floor_half, floor_half, cfg.cell_size],
        pos=[floor_c, floor_c, 0.0],
        material="floor",
    )
    _add_pillars(spec, grid, cfg)
    _add_boxes(spec, grid, cfg)
    _add_movers(spec, grid, cfg)
    _add_goal(spec, grid, cfg)
    layers = Layers.of(grid, cfg)
    _add_cameras(spec, span, cfg, layers.top if layers else cfg.pillar_height)  # type: ignore[arg-type]
    _attach_drone(spec, grid, cfg)
    return spec


def build_scene(grid: GridMap, config: SceneConfig | None = None) -> Scene:
    """Compile the scene of a map and collect the drone, pillar and goal ids."""
    cfg = config or SceneConfig()
    spec = build_spec(grid, cfg)
    hover_qpos, hover_ctrl = _hover_key(cfg.airframe)
    model = spec.compile()
    drone = model.body(drone_body_name(cfg.airframe)).id
    drone_geoms = frozenset(
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == drone and (model.geom_contype[g] or model.geom_conaffinity[g])
    )
    block_cells: dict[int, frozenset[Cell]] = {}
    if grid.height:
        block_cells = {
            model.geom(name).id: frozenset(voxels) for name, _, _, voxels in voxel_boxes(grid, cfg)
        }
        pillar_cells = {g: min(voxels) for g, voxels in block_cells.items()}
    else:
        pillar_cells = {model.geom(pillar_name(c)).id: c for c in sorted(grid.obstacles)}
    names = {g: model.geom(g).name for g in range(model.ngeom)}
    goal_mocap = int(model.body_mocapid[model.body(GOAL_BODY).id])
    movers = tuple(
        int(model.body_mocapid[model.body(mover_name(i)).id]) for i in range(len(grid.movers))
    )
    return Scene(
        model,
        grid,
        cfg,
        drone,
        drone_geoms,
        pillar_cells,
        goal_mocap,
        hover_qpos,
        hover_ctrl,
        names,
        movers,
        block_cells,
        Layers.of(grid, cfg),
    )


def drone_body_name(airframe: str = DEFAULT_AIRFRAME) -> str:
    """Name of the drone's body in a scene flying that airframe."""
    return DRONE_PREFIX + get_airframe(airframe).body


def _hover_key(airframe: str) -> tuple[np.ndarray, np.ndarray]:
    child = mujoco.MjSpec.from_file(str(MODELS_DIR / get_airframe(airframe).model_file))
    key = next(k for k in child.keys if k.name == "hover")
    return np.array(key.qpos, dtype=np.float64), np.array(key.ctrl, dtype=np.float64)


def _add_pillars(spec: mujoco.MjSpec, grid: GridMap, cfg: SceneConfig) -> None:
    half = 0.5 * cfg.pillar_height  # type: ignore[operator]
    for cell in sorted(grid.obstacles) if not grid.height else ():
        x, y = cell_centre(cell, cfg.cell_size)
        spec.worldbody.add_geom(
            name=pillar_name(cell),
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[cfg.pillar_radius, half, 0.0],
            pos=[x, y, half],
            material="pillar",
        )


def _add_boxes(spec: mujoco.MjSpec, grid: GridMap, cfg: SceneConfig) -> None:
    """A 3D map's obstacle boxes (voxel_boxes), in the pillars' material."""
    for name, centre, half, _ in voxel_boxes(grid, cfg):
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(half),
            pos=list(centre),
            material="pillar",
        )


def _add_movers(spec: mujoco.MjSpec, grid: GridMap, cfg: SceneConfig) -> None:
    """One mocap body per mover (moved by the physics env), a pillar of the static pillars' size."""
    half = 0.5 * cfg.pillar_height  # type: ignore[operator]
    for i, route in enumerate(grid.movers):
        x, y = cell_centre(route[0], cfg.cell_size)
        body = spec.worldbody.add_body(name=mover_name(i), mocap=True, pos=[x, y, 0.0])
        body.add_geom(
            name=mover_name(i),
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[cfg.pillar_radius, half, 0.0],
            pos=[0.0, 0.0, half],
            material="mover",
        )


def _add_goal(spec: mujoco.MjSpec, grid: GridMap, cfg: SceneConfig) -> None:
    """A mocap body (moved at reset) with a pad on the floor and a beacon at flight altitude."""
    x, y = cell_centre(grid.goal, cfg.cell_size)
    lift = flight_altitude(grid.goal, cfg) - cfg.altitude  # a 3D goal's pad floats below it
    body = spec.worldbody.add_body(name=GOAL_BODY, mocap=True, pos=[x, y, lift])
    visual = {"contype": 0, "conaffinity": 0, "group": 2, "material": "goal"}
    body.add_geom(
        name="goal_pad",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.35 * cfg.cell_size, 0.005, 0.0],
        pos=[0.0, 0.0, 0.005],
        **visual,
    )
    body.add_geom(
        name="goal_beacon",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.03, 0.0, 0.0],
        pos=[0.0, 0.0, cfg.altitude],
        **visual,
    )


def _look_at(eye: list[float], target: list[float]) -> list[float]:
    """Quaternion of a camera at `eye` looking at `target`, image x horizontal."""
    f = np.subtract(target, eye, dtype=np.float64)
    f /= np.linalg.norm(f)
    right = np.cross(f, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    mat = np.column_stack([right, up, -f]).ravel()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat)
    return quat.tolist()


def _add_cameras(spec: mujoco.MjSpec, span: float, cfg: SceneConfig, tallest: float) -> None:
    c = 0.5 * span
    fovy = 45.0
    top_h = 1.15 * c / math.tan(math.radians(fovy / 2)) + tallest
    spec.worldbody.add_camera(name="top", pos=[c, c, top_h], quat=[1, 0, 0, 0], fovy=fovy)
    eye = [c, c - 1.05 * span, 0.95 * span + cfg.altitude]
    spec.worldbody.add_camera(
        name="overview", pos=eye, quat=_look_at(eye, [c, c + 0.05 * span, 0.0]), fovy=fovy
    )


def _attach_drone(spec: mujoco.MjSpec, grid: GridMap, cfg: SceneConfig) -> None:
    airframe = get_airframe(cfg.airframe)
    child = mujoco.MjSpec.from_file(str(MODELS_DIR / airframe.model_file))
    child.option.timestep = cfg.timestep  # the scene's rate, not the model file's
    x, y = cell_centre(grid.start, cfg.cell_size)
    z = flight_altitude(grid.start, cfg)
    frame = spec.worldbody.add_frame(pos=[x, y, z - 1.0])  # the body sits at z = 1
    body = frame.attach_body(child.body(airframe.body), DRONE_PREFIX, "")
    # trackcom keeps the offset to the drone and the orientation fixed: a chase view from the south
    offset = [0.0, -2.5 * cfg.cell_size, 1.5 * cfg.cell_size]
    body.add_camera(
        name="chase",
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=offset,
        quat=_look_at(offset, [0.0, 0.0, 0.0]),
        fovy=50.0,
    )


PHYSICS_HZ_RANGE = (100, 2000)
"""Physics rates (Hz) the controller's gains are tested at the ends of."""
CONTROL_HZ_RANGE = (25, 500)
"""Controller rates (Hz) the gains are tested at the ends of."""


def flight_config(
    airframe: str = DEFAULT_AIRFRAME,
    cell_size: float | None = None,
    altitude: float | None = None,
    physics_hz: int = 500,
    control_hz: int = 100,
) -> tuple[SceneConfig, int]:
    """The scene config of a physics env (None: the airframe's scale) and its physics steps per
    controller tick; ValueError for rates outside the supported range or not dividing evenly."""
    frame = get_airframe(airframe)
    for name, value, (lo, hi) in (
        ("physics_hz", physics_hz, PHYSICS_HZ_RANGE),
        ("control_hz", control_hz, CONTROL_HZ_RANGE),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        if not lo <= value <= hi:
            raise ValueError(f"{name} must be in [{lo}, {hi}], got {value!r}")
    if physics_hz % control_hz:
        raise ValueError(
            f"physics_hz must be a multiple of control_hz, got {physics_hz} and {control_hz}"
        )
    config = SceneConfig(
        cell_size=frame.cell_size if cell_size is None else cell_size,
        altitude=frame.altitude if altitude is None else altitude,
        timestep=1.0 / physics_hz,
        airframe=frame.name,
    )
    return config, int(physics_hz // control_hz)
