"""The batched flight's tick loop compiled with numba: BatchFlight's ticks for one SlotPool.

`fly_pool` flies a lane's copies in the slots of its batch models exactly as
`sim.batch_flight` defines it (the flying copies packed into slots 0..n-1, a finished copy's
slot refilled from the top, the freed slots parked, a model with no flying copy not stepped,
a bad state or a model warning charged as there), with the single env's per-drone arithmetic of
`sim.flight_kernel` (law, estimate, forces), and MuJoCo's `mj_step` called through its C
address without the GIL, so that the lanes of `Lanes` run on every core at once. Per-copy
arrays are indexed by the copy's row in the flight (`slot_copy` says which copy a slot holds);
MuJoCo state is reached through per-model views (tuples with one array per model, padded).

The loop returns to Python at a tick whose stepped models have a contact (`CONTACT`): Python
names the geoms each slot touches (`hit_other`) and calls again with `resume=True`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dronenav_mj.sim.control import law
from dronenav_mj.sim.flight_kernel import CONTACT, ENDED, external_force, smoothstep
from dronenav_mj.sim.mjc import MJ_STEP
from dronenav_mj.sim.movers import MOVER_TIME

BAD_VALUE = 1e10
"""MuJoCo's mjMAXVAL: a state entry beyond it (or not finite) is a bad state."""


@njit(nogil=True, cache=True)
def _bad(q, v):  # noqa: ANN001, ANN202
    """MuJoCo's bad-state test of one drone's qpos and qvel."""
    for x in q:
        if not abs(x) <= BAD_VALUE:
            return True
    for x in v:
        if not abs(x) <= BAD_VALUE:
            return True
    return False


@njit(nogil=True, cache=True)
def _move_slot(qpos, qvel, warm, xfrc, mass, inertia, c, i, z, j):  # noqa: ANN001, ANN202
    """Drone state of slot (model c, world i) into slot (model z, world j)."""
    qpos[z][j, :] = qpos[c][i, :]
    qvel[z][j, :] = qvel[c][i, :]
    warm[z][j, :] = warm[c][i, :]
    xfrc[z][j, :] = xfrc[c][i, :]
    mass[z][j] = mass[c][i]
    inertia[z][j, :] = inertia[c][i, :]


@njit(nogil=True, cache=True)
def park(qpos, qvel, warm, ctrl, xfrc, mass, inertia, c, start, pose, hover, mass0, inertia0):  # noqa: ANN001, ANN201
    """Worlds `start`.. of model c hover, unmoving, at the parking pose (SlotPool.park)."""
    qpos[c][start:, :] = pose
    qvel[c][start:, :] = 0.0
    warm[c][start:, :] = 0.0
    ctrl[c][start:, :] = hover
    xfrc[c][start:, :] = 0.0
    mass[c][start:] = mass0
    inertia[c][start:, :] = inertia0


