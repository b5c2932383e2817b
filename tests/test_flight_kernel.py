"""The compiled tick loop (sim.flight_kernel) against the Python loop it replaced, bit for bit.

`PythonLoopEnv._fly` is QuadNavEnv's flight loop as it was in Python before the compiled loop
(main at 883e9bb), reading the same carried state, with the control law interpreted
(`control.law.py_func`, the source of the Python law it replaced); every flight of QuadNavEnv
must equal it exactly: the per-tick trajectory, every info value, observations and rewards. The
compiled law equals itself interpreted and the numpy rows of BatchQuadController bit for bit.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dronenav_mj import mdp
from dronenav_mj.envs import QuadNavEnv
from dronenav_mj.maps import astar_path, path_actions
from dronenav_mj.sim import control, rules
from dronenav_mj.sim import flight_kernel as kernel
from dronenav_mj.sim.batch_control import BatchQuadController
from dronenav_mj.sim.control import ControlGains, QuadController, RowLaw, law_constants
from dronenav_mj.sim.mjc import mute_timers, scalar_views
from dronenav_mj.sim.rules import Flight


class PythonLoopEnv(QuadNavEnv):
    """QuadNavEnv flying its ticks in the Python loop of 883e9bb (the reference)."""

    def _fly(self, tx: float, ty: float, tz: float, hold: bool) -> Flight:
        m, d = self.model, self.data
        step, law = mujoco.mj_step, interpreted_law(self.controller)
        qpos_list, qvel_list, ctrl, xfrc = d.qpos.tolist, d.qvel.tolist, d.ctrl, self._xfrc
        hook, max_ticks, min_ticks = self.on_tick, self.max_ticks, self._min_ticks
        movers, mocap_pos, dt = self._movers, d.mocap_pos, self.control_dt
        substeps = self.substeps
        warn_before = int(self._warning_numbers.sum())
        settle_p2, settle_v2 = rules.SETTLE_POSITION**2, rules.SETTLE_SPEED**2
        tilt_limit = rules.TILT_LIMIT
        noise, gusts = rules.draw_flight(self.np_random, self.params, self.control_dt, max_ticks)
        noise = None if noise is None else noise.tolist()
        gusts = None if gusts is None else gusts.tolist()
        gain, half_dt = self._spec[kernel.FlightSpec._fields.index("gain")], 0.5 * dt
        drag_xy, drag_dz = self.drag_xy, self.drag_z - self.drag_xy
        ground, rotor_r = self.ground_effect, self._rotor_radius
        aero = bool(drag_xy or drag_dz or ground)
        state = self._state
        hx, hy, hz = state[kernel.HX : kernel.HX + 3].tolist()
        ix, iy, iz = state[kernel.IX : kernel.IX + 3].tolist()
        lvx = lvy = lvz = 0.0
        gx, gy = state[kernel.GX : kernel.GX + 2].tolist()
        wind_x, wind_y = self._wind_xy
        decay = rules.gust_decay(self.control_dt)
        xs: list[float] = []
        ys: list[float] = []
        zs: list[float] = []
        ts: list[float] = []
        settled = tilted = False
        other = None
        tick = 0
        while True:
            q = qpos_list()
            v = qvel_list()
            px, py, pz, qw, qx, qy, qz = q
            xs.append(px)
            ys.append(py)
            zs.append(pz)
            ts.append(d.time)
            if noise is None:
                mx, my, mz = px, py, pz
            else:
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
                other = self._drone_contact()
                if other is not None:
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
            f0, f1, f2, f3, ix, iy, iz = law(mx, my, mz, q, v, tx, ty, tz, ix, iy, iz)
            ctrl[0], ctrl[1], ctrl[2], ctrl[3] = f0, f1, f2, f3
            if movers is not None:
                movers.move(mocap_pos, (tick + 1) * dt)
            if gusts is not None:
                ux, uy = gusts[tick]
                gx = gx * decay + ux
                gy = gy * decay + uy
            if aero:
                b3x, b3y = 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx)
                b3z = 1.0 - 2.0 * (qx * qx + qy * qy)
                along = drag_dz * (b3x * v[0] + b3y * v[1] + b3z * v[2])
                fx = wind_x + gx
                fy = wind_y + gy
                fz = 0.0
                fx -= drag_xy * v[0] + along * b3x
                fy -= drag_xy * v[1] + along * b3y
                fz -= drag_xy * v[2] + along * b3z
                if ground:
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
        state[kernel.GX : kernel.GX + 2] = gx, gy
        state[kernel.HX : kernel.HX + 3] = mx, my, mz
        state[kernel.IX : kernel.IX + 3] = ix, iy, iz
        if self.record_trajectory:
            self._trajectory = np.array([ts, xs, ys, zs], dtype=np.float64).T
        unstable = (
            tilted
            or int(self._warning_numbers.sum()) > warn_before
            or not all(math.isfinite(value) for value in q)
        )
        return Flight(
            ticks=tick,
            settled=settled and not unstable,
            other=other,
            unstable=unstable,
            position=(px, py, pz),
            measured=(mx, my, mz),
            tracking_error=rules.tracking_error((tx, ty, tz), (px, py, pz)),
            min_clearance=self._pillars.clearance(self._cell, xs, ys, zs),
        )


def interpreted_law(controller: QuadController) -> RowLaw:
    """QuadController.law with the law run by the Python interpreter instead of compiled."""
    k, python = law_constants(controller), control.law.py_func

    def row_law(px, py, pz, q, v, tx, ty, tz, ix, iy, iz):  # noqa: ANN001, ANN202
        return python(k, px, py, pz, *q[3:], *v, tx, ty, tz, ix, iy, iz)

    return row_law


def flights(cls: type, actions: list[int], **kwargs: object) -> list[tuple]:
    """Every step of `actions` (reset after an episode ends), trajectory included."""
    env = cls(record_trajectory=True, **kwargs)
    env.reset(seed=3)
    steps = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        steps.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            env.reset()
    env.close()
    return steps


def assert_same_steps(a: list[tuple], b: list[tuple]) -> None:
    """Bit for bit: observations, rewards, flags and every info value (trajectory included)."""
    assert len(a) == len(b)
    for (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) in zip(a, b):
        assert oa.tobytes() == ob.tobytes() and (ra, ta, ua) == (rb, tb, ub)
        assert ia.keys() == ib.keys()
        for key, value in ia.items():
            if isinstance(value, np.ndarray):
                assert value.tobytes() == ib[key].tobytes(), key
            elif isinstance(value, float) and math.isnan(value):
                assert math.isnan(ib[key]), key
            else:
                assert value == ib[key], key


DISTURBED = {
    "wind": 1.0,
    "gust": 0.4,
    "sensor_noise": 0.03,
    "mass_jitter": 0.1,
    "drag_xy": 0.05,
    "drag_z": 0.08,
    "ground_effect": True,
}


@pytest.mark.parametrize("airframe", ["quadrotor", "cf2"])
@pytest.mark.parametrize("disturbed", [False, True])
def test_compiled_loop_flies_the_python_loop_bit_for_bit(airframe: str, disturbed: bool) -> None:
    """paper10's A* path, then 24 random actions (collisions, off-grid holds, goal episodes)."""
    kwargs = {"map": "paper10", "airframe": airframe, **(DISTURBED if disturbed else {})}
    if airframe == "cf2" and disturbed:
        kwargs.update(wind=0.03, gust=0.01, drag_xy=5.56e-3, drag_z=6.25e-3)
    grid = QuadNavEnv(**kwargs).grid
    actions = path_actions(astar_path(grid)) + np.random.default_rng(1).integers(0, 4, 24).tolist()
    compiled, python = (
        flights(QuadNavEnv, actions, **kwargs),
        flights(PythonLoopEnv, actions, **kwargs),
    )
    assert_same_steps(compiled, python)
    assert any(step[4]["is_success"] for step in compiled)
    assert any(step[4]["collision"] or step[4]["off_grid"] for step in compiled)


