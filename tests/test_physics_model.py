"""The MuJoCo assets, the MjSpec scene and the PD controller (real MuJoCo, no mocks)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dronenav_mj.maps import load_map
from dronenav_mj.sim.control import ControlGains, QuadController, allocation_matrix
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


def reference_command(ctrl: QuadController, p, q, v, target) -> np.ndarray:
    """The textbook cascade in numpy (Lee et al. SO(3) error), for the first tick of a law."""
    g = ctrl.gains
    e = np.subtract(target, p)
    acc = np.array([g.kp_xy * e[0], g.kp_xy * e[1], g.kp_z * e[2]]) - np.array(
        [g.kd_xy, g.kd_xy, g.kd_z]
    ) * np.asarray(v[:3])
    if abs(e[2]) < g.integral_zone:
        acc[2] += np.clip(g.ki_z * e[2] * ctrl.dt, -g.max_integral_acc, g.max_integral_acc)
    acc[2] = np.clip(acc[2], -g.max_acc_z, g.max_acc_z)
    h = np.linalg.norm(acc[:2])
    if h > g.max_acc_xy:
        acc[:2] *= g.max_acc_xy / h
    force = ctrl.mass * (acc + [0.0, 0.0, ctrl.gravity])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(q))
    rot = rot.reshape(3, 3)
    thrust = force @ rot[:, 2]
    b3 = force / np.linalg.norm(force)
    b2 = np.cross(b3, [1.0, 0.0, 0.0])
    b2 /= np.linalg.norm(b2)
    rd = np.column_stack([np.cross(b2, b3), b2, b3])
    skew = rd.T @ rot - rot.T @ rd
    e_r = 0.5 * np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    j = np.asarray(ctrl.inertia)
    w = np.asarray(v[3:])
    kr = np.array([g.kr_xy, g.kr_xy, g.kr_z])
    kw = np.array([g.kw_xy, g.kw_xy, g.kw_z])
    torque = j * (-kr * e_r - kw * w)
    forces = ctrl.mixer @ np.concatenate([[thrust], torque])
    return np.clip(forces, ctrl.ctrl_low, ctrl.ctrl_high)


def test_fast_law_matches_numpy_reference(paper_scene) -> None:
    ctrl = QuadController(paper_scene.model, paper_scene.drone_body)
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = rng.uniform(0, 5, 3)
        q = rng.normal(size=4) * [1.0, 0.2, 0.2, 0.2]
        q /= np.linalg.norm(q) * np.sign(q[0])
        v = rng.normal(0, 1, 6)
        target = p + rng.normal(0, 0.6, 3)
        ctrl.reset()
        got = ctrl.command(*p, [*p, *q], list(v), *target)
        want = reference_command(ctrl, p, q, v, target)
        assert np.allclose(got, want, atol=1e-9), (got, want)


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
