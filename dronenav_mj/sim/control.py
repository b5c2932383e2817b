"""The quadrotor's cascaded PID controller: its reference law, the gain folding, the fast law.

The law (`reference_command` states it in plain numpy, one drone, one tick):

1. position loop, per axis, error e = target − p: a PD term kp·e − kd·v plus an integral i
   that integrates ki·e·dt only near the target (anti-windup: |e| below `integral_zone`, and
   for x and y the speed below `integral_speed`) and is clipped to ±`max_integral_acc(_xy)`;
   a_z = clip(PD_z + i_z, ±`max_acc_z`); (a_x, a_y) = the horizontal PD clipped to the norm
   `max_acc_xy`, plus (i_x, i_y), so that the integrals hold a steady force beyond the clip;
2. force F = m·(a + g·ẑ); collective thrust F·b3 (b3 the body z axis);
3. desired attitude Rd = [b2 × b3, b2, b3] with b3 = F/|F| and b2 = b3 × x̂ / |b3 × x̂| (yaw 0);
4. torques τ = J·(−kr·e_R − kw·ω) with the SO(3) error e_R = ½·vee(Rdᵀ R − Rᵀ Rd);
5. motor forces = mixer · (thrust, τ), clipped to the actuators' ctrlrange.

Acceleration gains are per unit mass, attitude gains per unit inertia, so one set of gains suits
airframes of any size. `fold_gains` folds mass, inertia, mixer scales, signs and dt into the
constants that both fast laws use: `law`, the scalar law on plain floats compiled with numba
(`QuadController.law` calls it; the compiled flight loops of `sim.flight_kernel` and
`sim.batch_kernel` inline it), and the numpy rows of `sim.batch_control.BatchQuadController`.
Both are tested against `reference_command`, against each other bit for bit, and the compiled
law against itself interpreted (`law.py_func`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

ControlLaw = Callable[
    [float, float, float, Sequence[float], Sequence[float], float, float, float],
    tuple[float, float, float, float],
]
"""(px, py, pz, qpos, qvel, tx, ty, tz) -> four motor forces; qpos/qvel of the free joint."""

RowLaw = Callable[
    [
        float,
        float,
        float,
        Sequence[float],
        Sequence[float],
        float,
        float,
        float,
        float,
        float,
        float,
    ],
    tuple[float, float, float, float, float, float, float],
]
"""The same law without state: (..., tz, ix, iy, iz) -> four motor forces and the new integral."""


@dataclass(frozen=True)
class ControlGains:
    """Gains and limits of the cascade; acceleration gains per unit mass, torques per inertia."""

    kp_xy: float = 49.0
    """Horizontal position gain (1/s²)."""
    kd_xy: float = 14.0
    """Horizontal velocity gain (1/s)."""
    kp_z: float = 25.0
    """Altitude gain (1/s²)."""
    kd_z: float = 10.0
    """Vertical velocity gain (1/s)."""
    ki_xy: float = 60.0
    """Horizontal integral gain (1/s³): cancels a steady force such as wind; 0 = PD."""
    ki_z: float = 5.0
    """Altitude integral gain (1/s³): cancels an unknown mass."""
    integral_zone: float = 0.15
    """The altitude integrates only while its error is below this (m): anti-windup."""
    integral_zone_xy: float = 0.2
    """A horizontal axis integrates only while its error is below this (m) ..."""
    integral_speed: float = 0.3
    """... and its speed below this (m/s): no integration while a move is under way."""
    max_integral_acc: float = 3.0
    """Clip of the altitude integral (m/s²)."""
    max_integral_acc_xy: float = 5.0
    """Clip of each horizontal integral (m/s²)."""
    max_acc_xy: float = 7.0
    """Clip of the horizontal acceleration's norm (m/s²)."""
    max_acc_z: float = 5.0
    """Clip of the vertical acceleration (m/s²), below gravity."""
    kr_xy: float = 500.0
    """Roll/pitch attitude gain (1/s²)."""
    kw_xy: float = 36.0
    """Roll/pitch rate gain (1/s)."""
    kr_z: float = 80.0
    """Yaw attitude gain (1/s²)."""
    kw_z: float = 16.0
    """Yaw rate gain (1/s)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"gain {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"gain {f.name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))


class FoldedGains(NamedTuple):
    """The law's constants with mass, inertia, mixer scales, signs and dt folded in."""

    km: float
    """Mass times the mixer's thrust scale: acceleration -> force per thrust unit."""
    kp_xy: float
    kd_xy: float
    kp_z: float
    kd_z: float
    ki_dt_xy: float
    ki_dt_z: float
    zone: float
    zone_xy: float
    vzone: float
    imax_xy: float
    imax_z: float
    fmax_xy: float
    fmax_xy2: float
    amax_z: float
    gravity: float
    kr: tuple[float, float, float]
    """−½·c·J·kr per axis: the ½ of e_R and the minus of the PD folded in."""
    kw: tuple[float, float, float]
    """−c·J·kw per axis."""