def test_movers_hooks_and_wait_fly_the_python_loop_bit_for_bit() -> None:
    """On a mover map, with a per-tick hook (one compiled call a tick) and the hover action."""
    seen: dict[type, list[float]] = {QuadNavEnv: [], PythonLoopEnv: []}
    runs = []
    for cls in seen:
        runs.append(
            flights(
                cls,
                [0, 1, 4, 2, 3, 3, 0, 1, 1, 2],
                map="paper10-movers",
                allow_wait=True,
                on_tick=lambda env, out=seen[cls]: out.append(float(env.data.ctrl.sum())),
            )
        )
    assert_same_steps(*runs)
    assert seen[QuadNavEnv] == seen[PythonLoopEnv] and len(seen[QuadNavEnv]) > 100


@pytest.mark.parametrize("airframe", ["quadrotor", "cf2"])
def test_compiled_law_is_the_interpreted_and_the_numpy_law_bit_for_bit(airframe: str) -> None:
    env = QuadNavEnv("physics5", airframe=airframe)
    rng = np.random.default_rng(0)
    n = 64  # BatchQuadController's array path (not its per-row scalar path)
    for gains in (None, ControlGains(max_acc_xy=0.0, ki_z=40.0)):
        ctrl = QuadController(env.model, env.scene.drone_body, gains, env.control_dt)
        batch = BatchQuadController(env.model, env.scene.drone_body, gains, env.control_dt)
        k, python = law_constants(ctrl), interpreted_law(ctrl)
        pos = rng.uniform(0.0, 3.0, (n, 3))
        quat = rng.normal(size=(n, 4)) * np.c_[np.ones(n), rng.uniform(0.0, 1.0, (n, 3))]
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        qpos = np.c_[pos, quat]
        qvel = rng.normal(0.0, 1.0, (n, 6)) * rng.uniform(0.0, 2.0, (n, 1))
        target = pos + rng.normal(0.0, 0.3, (n, 3)) * rng.uniform(0.0, 5.0, (n, 1))
        integral = rng.normal(0.0, 2.0, (n, 3))
        rows = integral.copy()
        forces = batch.command(pos, qpos, qvel, target, rows)
        for j in range(n):
            args = (*pos[j].tolist(), qpos[j].tolist(), qvel[j].tolist(), *target[j].tolist())
            want = python(*args, *integral[j].tolist())
            assert ctrl.law(*args, *integral[j].tolist()) == want
            assert (
                control.law(k, *args[:3], *args[3][3:], *args[4], *args[5:], *integral[j]) == want
            )
            assert (*forces[:, j].tolist(), *rows[j].tolist()) == want


