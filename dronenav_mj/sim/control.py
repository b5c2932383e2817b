"""Cascaded PD controller of the quadrotor (DESIGN.md §3), in plain Python floats for speed.

position → desired acceleration (clipped) → collective thrust and desired attitude (yaw 0)
→ body torques from the SO(3) attitude error → motor forces through the inverse mixer (clipped).
The control law is a closure over its gains: at 100 Hz a numpy call per scalar would cost more
than the five physics steps between two ticks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import mujoco
import numpy as np

ControlLaw = Callable[
    [float, float, float, Sequence[float], Sequence[float], float, float, float],
    tuple[float, float, float, float],
]
"""(px, py, pz, qpos, qvel, tx, ty, tz) -> four motor forces; qpos/qvel of the free joint."""

RowLaw = Callable[
    [float, float, float, Sequence[float], Sequence[float], float, float, float, float],
    tuple[float, float, float, float, float],
]
"""The same law without state: (..., tz, integral) -> four motor forces and the new integral."""


@dataclass(frozen=True)
class ControlGains:
    """Gains and limits of the cascade; acceleration gains per unit mass, torques per inertia."""

    kp_xy: float = 36.0
    kd_xy: float = 12.0
    kp_z: float = 25.0
    kd_z: float = 10.0
    ki_z: float = 5.0
    """Integral gain on altitude error (1/s³), integrating only within `integral_zone` (m)."""
    integral_zone: float = 0.15
    max_integral_acc: float = 3.0
    max_acc_xy: float = 7.0
    max_acc_z: float = 5.0
    kr_xy: float = 500.0
    kw_xy: float = 36.0
    kr_z: float = 80.0
    kw_z: float = 16.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"gain {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"gain {f.name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))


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
        iz = 0.0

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
            nonlocal iz
            f0, f1, f2, f3, iz = law(px, py, pz, qpos, qvel, tx, ty, tz, iz)
            return f0, f1, f2, f3

        return command

    def _build_law(self) -> RowLaw:
        g = self.gains
        # the mixer's column scales are folded into the force and torque gains (see x_mixer_scales)
        c_t, c_x, c_y, c_z = x_mixer_scales(self.mixer)
        jx, jy, jz = self.inertia
        # the ½ of e_R and the minus signs of the PD are folded into the attitude gains too
        kr_x, kr_y, kr_z = (
            -0.5 * c_x * jx * g.kr_xy,
            -0.5 * c_y * jy * g.kr_xy,
            -0.5 * c_z * jz * g.kr_z,
        )
        kw_x, kw_y, kw_z = -c_x * jx * g.kw_xy, -c_y * jy * g.kw_xy, -c_z * jz * g.kw_z
        km = c_t * self.mass
        kp_xy, kd_xy, kp_z, kd_z = km * g.kp_xy, km * g.kd_xy, g.kp_z, g.kd_z
        ki_dt, zone, imax = g.ki_z * self.dt, g.integral_zone, g.max_integral_acc
        fmax_xy2, fmax_xy, amax_z = (km * g.max_acc_xy) ** 2, km * g.max_acc_xy, g.max_acc_z
        grav = self.gravity
        lo0, lo1, lo2, lo3 = self.ctrl_low
        hi0, hi1, hi2, hi3 = self.ctrl_high
        sqrt = math.sqrt

        def law(
            px: float,
            py: float,
            pz: float,
            qpos: Sequence[float],
            qvel: Sequence[float],
            tx: float,
            ty: float,
            tz: float,
            iz: float,
        ) -> tuple[float, float, float, float, float]:
            _, _, _, qw, qx, qy, qz = qpos
            vx, vy, vz, wx, wy, wz = qvel
            # position loop: PD, plus an altitude integral (for an unknown mass) near the target
            ez = tz - pz
            if -zone < ez < zone:
                iz += ki_dt * ez
                iz = imax if iz > imax else -imax if iz < -imax else iz
            az = kp_z * ez - kd_z * vz + iz
            az = amax_z if az > amax_z else -amax_z if az < -amax_z else az
            # force per motor-thrust unit (mass and mixer scale folded in), horizontal part clipped
            fx = kp_xy * (tx - px) - kd_xy * vx
            fy = kp_xy * (ty - py) - kd_xy * vy
            fz = km * (az + grav)
            h2 = fx * fx + fy * fy
            if h2 > fmax_xy2:
                s = fmax_xy / sqrt(h2)
                fx *= s
                fy *= s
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
            big_m = sqrt(m2)
            i_n, i_m = 1.0 / sqrt(fx * fx + m2), 1.0 / big_m
            k = fx * i_m
            erx = i_n * s1 + i_m * (fy * r22 - fz * r12)
            ery = i_n * (big_m * r02 - s0 - k * (thrust - fx * r02))
            erz = i_m * (fz * r10 - fy * r20) + i_n * (k * (s1 - fx * r01) - big_m * r01)
            # PD torques J·(−kr·e_R − kw·ω), gains negated and scaled at build time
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
                iz,
            )

        return law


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