def fold_gains(
    gains: ControlGains,
    mass: float,
    inertia: Sequence[float],
    mixer: np.ndarray,
    gravity: float,
    dt: float,
) -> FoldedGains:
    """The constants of the fast laws: the mixer's column scales fold into force and torque gains."""
    g = gains
    c_t, c_x, c_y, c_z = x_mixer_scales(mixer)
    jx, jy, jz = (float(v) for v in inertia)
    km = c_t * mass
    fmax_xy = km * g.max_acc_xy
    return FoldedGains(
        km=km,
        kp_xy=km * g.kp_xy,
        kd_xy=km * g.kd_xy,
        kp_z=g.kp_z,
        kd_z=g.kd_z,
        ki_dt_xy=g.ki_xy * dt,
        ki_dt_z=g.ki_z * dt,
        zone=g.integral_zone,
        zone_xy=g.integral_zone_xy,
        vzone=g.integral_speed,
        imax_xy=g.max_integral_acc_xy,
        imax_z=g.max_integral_acc,
        fmax_xy=fmax_xy,
        fmax_xy2=fmax_xy**2,
        amax_z=g.max_acc_z,
        gravity=gravity,
        kr=(-0.5 * c_x * jx * g.kr_xy, -0.5 * c_y * jy * g.kr_xy, -0.5 * c_z * jz * g.kr_z),
        kw=(-c_x * jx * g.kw_xy, -c_y * jy * g.kw_xy, -c_z * jz * g.kw_z),
    )


def allocation_matrix(model: mujoco.MjModel, body: int) -> np.ndarray:
    """4×nu map from motor forces to (thrust, τx, τy, τz) in the body frame, from sites and gears."""
    cols = []
    for a in range(model.nu):
        if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_SITE:
            raise ValueError(f"actuator {a} does not act on a site")
        site = model.actuator_trnid[a, 0]
        if model.site_bodyid[site] != body:
            raise ValueError(f"actuator {a} acts on a site outside the drone body")
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.site_quat[site])
        rot = rot.reshape(3, 3)
        gear = model.actuator_gear[a]
        force = rot @ gear[:3]
        arm = model.site_pos[site] - model.body_ipos[body]  # about the centre of mass
        torque = rot @ gear[3:] + np.cross(arm, force)
        cols.append([force[2], torque[0], torque[1], torque[2]])
    return np.array(cols, dtype=np.float64).T


