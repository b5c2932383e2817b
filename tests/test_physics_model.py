"""The MuJoCo assets, the MjSpec scene and the PD controller (real MuJoCo, no mocks)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dronenav_mj.maps import load_map
from dronenav_mj.sim.control import (
    ControlGains,
    QuadController,
    allocation_matrix,
    reference_command,
)
from dronenav_mj.sim.scene import (
    DRONE_BODY,
    MODELS_DIR,
    SceneConfig,
    build_scene,
    cell_centre,
    pillar_name,
    to_cell_units,
)


def warnings(data: mujoco.MjData) -> int:
    return sum(w.number for w in data.warning)


@pytest.fixture(scope="module")
def quad() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(MODELS_DIR / "quadrotor.xml"))


@pytest.fixture(scope="module")
def paper_scene():
    return build_scene(load_map("paper10"))


def test_quadrotor_is_a_small_x_quad(quad: mujoco.MjModel) -> None:
    body = quad.body("quadrotor").id
    assert quad.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert 0.5 <= quad.body_mass[body] <= 1.0
    assert np.all(quad.body_inertia[body] > 0) and np.all(quad.body_inertia[body] < 0.02)
    assert quad.nu == 4
    arms = [np.linalg.norm(quad.site_pos[quad.actuator_trnid[a, 0]][:2]) for a in range(4)]
    assert all(0.1 <= r <= 0.15 for r in arms)
    gear = quad.actuator_gear
    assert np.allclose(gear[:, :3], [0, 0, 1]) and np.allclose(gear[:, 3:5], 0)
    # opposite rotors (FL/BR, FR/BL) spin the same way, neighbours the other way
    assert gear[0, 5] == gear[2, 5] == -gear[1, 5] == -gear[3, 5] != 0
    xy = [quad.site_pos[quad.actuator_trnid[a, 0]][:2] for a in range(4)]
    assert np.allclose(xy[0], -xy[2]) and np.allclose(xy[1], -xy[3])


def test_visual_and_collision_geoms_are_separate(quad: mujoco.MjModel) -> None:
    collide = quad.geom_contype | quad.geom_conaffinity
    assert set(quad.geom_group[collide == 0]) == {2}
    assert set(quad.geom_group[collide != 0]) == {3}
    names = [quad.geom(g).name for g in np.flatnonzero(collide)]
    assert "frame_collision" in names and sum(n.startswith("rotor_") for n in names) == 4


@pytest.mark.parametrize("path", ["quadrotor.xml", "scene.xml"])
def test_hover_keyframe_holds_five_seconds(path: str) -> None:
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / path))
    assert model.opt.timestep == pytest.approx(0.002)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    start = data.qpos[:3].copy()
    mujoco.mj_step(model, data, round(5.0 / model.opt.timestep))
    assert np.linalg.norm(data.qpos[:3] - start) < 0.02
    assert warnings(data) == 0 and data.ncon == 0


def test_scene_places_pillars_goal_cameras_and_drone(paper_scene) -> None:
    model, grid = paper_scene.model, paper_scene.grid
    assert model.opt.timestep == pytest.approx(0.002)
    assert len(paper_scene.pillar_cells) == len(grid.obstacles) == 18
    for cell in grid.obstacles:
        g = model.geom(pillar_name(cell))
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
        assert g.size[0] == pytest.approx(0.3)
        assert np.allclose(g.pos[:2], cell_centre(cell))
        assert g.pos[2] + g.size[1] > 1.0 + 0.5  # top well above the flight altitude
        assert paper_scene.pillar_cells[g.id] == cell
    for name in ("goal_pad", "goal_beacon"):
        g = model.geom(name)
        assert g.contype[0] == 0 and g.conaffinity[0] == 0
    assert {model.camera(i).name for i in range(model.ncam)} == {"overview", "top", "chase"}
    chase = model.camera("chase")
    assert chase.mode[0] == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    assert model.cam_bodyid[chase.id] == model.body(DRONE_BODY).id
    assert paper_scene.drone_geoms == {
        g for g in range(model.ngeom) if model.geom_bodyid[g] == paper_scene.drone_body
    } - {g for g in range(model.ngeom) if model.geom_contype[g] == 0}


def test_cell_convention_round_trips() -> None:
    for cell, size in (((0, 0), 1.0), ((3, 7), 1.0), ((2, 5), 1.5)):
        x, y = cell_centre(cell, size)
        assert to_cell_units(x, y, size) == pytest.approx(cell)
    assert cell_centre((0, 0)) == (0.5, 0.5)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"cell_size": 0.0}, "cell_size"),
        ({"altitude": math.nan}, "altitude"),
        ({"altitude": 0.1}, "altitude"),
        ({"pillar_radius": 0.6}, "pillar_radius"),
        ({"pillar_height": 1.0}, "pillar_height"),
        ({"timestep": -0.002}, "timestep"),
    ],
)
def test_scene_config_rejects_bad_geometry(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        SceneConfig(**kwargs)


def random_flight_state(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A position, near-level free-joint qpos, qvel and a target up to ~1 m away."""
    p = rng.uniform(0, 5, 3)
    q = rng.normal(size=4) * [1.0, 0.2, 0.2, 0.2]
    q /= np.linalg.norm(q) * np.sign(q[0])
    v = rng.normal(0, 1, 6)
    target = p + rng.normal(0, 0.6, 3) * rng.choice([0.1, 1.0])
    return p, np.concatenate([p, q]), v, target


