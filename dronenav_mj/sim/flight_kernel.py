"""The physics step's tick loop compiled with numba: controller law, estimate, forces, checks, mj_step.

`fly_ticks` runs one drone's controller ticks as QuadNavEnv's flight loop defines them (the
rules of `sim.rules`, the law of `sim.control`, the estimate of `sim.estimate`, the forces of
`external_force`), calling MuJoCo's `mj_step` through its C address (`sim.mjc`) without the GIL,
and reading and writing the drone's state through numpy views of its MjData. Every operation is
the scalar Python law's, in its order and without fast-math, so a flight is the Python flight
bit for bit (tests/test_flight_kernel.py compares whole flights with that loop, interpreted).

The loop leaves to Python what only Python can do: a tick with a contact (`CONTACT`: the env
names the geom touched and, if it is not the drone's, resumes the tick with `resume=True`) and,
when the env has an `on_tick` hook, every tick (`one_tick=True` returns `TICKED` after it).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from dronenav_mj.sim.control import law
from dronenav_mj.sim.mjc import MJ_STEP
from dronenav_mj.sim.movers import MOVER_TIME

# what fly_ticks returned
ENDED = 0
"""Settled (and free to end), or at the time cap."""
TILTED = 1
"""Tilted beyond rules.TILT_LIMIT."""
CONTACT = 2
"""The drone's world has a contact at this tick: Python names it, then ends or resumes."""
TICKED = 3
"""One tick flown (`one_tick`): Python runs its hook, then calls again for the next tick."""

# the carried state's entries: estimate, integrals, last velocity, gust, measured position
STATE_SIZE = 14
HX, IX, LVX, GX, MX = 0, 3, 6, 9, 11


class FlightSpec(NamedTuple):
    """The constants of one flight, as the float array the loops read (`spec.array()`)."""

    tx: float
    ty: float
    tz: float
    hold: float
    """1: an off-grid action holds its cell for the whole time (never ends settled)."""
    min_ticks: float
    max_ticks: float
    substeps: float
    gain: float
    """The estimate's filter gain (sim.estimate)."""
    half_dt: float
    drag_xy: float
    drag_dz: float
    """drag_z − drag_xy."""
    ground: float
    """1: ground effect on."""
    rotor_radius: float
    wind_x: float
    wind_y: float
    decay: float
    """The gust's decay per tick (rules.gust_decay)."""
    dt: float
    settle_p2: float
    settle_v2: float
    tilt_limit: float
    noisy: float
    """1: sensor noise (the estimate filters `noise`), 0: the estimate is the true position."""
    gusty: float
    """1: gust increments `gusts` drive the gust force."""
    movers: float
    """1: a mover map (fly_pool; fly_ticks reads its mover ids)."""

    def array(self) -> np.ndarray:
        """The spec as fly_ticks reads it."""
        return np.array(self, dtype=np.float64)


TARGET = FlightSpec._fields.index("tx")
"""Where tx, ty, tz and hold start in a spec array (set per flight)."""
WIND = FlightSpec._fields.index("wind_x")
"""Where wind_x and wind_y start in a spec array (set per episode)."""


@njit(nogil=True, cache=True)
def external_force(f, q, v, thrust, wind_x, wind_y, gx, gy, drag_xy, drag_dz, ground, rotor_r):  # noqa: ANN001, ANN201
    """Wind + gust, linear body drag −R·D·Rᵀ·v and the ground effect's extra thrust into f[:3]."""
    qw, qx, qy, qz = q[3], q[4], q[5], q[6]
    b3x, b3y = 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx)
    b3z = 1.0 - 2.0 * (qx * qx + qy * qy)
    along = drag_dz * (b3x * v[0] + b3y * v[1] + b3z * v[2])
    fx = wind_x + gx
    fy = wind_y + gy
    fz = 0.0
    fx -= drag_xy * v[0] + along * b3x
    fy -= drag_xy * v[1] + along * b3y
    fz -= drag_xy * v[2] + along * b3z
    if ground:  # ground_effect_gain of the hub height, on the thrust along b3
        height = q[2] if q[2] > rotor_r else rotor_r
        ratio = rotor_r / (4.0 * height)
        ratio *= ratio
        extra = (1.0 / (1.0 - ratio) - 1.0) * thrust
        fx += extra * b3x
        fy += extra * b3y
        fz += extra * b3z
    f[0], f[1], f[2] = fx, fy, fz