class QuadController:
    """The cascade for one drone body; `command` is the 100 Hz law, `reset` clears its integral."""

    def __init__(
        self,
        model: mujoco.MjModel,
        body: int,
        gains: ControlGains | None = None,
        dt: float = 0.01,
    ) -> None:
        if model.nu != 4:
            raise ValueError(f"the controller needs 4 motors, the model has {model.nu}")
        self.gains = gains or ControlGains()
        self.dt = float(dt)
        self.mass = float(model.body_subtreemass[body])
        self.inertia = tuple(float(v) for v in model.body_inertia[body])
        self.gravity = float(-model.opt.gravity[2])
        if self.gains.max_acc_z >= self.gravity:
            raise ValueError(
                f"gain max_acc_z must be below gravity {self.gravity}, got {self.gains.max_acc_z}"
            )
        self.mixer = np.linalg.inv(allocation_matrix(model, body))
        self.ctrl_low = tuple(float(v) for v in model.actuator_ctrlrange[:, 0])
        self.ctrl_high = tuple(float(v) for v in model.actuator_ctrlrange[:, 1])
        self.folded = fold_gains(
            self.gains, self.mass, self.inertia, self.mixer, self.gravity, self.dt
        )
        self.law: RowLaw = self._build_law()
        self.command: ControlLaw = self._build()

    def reset(self) -> None:
        """Start a fresh law (integral terms back to zero)."""
        self.command = self._build()

    def hover_forces(self) -> tuple[float, float, float, float]:
        """Motor forces that hold the nominal mass level."""
        f = self.mixer @ np.array([self.mass * self.gravity, 0.0, 0.0, 0.0])
        return tuple(float(v) for v in f)  # type: ignore[return-value]

    def _build(self) -> ControlLaw:
        law = self.law
        ix = iy = iz = 0.0

        def command(
            px: float,
            py: float,
            pz: float,
            qpos: Sequence[float],
            qvel: Sequence[float],
            tx: float,
            ty: float,
            tz: float,
        ) -> tuple[float, float, float, float]:
            nonlocal ix, iy, iz
            f0, f1, f2, f3, ix, iy, iz = law(px, py, pz, qpos, qvel, tx, ty, tz, ix, iy, iz)
            return f0, f1, f2, f3

        return command

    def _build_law(self) -> RowLaw:
        k, compiled = law_constants(self), law

        def row_law(
            px: float,
            py: float,
            pz: float,
            qpos: Sequence[float],
            qvel: Sequence[float],
            tx: float,
            ty: float,
            tz: float,
            ix: float,
            iy: float,
            iz: float,
        ) -> tuple[float, float, float, float, float, float, float]:
            _, _, _, qw, qx, qy, qz = qpos
            vx, vy, vz, wx, wy, wz = qvel
            return compiled(
                k, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz, tx, ty, tz, ix, iy, iz
            )

        return row_law


def law_constants(controller: QuadController) -> np.ndarray:
    """The folded gains and motor limits of a controller, in the order `law` reads them."""
    k = controller.folded
    head = (k.km, k.kp_xy, k.kd_xy, k.kp_z, k.kd_z, k.ki_dt_xy, k.ki_dt_z, k.zone, k.zone_xy)
    mid = (k.vzone, k.imax_xy, k.imax_z, k.fmax_xy, k.fmax_xy2, k.amax_z, k.gravity)
    tail = (*k.kr, *k.kw, *controller.ctrl_low, *controller.ctrl_high)
    return np.array((*head, *mid, *tail), dtype=np.float64)