@njit(nogil=True, cache=True)
def fly_pool(  # noqa: ANN201
    models,  # noqa: ANN001
    datas,  # noqa: ANN001
    qpos,  # noqa: ANN001
    qvel,  # noqa: ANN001
    warm,  # noqa: ANN001
    ctrl,  # noqa: ANN001
    xfrc,  # noqa: ANN001
    mass,  # noqa: ANN001
    inertia,  # noqa: ANN001
    mocap,  # noqa: ANN001
    ncon,  # noqa: ANN001
    warnings,  # noqa: ANN001
    warned,  # noqa: ANN001
    k,  # noqa: ANN001
    spec,  # noqa: ANN001
    pose,  # noqa: ANN001
    hover,  # noqa: ANN001
    mass0: float,
    inertia0,  # noqa: ANN001
    target,  # noqa: ANN001
    free,  # noqa: ANN001
    integral,  # noqa: ANN001
    wind,  # noqa: ANN001
    gust,  # noqa: ANN001
    estimate,  # noqa: ANN001
    last_v,  # noqa: ANN001
    noise,  # noqa: ANN001
    gusts,  # noqa: ANN001
    mover_from,  # noqa: ANN001
    mover_to,  # noqa: ANN001
    broken,  # noqa: ANN001
    hit_other,  # noqa: ANN001
    slot_copy,  # noqa: ANN001
    path,  # noqa: ANN001
    out_ticks,  # noqa: ANN001
    out_flags,  # noqa: ANN001
    out_other,  # noqa: ANN001
    out_measured,  # noqa: ANN001
    out_qpos,  # noqa: ANN001
    out_qvel,  # noqa: ANN001
    out_warm,  # noqa: ANN001
    n: int,
    tick: int,
    resume: bool,
):
    """Fly the pool's n flying slots until all have ended or Python must name contacts:
    (what, tick, n). `spec` is a FlightSpec array (its target, hold and wind unused: per copy). out_flags[j] = (settled, unstable) of copy j; out_qpos/qvel/warm its
    drone state at the end of its flight."""
    min_ticks, max_ticks, substeps = int(spec[4]), int(spec[5]), int(spec[6])
    gain, half_dt, drag_xy, drag_dz = spec[7], spec[8], spec[9], spec[10]
    ground, rotor_r, decay, dt = spec[11] > 0.0, spec[12], spec[15], spec[16]
    settle_p2, settle_v2, tilt_limit = spec[17], spec[18], spec[19]
    noisy, gusty, moving = spec[20] > 0.0, spec[21] > 0.0, spec[22] > 0.0
    aero = drag_xy != 0.0 or drag_dz != 0.0 or ground
    per = qpos[0].shape[0]  # worlds per model
    done = np.zeros(n, dtype=np.bool_)
    while True:
        if not resume and tick > 0:
            for c in range((n + per - 1) // per):
                if ncon[c][0]:
                    return CONTACT, tick, n
        resume = False
        # read, estimate and check every flying slot; finished copies record their flight
        ended = 0
        for s in range(n):
            c, i = s // per, s % per
            j = slot_copy[s]
            q, v = qpos[c][i], qvel[c][i]
            px, py, pz = q[0], q[1], q[2]
            vx, vy, vz = v[0], v[1], v[2]
            if noisy:
                h = estimate[j]
                if tick:
                    lv = last_v[j]
                    h[0] += (vx + lv[0]) * half_dt
                    h[1] += (vy + lv[1]) * half_dt
                    h[2] += (vz + lv[2]) * half_dt
                h[0] += (px + noise[j, tick, 0] - h[0]) * gain
                h[1] += (py + noise[j, tick, 1] - h[1]) * gain
                h[2] += (pz + noise[j, tick, 2] - h[2]) * gain
                last_v[j, 0], last_v[j, 1], last_v[j, 2] = vx, vy, vz
                mx, my, mz = h[0], h[1], h[2]
            else:
                mx, my, mz = px, py, pz
            path[j, tick, 0], path[j, tick, 1], path[j, tick, 2] = px, py, pz
            tilted = q[4] * q[4] + q[5] * q[5] > tilt_limit
            ex, ey, ez = target[j, 0] - mx, target[j, 1] - my, target[j, 2] - mz
            settled = (
                ex * ex + ey * ey + ez * ez < settle_p2 and vx * vx + vy * vy + vz * vz < settle_v2
            )
            touched = hit_other[s] >= 0
            end = tilted or broken[j] or touched or tick == max_ticks
            end = end or (tick >= min_ticks and settled and free[j])
            done[s] = end
            if not end:
                continue
            ended += 1
            if touched:
                tilted = False
            unstable = tilted or broken[j] or _bad(q, v)
            out_ticks[j] = tick
            out_flags[j, 0] = settled and not touched and not tilted and not unstable
            out_flags[j, 1] = unstable
            out_other[j] = hit_other[s]
            out_measured[j, 0], out_measured[j, 1], out_measured[j, 2] = mx, my, mz
            out_qpos[j, :] = q
            out_qvel[j, :] = v
            out_warm[j, :] = warm[c][i]
        hit_other[:n] = -1
        if ended:
            n_new = n - ended
            if n_new == 0:
                return ENDED, tick, 0
            # the flying slots beyond n_new fill the holes below it, in order
            dst = 0
            for src in range(n_new, n):
                if done[src]:
                    continue
                while not done[dst]:
                    dst += 1
                _move_slot(qpos, qvel, warm, xfrc, mass, inertia, src // per, src % per,
                           dst // per, dst % per)  # fmt: skip
                slot_copy[dst] = slot_copy[src]
                dst += 1
            for c in range(n_new // per, (n + per - 1) // per):
                start = max(0, n_new - c * per)
                park(qpos, qvel, warm, ctrl, xfrc, mass, inertia, c, start, pose, hover, mass0,
                     inertia0)  # fmt: skip
            n = n_new
            done[:n] = False
        # the law, the movers and the external forces of every flying slot, then the physics
        s_mover = smoothstep((tick + 1) * dt / MOVER_TIME) if moving else 0.0
        for s in range(n):
            c, i = s // per, s % per
            j = slot_copy[s]
            q, v = qpos[c][i], qvel[c][i]
            if noisy:
                mx, my, mz = estimate[j, 0], estimate[j, 1], estimate[j, 2]
            else:
                mx, my, mz = q[0], q[1], q[2]
            t = target[j]
            g = integral[j]
            f0, f1, f2, f3, g[0], g[1], g[2] = law(
                k, mx, my, mz, q[3], q[4], q[5], q[6], v[0], v[1], v[2], v[3], v[4], v[5],
                t[0], t[1], t[2], g[0], g[1], g[2],
            )  # fmt: skip
            u = ctrl[c][i]
            u[0], u[1], u[2], u[3] = f0, f1, f2, f3
            if gusty:
                gust[j, 0] = gust[j, 0] * decay + gusts[j, tick, 0]
                gust[j, 1] = gust[j, 1] * decay + gusts[j, tick, 1]
            if moving:
                for m_ in range(mover_from.shape[1]):
                    a, b = mover_from[j, m_], mover_to[j, m_]
                    mocap[c][i, m_, 0] = a[0] + s_mover * (b[0] - a[0])
                    mocap[c][i, m_, 1] = a[1] + s_mover * (b[1] - a[1])
            if aero:
                external_force(xfrc[c][i], q, v, f0 + f1 + f2 + f3, wind[j, 0], wind[j, 1],
                               gust[j, 0], gust[j, 1], drag_xy, drag_dz, ground, rotor_r)  # fmt: skip
            elif gusty:
                xfrc[c][i, 0] = wind[j, 0] + gust[j, 0]
                xfrc[c][i, 1] = wind[j, 1] + gust[j, 1]
        for c in range((n + per - 1) // per):
            for _ in range(substeps):
                MJ_STEP(models[c], datas[c])
            changed = False
            for w in range(warnings[c].shape[0]):
                if warnings[c][w] != warned[c, w]:
                    changed = True
                    warned[c, w] = warnings[c][w]
            if changed:  # charged to the model's slots that went bad, to all when none did
                hi = min(n, (c + 1) * per)
                any_bad = False
                for s in range(c * per, hi):
                    if _bad(qpos[c][s - c * per], qvel[c][s - c * per]):
                        broken[slot_copy[s]] = True
                        any_bad = True
                if not any_bad:
                    for s in range(c * per, hi):
                        broken[slot_copy[s]] = True
        tick += 1
