"""Airframes, rates, drag and the position estimate of the physics world (real MuJoCo)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dronenav_mj.envs.physics import QuadNavEnv
from dronenav_mj.maps import load_map
from dronenav_mj.sim.airframe import AIRFRAMES, ground_effect_gain
from dronenav_mj.sim.control import QuadController
from dronenav_mj.sim.estimate import filter_gain
from dronenav_mj.sim.scene import MODELS_DIR, build_scene, cell_centre, flight_config


def test_cf2_has_the_published_figures() -> None:
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "cf2.xml"))
    body = model.body("cf2").id
    assert model.body_mass[body] == pytest.approx(0.027)
    assert np.allclose(model.body_inertia[body], [1.4e-5, 1.4e-5, 2.17e-5])
    arms = [np.linalg.norm(model.site_pos[model.actuator_trnid[a, 0]][:2]) for a in range(4)]
    assert np.allclose(arms, 0.0397, atol=1e-4)
    weight = 0.027 * -model.opt.gravity[2]
    assert model.actuator_ctrlrange[:, 1].sum() / weight == pytest.approx(2.25, abs=0.01)
    gear = model.actuator_gear
    assert gear[0, 5] == gear[2, 5] == -gear[1, 5] == -gear[3, 5] == pytest.approx(0.0251)


@pytest.mark.parametrize("path", ["cf2.xml", "scene_cf2.xml"])
def test_cf2_hover_keyframe_holds(path: str) -> None:
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / path))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    mujoco.mj_step(model, data, 1000)
    assert np.linalg.norm(data.qpos[:3] - [0.0, 0.0, 1.0]) < 0.02
    assert sum(w.number for w in data.warning) == 0 and data.ncon == 0


@pytest.mark.parametrize("airframe", sorted(AIRFRAMES))
def test_hover_thrust_is_the_weight_over_four(airframe: str) -> None:
    config, _ = flight_config(airframe)
    scene = build_scene(load_map("physics5"), config)
    ctrl = QuadController(scene.model, scene.drone_body, AIRFRAMES[airframe].gains)
    weight = float(scene.model.body_subtreemass[scene.drone_body]) * 9.81
    assert np.allclose(ctrl.hover_forces(), weight / 4, rtol=1e-6)
    assert np.allclose(scene.hover_ctrl, weight / 4, rtol=1e-3)


def step_response(airframe: str, physics_hz: int, control_hz: int) -> tuple[float, float, float]:
    """A one-cell step east from hover: (settle time s, overshoot fraction, final error m)."""
    config, substeps = flight_config(airframe, physics_hz=physics_hz, control_hz=control_hz)
    scene = build_scene(load_map("open10"), config)
    model, data = scene.model, mujoco.MjData(scene.model)
    dt = substeps * model.opt.timestep
    ctrl = QuadController(model, scene.drone_body, AIRFRAMES[airframe].gains, dt)
    x0, y0 = cell_centre((0, 0), config.cell_size)
    z = config.altitude
    data.qpos[:7] = [x0, y0, z, 1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    target = (x0 + config.cell_size, y0, z)
    settled_at, peak = None, 0.0
    for tick in range(round(3.0 / dt)):
        q, v = data.qpos.tolist(), data.qvel.tolist()
        err = math.dist(q[:3], target)
        peak = max(peak, q[0] - target[0])
        if settled_at is None and err < 0.05 and math.hypot(*v[:3]) < 0.1:
            settled_at = tick * dt
        data.ctrl[:] = ctrl.command(q[0], q[1], q[2], q, v, *target)
        mujoco.mj_step(model, data, substeps)
    assert sum(w.number for w in data.warning) == 0
    final = math.dist(data.qpos[:3].tolist(), target)
    return (math.inf if settled_at is None else settled_at), peak / config.cell_size, final


@pytest.mark.parametrize("airframe", sorted(AIRFRAMES))
@pytest.mark.parametrize(
    ("physics_hz", "control_hz"), [(500, 100), (240, 48), (100, 25), (2000, 500)]
)
def test_step_response_settles_at_every_supported_rate(
    airframe: str, physics_hz: int, control_hz: int
) -> None:
    settle, overshoot, final = step_response(airframe, physics_hz, control_hz)
    assert settle < 1.5 and overshoot < 0.1 and final < 0.005, (settle, overshoot, final)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"physics_hz": 50}, "physics_hz"),
        ({"control_hz": 1000}, "control_hz"),
        ({"physics_hz": 500, "control_hz": 60}, "multiple"),
        ({"physics_hz": 500.0}, "physics_hz"),
        ({"airframe": "x500"}, "airframe"),
        ({"drag_xy": -1.0}, "drag_xy"),
    ],
)
def test_bad_airframe_rates_and_drag_are_refused(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        QuadNavEnv("physics5", **kwargs)


def test_cf2_world_is_scaled_to_it_and_flies_the_mdp() -> None:
    env = QuadNavEnv("physics5", airframe="cf2")
    assert (env.cell_size, env.altitude) == (0.3, 0.5)
    assert env.controller.mass == pytest.approx(0.027)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(3)  # east, into a free cell
    assert info["cell"] == (1, 0) and info["settled"] and reward == pytest.approx(-0.1)


def test_drag_is_the_body_frame_linear_law_and_off_by_default() -> None:
    d_xy, d_z = 0.3, 0.9
    env = QuadNavEnv("open10", drag_xy=d_xy, drag_z=d_z)
    env.reset(seed=0)
    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    body = env.scene.drone_body
    env.on_tick = lambda e: seen.append(
        (e.data.xfrc_applied[body, :3].copy(), e.data.qvel[:3].copy(), e.data.qpos[3:7].copy())
    )
    env.step(3)
    assert len(seen) > 10
    for (force, _, _), (_, vel, quat) in zip(seen[1:], seen[:-1]):  # force from the tick's state
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        rot = rot.reshape(3, 3)
        want = -rot @ (np.array([d_xy, d_xy, d_z]) * (rot.T @ vel))
        assert np.allclose(force, want, atol=1e-12)
    assert max(np.linalg.norm(v) for _, v, _ in seen) > 0.5
    plain = QuadNavEnv("open10")
    plain.reset(seed=0)
    plain.step(3)
    assert not plain.data.xfrc_applied.any()


def test_the_estimate_filters_sensor_noise_and_is_exact_without_it() -> None:
    assert filter_gain(0.0, 0.01) == 1.0
    assert 0.0 < filter_gain(0.1, 0.01) < filter_gain(0.01, 0.01) < 1.0
    assert filter_gain(1e-200, 0.01) == 1.0 and 0.999 < filter_gain(1e-9, 0.01) <= 1.0
    assert filter_gain(1e200, 0.01) == 0.0
    errors = {}
    for noise in (0.0, 0.1):
        env = QuadNavEnv("open10", sensor_noise=noise)
        env.reset(seed=1)
        err = []
        for action in (3, 3, 0, 2, 1):
            obs, _, _, _, info = env.step(action)
            est = (obs[0] * 9 + 0.5) * env.cell_size, (obs[1] * 9 + 0.5) * env.cell_size
            err.append(math.dist(est, env.data.qpos[:2].tolist()))
            assert info["settled"]  # the settle test reads the estimate: noise does not hide it
        errors[noise] = max(err)
    assert errors[0.0] < 1e-6 and errors[0.1] < 0.04  # 0.1 m noise, a few cm of estimate error


def test_ground_effect_is_cheeseman_bennett_on_the_thrust_and_off_by_default() -> None:
    assert ground_effect_gain(0.023, 0.023) == pytest.approx(16 / 15)
    assert ground_effect_gain(0.001, 0.023) == ground_effect_gain(0.023, 0.023)  # clamped
    assert 1.0 < ground_effect_gain(0.5, 0.023) < 1.001
    env = QuadNavEnv("open10", airframe="cf2", altitude=0.3, ground_effect=True)
    env.reset(seed=0)
    seen = []
    body = env.scene.drone_body
    env.on_tick = lambda e: seen.append(
        (e.data.xfrc_applied[body, :3].copy(), e.data.ctrl.copy(), e.data.qpos[:7].copy())
    )
    env.step(3)
    for (force, ctrl, _), (_, _, qpos) in zip(seen[1:], seen[:-1]):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, qpos[3:])
        b3 = rot.reshape(3, 3)[:, 2]
        want = (ground_effect_gain(qpos[2], 0.023) - 1.0) * ctrl.sum() * b3
        assert np.allclose(force, want, rtol=1e-9, atol=1e-15) and force[2] > 0