@njit(nogil=True, cache=True)
def law(k, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz, tx, ty, tz, ix, iy, iz):  # noqa: ANN001, ANN201
    """The scalar law: motor forces and new integrals (f0, f1, f2, f3, ix, iy, iz) of a drone at
    measured position p, attitude q, velocity v, angular velocity w, target t, integrals i;
    k = law_constants(controller)."""
    km, kp_xy, kd_xy, kp_z, kd_z = k[0], k[1], k[2], k[3], k[4]
    ki_xy, ki_z, zone, zone_xy, vzone = k[5], k[6], k[7], k[8], k[9]
    imax_xy, imax_z, fmax_xy, fmax_xy2, amax_z, grav = k[10], k[11], k[12], k[13], k[14], k[15]
    kr_x, kr_y, kr_z, kw_x, kw_y, kw_z = k[16], k[17], k[18], k[19], k[20], k[21]
    lo0, lo1, lo2, lo3, hi0, hi1, hi2, hi3 = k[22], k[23], k[24], k[25], k[26], k[27], k[28], k[29]
    # position loop: PD plus integrals that run only near the target (anti-windup), the
    # horizontal ones only while the drone is slow there too
    ex, ey, ez = tx - px, ty - py, tz - pz
    if -zone < ez < zone:
        iz += ki_z * ez
        iz = imax_z if iz > imax_z else -imax_z if iz < -imax_z else iz
    if -zone_xy < ex < zone_xy and -vzone < vx < vzone:
        ix += ki_xy * ex
        ix = imax_xy if ix > imax_xy else -imax_xy if ix < -imax_xy else ix
    if -zone_xy < ey < zone_xy and -vzone < vy < vzone:
        iy += ki_xy * ey
        iy = imax_xy if iy > imax_xy else -imax_xy if iy < -imax_xy else iy
    az = kp_z * ez - kd_z * vz + iz
    az = amax_z if az > amax_z else -amax_z if az < -amax_z else az
    # force per motor-thrust unit (mass and mixer scale folded in), horizontal part clipped
    fx = kp_xy * ex - kd_xy * vx
    fy = kp_xy * ey - kd_xy * vy
    fz = km * (az + grav)
    h2 = fx * fx + fy * fy
    if h2 > fmax_xy2:
        s = fmax_xy / math.sqrt(h2)
        fx *= s
        fy *= s
    fx += km * ix  # the integrals act beyond the clip: they hold a steady force
    fy += km * iy
    # current attitude R = [r0 r1 r2] from the unit quaternion
    x2, y2, z2 = qx + qx, qy + qy, qz + qz
    xx, yy, zz = qx * x2, qy * y2, qz * z2
    xy, xz, yz = qx * y2, qx * z2, qy * z2
    wx_, wy_, wz_ = qw * x2, qw * y2, qw * z2
    r00, r10, r20 = 1.0 - yy - zz, xy + wz_, xz - wy_
    r01, r11, r21 = xy - wz_, 1.0 - xx - zz, yz + wx_
    r02, r12, r22 = xz + wy_, yz - wx_, 1.0 - xx - yy
    # desired attitude Rd = [d1 d2 d3] with d3 = F/|F|, heading (yaw) held at 0:
    # d2 = d3 × x̂ / |d3 × x̂| = (0, fz, −fy)/M and d1 = d2 × d3, M = |(fy, fz)|.
    # 2·e_R = vee(Rdᵀ R − Rᵀ Rd), written out in the dot products s_i = F·r_i
    s0 = fx * r00 + fy * r10 + fz * r20
    s1 = fx * r01 + fy * r11 + fz * r21
    thrust = fx * r02 + fy * r12 + fz * r22
    m2 = fy * fy + fz * fz
    big_m = math.sqrt(m2)
    i_n, i_m = 1.0 / math.sqrt(fx * fx + m2), 1.0 / big_m
    k_ = fx * i_m
    erx = i_n * s1 + i_m * (fy * r22 - fz * r12)
    ery = i_n * (big_m * r02 - s0 - k_ * (thrust - fx * r02))
    erz = i_m * (fz * r10 - fy * r20) + i_n * (k_ * (s1 - fx * r01) - big_m * r01)
    # PD torques J·(−kr·e_R − kw·ω), gains negated and scaled by fold_gains
    tau_x = kr_x * erx + kw_x * wx
    tau_y = kr_y * ery + kw_y * wy
    tau_z = kr_z * erz + kw_z * wz
    # inverse X mixer on the scaled inputs: rows FL, FR, BR, BL
    p, m = thrust + tau_z, thrust - tau_z
    u, w = tau_x - tau_y, tau_x + tau_y
    f0, f1, f2, f3 = p + u, m - w, p - u, m + w
    return (
        lo0 if f0 < lo0 else hi0 if f0 > hi0 else f0,
        lo1 if f1 < lo1 else hi1 if f1 > hi1 else f1,
        lo2 if f2 < lo2 else hi2 if f2 > hi2 else f2,
        lo3 if f3 < lo3 else hi3 if f3 > hi3 else f3,
        ix,
        iy,
        iz,
    )