@njit(nogil=True, cache=True)
def smoothstep(u):  # noqa: ANN001, ANN201
    """sim.movers.smoothstep."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


@njit(nogil=True, cache=True)
def fly_ticks(  # noqa: ANN201
    model: int,
    data: int,
    qpos,  # noqa: ANN001
    qvel,  # noqa: ANN001
    ctrl,  # noqa: ANN001
    xfrc,  # noqa: ANN001
    ncon,  # noqa: ANN001
    time,  # noqa: ANN001
    mocap,  # noqa: ANN001
    movers,  # noqa: ANN001
    mover_from,  # noqa: ANN001
    mover_to,  # noqa: ANN001
    k,  # noqa: ANN001
    spec,  # noqa: ANN001
    state,  # noqa: ANN001
    noise,  # noqa: ANN001
    gusts,  # noqa: ANN001
    path,  # noqa: ANN001
    tick: int,
    resume: bool,
    one_tick: bool,
):
    """Fly ticks from `tick` until the flight ends or Python is needed: (what, tick, settled).

    `state` (STATE_SIZE) carries the estimate, integrals, last velocity, gust and measured
    position between calls and actions; `path[t]` gets (time, x, y, z) at the start of tick t.
    """
    tx, ty, tz = spec[0], spec[1], spec[2]
    hold, min_ticks, max_ticks, substeps = spec[3] > 0.0, int(spec[4]), int(spec[5]), int(spec[6])
    gain, half_dt, drag_xy, drag_dz = spec[7], spec[8], spec[9], spec[10]
    ground, rotor_r, wind_x, wind_y, decay = spec[11] > 0.0, spec[12], spec[13], spec[14], spec[15]
    dt, settle_p2, settle_v2, tilt_limit = spec[16], spec[17], spec[18], spec[19]
    noisy, gusty = spec[20] > 0.0, spec[21] > 0.0
    aero = drag_xy != 0.0 or drag_dz != 0.0 or ground
    hx, hy, hz = state[HX], state[HX + 1], state[HX + 2]
    ix, iy, iz = state[IX], state[IX + 1], state[IX + 2]
    lvx, lvy, lvz = state[LVX], state[LVX + 1], state[LVX + 2]
    gx, gy = state[GX], state[GX + 1]
    mx, my, mz = state[MX], state[MX + 1], state[MX + 2]
    what = ENDED
    settled = False
    while True:
        px, py, pz, qx, qy = qpos[0], qpos[1], qpos[2], qpos[4], qpos[5]
        vx, vy, vz = qvel[0], qvel[1], qvel[2]
        if not resume:
            path[tick, 0], path[tick, 1], path[tick, 2], path[tick, 3] = time[0], px, py, pz
            if not noisy:
                mx, my, mz = px, py, pz
            else:  # the position estimate (sim.estimate): odometry, then the noisy fix
                if tick:
                    hx += half_dt * (vx + lvx)
                    hy += half_dt * (vy + lvy)
                    hz += half_dt * (vz + lvz)
                hx += gain * (px + noise[tick, 0] - hx)
                hy += gain * (py + noise[tick, 1] - hy)
                hz += gain * (pz + noise[tick, 2] - hz)
                mx, my, mz = hx, hy, hz
                lvx, lvy, lvz = vx, vy, vz
            if ncon[0]:
                what = CONTACT
                break
        resume = False
        if qx * qx + qy * qy > tilt_limit:
            what = TILTED
            break
        ex, ey, ez = tx - mx, ty - my, tz - mz
        settled = (
            ex * ex + ey * ey + ez * ez < settle_p2 and vx * vx + vy * vy + vz * vz < settle_v2
        )
        if (settled and not hold and tick >= min_ticks) or tick == max_ticks:
            break
        f0, f1, f2, f3, ix, iy, iz = law(
            k, mx, my, mz, qpos[3], qx, qy, qpos[6], vx, vy, vz, qvel[3], qvel[4], qvel[5],
            tx, ty, tz, ix, iy, iz,
        )  # fmt: skip
        ctrl[0], ctrl[1], ctrl[2], ctrl[3] = f0, f1, f2, f3
        if movers.size:
            s = smoothstep((tick + 1) * dt / MOVER_TIME)
            for j in range(movers.size):
                a, b = mover_from[j], mover_to[j]
                mocap[movers[j], 0] = a[0] + s * (b[0] - a[0])
                mocap[movers[j], 1] = a[1] + s * (b[1] - a[1])
        if gusty:
            gx = gx * decay + gusts[tick, 0]
            gy = gy * decay + gusts[tick, 1]
        if aero:
            thrust = f0 + f1 + f2 + f3
            external_force(
                xfrc, qpos, qvel, thrust, wind_x, wind_y, gx, gy, drag_xy, drag_dz, ground, rotor_r
            )
        elif gusty:
            xfrc[0] = wind_x + gx
            xfrc[1] = wind_y + gy
        for _ in range(substeps):
            MJ_STEP(model, data)
        tick += 1
        if one_tick:
            what = TICKED
            break
    state[HX], state[HX + 1], state[HX + 2] = hx, hy, hz
    state[IX], state[IX + 1], state[IX + 2] = ix, iy, iz
    state[LVX], state[LVX + 1], state[LVX + 2] = lvx, lvy, lvz
    state[GX], state[GX + 1] = gx, gy
    state[MX], state[MX + 1], state[MX + 2] = mx, my, mz
    return what, tick, settled