@pytest.mark.parametrize(
    "gains",
    [
        ControlGains(ki_xy=0.0),
        ControlGains(),
        ControlGains(ki_xy=40.0, ki_z=40.0, integral_zone_xy=1.0, integral_speed=2.0),
    ],
)
def test_fast_law_matches_the_reference_law(paper_scene, gains) -> None:
    ctrl = QuadController(paper_scene.model, paper_scene.drone_body, gains)
    rng = np.random.default_rng(0)
    integral = np.zeros(3)
    for _ in range(300):  # one law: the integrals evolve over the ticks
        p, q, v, target = random_flight_state(rng)
        got = ctrl.command(*p, q.tolist(), v.tolist(), *target)
        want, integral = reference_command(ctrl, p, q, v, target, integral)
        assert np.allclose(got, want, atol=1e-9), (got, want)
    assert (integral[:2] != 0).any() == (gains.ki_xy > 0)


def test_integrals_are_clipped_and_frozen_far_from_the_target(paper_scene) -> None:
    g = ControlGains(ki_xy=1000.0, max_integral_acc_xy=2.0)
    ctrl = QuadController(paper_scene.model, paper_scene.drone_body, g)
    hover = [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    state = (1.0, 1.0, 1.0, hover, [0.0] * 6)
    integral = (0.0, 0.0, 0.0)
    for _ in range(50):  # 0.1 m east of the target: x integrates to its clip
        *_, ix, iy, iz = ctrl.law(*state, 1.1, 1.0, 1.0, *integral)
        integral = (ix, iy, iz)
    assert integral == (2.0, 0.0, 0.0)
    *_, ix, iy, iz = ctrl.law(*state, 3.0, 1.0, 1.0, *integral)  # 2 m off: frozen
    assert (ix, iy, iz) == integral


def test_mixer_inverts_the_allocation(paper_scene) -> None:
    ctrl = QuadController(paper_scene.model, paper_scene.drone_body)
    alloc = allocation_matrix(paper_scene.model, paper_scene.drone_body)
    assert np.allclose(alloc @ ctrl.mixer, np.eye(4))
    assert np.allclose(ctrl.hover_forces(), paper_scene.hover_ctrl, atol=1e-3)


def test_controller_rejects_a_layout_it_does_not_know() -> None:
    model = build_scene(load_map("open10")).model
    model.actuator_gear[0, 5] *= -1  # FL now spins like its neighbours
    with pytest.raises(ValueError, match="X layout"):
        QuadController(model, model.body(DRONE_BODY).id)


@pytest.mark.parametrize("bad", [{"kp_xy": -1.0}, {"kd_z": math.inf}, {"ki_z": "1"}])
def test_gains_validate(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        ControlGains(**bad)


def test_closed_loop_hover_in_scene_holds(paper_scene) -> None:
    model = paper_scene.model
    data = mujoco.MjData(model)
    x, y = cell_centre((0, 0))
    data.qpos[:7] = [x, y, 1.0, 1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    ctrl = QuadController(model, paper_scene.drone_body)
    for _ in range(500):
        q, v = data.qpos.tolist(), data.qvel.tolist()
        data.ctrl[:] = ctrl.command(q[0], q[1], q[2], q, v, x, y, 1.0)
        mujoco.mj_step(model, data, 5)
    assert np.linalg.norm(data.qpos[:3] - [x, y, 1.0]) < 0.02
    assert warnings(data) == 0
