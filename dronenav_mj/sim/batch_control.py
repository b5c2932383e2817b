"""The cascaded PID controller of `sim.control` vectorized over many drones with numpy.

`BatchQuadController.command` is `QuadController.command` applied row by row: the same gains folded
in the same way and the same floating-point operations in the same order, so each row equals the
scalar law to the last bit (tested bit for bit). One call costs a fixed number of array operations,
whatever the number of drones; below `SCALAR_ROWS` drones that fixed cost is more than the scalar
law row by row, so `command` runs the scalar law (`QuadController.law`) on each row instead: the
same numbers either way. The integral terms (x, y, z) are an array the caller owns, one
row per drone, so rows can be reordered or reset freely; the scalar controller keeps it in its closure.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from dronenav_mj.sim.control import ControlGains, QuadController

# quaternion products a·(2b) as rows: yy xx xx zz zz yy xy yz xz wz wx wy (qpos: x y z w qx qy qz)
_QA = np.array([5, 4, 4, 6, 6, 5, 4, 5, 4, 3, 3, 3])
_QB = np.array([5, 4, 4, 6, 6, 5, 5, 6, 6, 6, 4, 5])
# F·R: rows fx fx fx fy fy fy fz fz fz times rows r00 r01 r02 r10 r11 r12 r20 r21 r22 of `rot`
_F3 = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
_R3 = np.array([0, 6, 5, 3, 1, 7, 8, 4, 2])

SCALAR_ROWS = 16
"""Below this many rows `command` runs the scalar law per row (measured crossover: ~20 rows)."""


class BatchQuadController:
    """The 100 Hz law of `QuadController` for any number of identical drones at once."""

    def __init__(
        self,
        model: mujoco.MjModel,
        body: int,
        gains: ControlGains | None = None,
        dt: float = 0.01,
    ) -> None:
        scalar = QuadController(model, body, gains, dt)  # validates the model and the gains
        self.gains = scalar.gains
        self.dt = scalar.dt
        self.mass = scalar.mass
        self.inertia = scalar.inertia
        self.gravity = scalar.gravity
        self.mixer = scalar.mixer
        self._law = scalar.law
        self.folded = k = scalar.folded  # the scalar law's constants: sim.control.fold_gains
        self.ctrl_low, self.ctrl_high = scalar.ctrl_low, scalar.ctrl_high
        # scalars as 0-d arrays: numpy combines those with arrays faster than Python floats
        c = np.asarray
        self._km = c(k.km)
        self._vzone = c(k.vzone)
        self._amax_z, self._neg_amax_z = c(k.amax_z), c(-k.amax_z)
        self._fmax_xy, self._fmax_xy2 = c(k.fmax_xy), c(k.fmax_xy2)
        # the branch-free horizontal clip needs fmax / sqrt(fmax²) to be exactly 1
        self._unit_scale = k.fmax_xy > 0 and k.fmax_xy / math.sqrt(k.fmax_xy2) == 1.0
        self._gravity, self._one = c(k.gravity), c(1.0)
        self._rows = {
            "kp": np.array([k.kp_xy, k.kp_xy, k.kp_z]),
            "kd": np.array([k.kd_xy, k.kd_xy, k.kd_z]),
            "ki": np.array([k.ki_dt_xy, k.ki_dt_xy, k.ki_dt_z]),
            "imax": np.array([k.imax_xy, k.imax_xy, k.imax_z]),
            "neg_imax": np.array([-k.imax_xy, -k.imax_xy, -k.imax_z]),
            "zone": np.array([k.zone_xy, k.zone_xy, k.zone]),
            "km": np.array([k.km, k.km]),
            "kr": np.array(k.kr),
            "kw": np.array(k.kw),
            "one": np.ones(3),
            "low": np.array(scalar.ctrl_low),
            "high": np.array(scalar.ctrl_high),
        }
        self._tiled: dict[int, dict[str, np.ndarray]] = {}

    def hover_forces(self) -> np.ndarray:
        """Motor forces that hold the nominal mass level, shape (4,)."""
        return self.mixer @ np.array([self.mass * self.gravity, 0.0, 0.0, 0.0])

    def _tiles(self, n: int) -> dict[str, np.ndarray]:
        """Row constants repeated over n columns (same-shape operands beat broadcasting)."""
        tiles = self._tiled.get(n)
        if tiles is None:
            tiles = {key: np.repeat(col[:, None], n, axis=1) for key, col in self._rows.items()}
            if len(self._tiled) > 64:
                self._tiled.clear()
            self._tiled[n] = tiles
        return tiles

    def command(
        self,
        pos: np.ndarray,
        qpos: np.ndarray,
        qvel: np.ndarray,
        target: np.ndarray,
        integral: np.ndarray,
    ) -> np.ndarray:
        """Motor forces for measured positions (n, 3), free-joint qpos (n, 7) and qvel (n, 6).

        `target` is (n, 3); `integral` (n, 3) holds each row's integral terms (m/s², axes x y z)
        and is updated in place exactly as one call of the scalar law per row updates its own.
        Returns a (4, n) array (motors FL, FR, BR, BL by row); its transpose is the (n, 4) ctrl.
        Rows with NaN give NaN forces (numpy may warn about them).
        """
        n = integral.shape[0]
        if n < SCALAR_ROWS:  # the scalar law on each row, in plain floats
            law, rows, ints = self._law, [], []
            for (px, py, pz), q, v, (tx, ty, tz), (ix, iy, iz) in zip(
                pos.tolist(), qpos.tolist(), qvel.tolist(), target.tolist(), integral.tolist()
            ):
                f0, f1, f2, f3, ix, iy, iz = law(px, py, pz, q, v, tx, ty, tz, ix, iy, iz)
                rows.append((f0, f1, f2, f3))
                ints.append((ix, iy, iz))
            if n:
                integral[:] = ints
            return np.array(rows, dtype=float).reshape(-1, 4).T
        # quantity-major (k, n) blocks; every entry sees the scalar law's operations in its order
        c = self._tiles(n)
        q, v = qpos.T, qvel.T.copy()  # contiguous rows: same-shape operations are the fastest
        # position loop: PD plus integrals that run only near the target (anti-windup)
        e = target.T - pos.T
        acc_i = integral.T  # a (3, n) view: rows ix, iy, iz
        i_new = e * c["ki"]
        i_new += acc_i
        np.minimum(np.maximum(i_new, c["neg_imax"], out=i_new), c["imax"], out=i_new)
        near = np.abs(e) < c["zone"]
        near[:2] &= np.abs(v[:2]) < self._vzone
        np.copyto(acc_i, i_new, where=near)
        f = np.multiply(e, c["kp"], out=e)  # rows kp_xy·ex, kp_xy·ey, kp_z·ez
        f -= v[:3] * c["kd"]  # rows fx, fy (force per thrust unit) and the PD part of az
        az = f[2]
        az += acc_i[2]
        np.minimum(np.maximum(az, self._neg_amax_z, out=az), self._amax_z, out=az)
        az += self._gravity
        az *= self._km  # f is now (fx, fy, fz), horizontal part clipped next
        fx, fy, fz = f
        h2 = fx * fx
        h2 += fy * fy
        if self._unit_scale:  # fmax / sqrt(max(h2, fmax²)) is exactly 1 where nothing is clipped
            scale = self._fmax_xy / np.sqrt(np.maximum(h2, self._fmax_xy2, out=h2), out=h2)
            fx *= scale
            fy *= scale
        else:
            big = h2 > self._fmax_xy2
            scale = self._fmax_xy / np.sqrt(h2[big])
            fx[big] *= scale
            fy[big] *= scale
        f[:2] += c["km"] * acc_i[:2]  # the integrals act beyond the clip
        # current attitude R from the unit quaternion: products yy xx xx zz zz yy xy yz xz wz wx wy
        prod = q.take(_QA, axis=0)
        twice = q.take(_QB, axis=0)
        prod *= np.add(twice, twice, out=twice)
        rot = np.empty((9, n))  # r00 r11 r22 | r10 r21 r02 | r01 r12 r20
        np.subtract(c["one"], prod[0:3], out=rot[0:3])
        rot[0:3] -= prod[3:6]
        np.add(prod[6:9], prod[9:12], out=rot[3:6])
        np.subtract(prod[6:9], prod[9:12], out=rot[6:9])
        r22, r10, r02, r01, r12, r20 = rot[2], rot[3], rot[5], rot[6], rot[7], rot[8]
        # s_i = F·r_i: rows of fx·(r00 r01 r02) + fy·(r10 r11 r12) + fz·(r20 r21 r22)
        terms = f.take(_F3, axis=0)
        terms *= rot.take(_R3, axis=0)
        s = np.add(terms[0:3], terms[3:6], out=terms[0:3])
        s += terms[6:9]
        s0, s1, thrust = s
        # M = |(fy, fz)|, 1/M and 1/|F|
        sq = f * f
        norms = np.empty((2, n))
        m2 = np.add(sq[1], sq[2], out=norms[0])
        np.add(sq[0], m2, out=norms[1])
        np.sqrt(norms, out=norms)
        big_m = norms[0]
        i_m, i_n = np.divide(c["one"][:2], norms)
        k = fx * i_m
        # 2·e_R = vee(Rdᵀ R − Rᵀ Rd) in the dot products (see QuadController)
        err = np.empty((3, n))
        erx, ery, erz = err
        np.subtract(fy * r22, fz * r12, out=erx)
        erx *= i_m
        erx += i_n * s1
        np.multiply(big_m, r02, out=ery)
        ery -= s0
        ery -= k * (thrust - fx * r02)
        ery *= i_n
        np.subtract(fz * r10, fy * r20, out=erz)
        erz *= i_m
        d = s1 - fx * r01
        d *= k
        d -= big_m * r01
        d *= i_n
        erz += d
        # PD torques J·(−kr·e_R − kw·ω), gains negated and scaled at build time
        err *= c["kr"]
        err += v[3:6] * c["kw"]
        tau_x, tau_y, tau_z = err
        # inverse X mixer on the scaled inputs: rows FL, FR, BR, BL
        p, m = thrust + tau_z, thrust - tau_z
        u, w = tau_x - tau_y, tau_x + tau_y
        forces = np.empty((4, n))
        np.add(p, u, out=forces[0])
        np.subtract(m, w, out=forces[1])
        np.subtract(p, u, out=forces[2])
        np.add(m, w, out=forces[3])
        np.maximum(forces, c["low"], out=forces)
        return np.minimum(forces, c["high"], out=forces)