def reference_command(
    ctrl: QuadController,
    pos: Sequence[float],
    qpos: Sequence[float],
    qvel: Sequence[float],
    target: Sequence[float],
    integral: Sequence[float],
) -> tuple[np.ndarray, np.ndarray]:
    """The law of this module's docstring, written plainly: (motor forces, new integral)."""
    g = ctrl.gains
    e = np.subtract(target, pos)
    ki = np.array([g.ki_xy, g.ki_xy, g.ki_z])
    imax = np.array([g.max_integral_acc_xy, g.max_integral_acc_xy, g.max_integral_acc])
    integral = np.array(integral, dtype=np.float64)
    v = np.asarray(qvel[:3], dtype=np.float64)
    zone = np.array([g.integral_zone_xy, g.integral_zone_xy, g.integral_zone])
    slow = np.array([abs(v[0]) < g.integral_speed, abs(v[1]) < g.integral_speed, True])
    near = (np.abs(e) < zone) & slow
    integral[near] = np.clip(integral + ki * e * ctrl.dt, -imax, imax)[near]
    kp = np.array([g.kp_xy, g.kp_xy, g.kp_z])
    kd = np.array([g.kd_xy, g.kd_xy, g.kd_z])
    pd = kp * e - kd * v
    acc = np.empty(3)
    acc[2] = np.clip(pd[2] + integral[2], -g.max_acc_z, g.max_acc_z)
    h = np.linalg.norm(pd[:2])
    acc[:2] = pd[:2] * (g.max_acc_xy / h if h > g.max_acc_xy else 1.0) + integral[:2]
    force = ctrl.mass * (acc + [0.0, 0.0, ctrl.gravity])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(qpos[3:7], dtype=np.float64))
    rot = rot.reshape(3, 3)
    thrust = force @ rot[:, 2]
    b3 = force / np.linalg.norm(force)
    b2 = np.cross(b3, [1.0, 0.0, 0.0])
    b2 /= np.linalg.norm(b2)
    rd = np.column_stack([np.cross(b2, b3), b2, b3])
    skew = rd.T @ rot - rot.T @ rd
    e_r = 0.5 * np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    kr = np.array([g.kr_xy, g.kr_xy, g.kr_z])
    kw = np.array([g.kw_xy, g.kw_xy, g.kw_z])
    torque = np.asarray(ctrl.inertia) * (-kr * e_r - kw * np.asarray(qvel[3:6]))
    forces = ctrl.mixer @ np.concatenate([[thrust], torque])
    return np.clip(forces, ctrl.ctrl_low, ctrl.ctrl_high), integral


X_SIGNS = np.array([[1, 1, -1, 1], [1, -1, -1, -1], [1, -1, 1, 1], [1, 1, 1, -1]], dtype=float)
"""Sign pattern of the inverse mixer of an X quad with motors FL, FR, BR, BL (FL/BR same spin)."""


def x_mixer_scales(mixer: np.ndarray) -> tuple[float, float, float, float]:
    """Column scales c with mixer = X_SIGNS·diag(c), or ValueError when the layout differs."""
    scales = np.abs(mixer[0])
    if np.any(scales <= 0) or not np.allclose(mixer, X_SIGNS * scales, rtol=1e-6, atol=1e-9):
        raise ValueError(
            "the controller expects the X layout of models/quadrotor.xml: motors FL, FR, BR, BL "
            "with FL and BR spinning the same way"
        )
    return tuple(float(c) for c in scales)  # type: ignore[return-value]