def test_scalar_views_follow_ncon_and_time() -> None:
    env = QuadNavEnv("physics5")
    env.reset(seed=0)
    ncon, time = scalar_views(env.data)
    mujoco.mj_step(env.model, env.data, 3)
    assert time[0] == env.data.time > 0.0
    env.data.qpos[2] = 0.01  # on the floor
    mujoco.mj_forward(env.model, env.data)
    assert ncon[0] == env.data.ncon > 0
    _, _, _, _, info = env.step(mdp.UP)
    assert info["collision"] and info["collision_with"] is not None


def test_muted_timers_fly_the_same_and_read_no_clock() -> None:
    actions = path_actions(astar_path(QuadNavEnv("physics5").grid))
    timed = flights(QuadNavEnv, actions, map="physics5")
    mute_timers()
    try:
        muted = flights(QuadNavEnv, actions, map="physics5")
        env = QuadNavEnv("physics5")
        env.reset(seed=0)
        env.step(actions[0])
        step = env.data.timer[mujoco.mjtTimer.mjTIMER_STEP]
        assert step.number > 0 and step.duration == 0.0
    finally:
        mute_timers(False)
    assert_same_steps(timed, muted)
    env.reset(seed=0)
    env.step(actions[0])
    assert env.data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration > 0.0
