"""The drone's position estimate: a complementary filter of a noisy position fix and odometry.

Each controller tick the estimate is predicted with the velocity (an ideal IMU/odometry, the
trapezoid of the last two ticks' velocities) and corrected towards the noisy position fix z:

    p̂ ← p̂ + dt·(v_prev + v)/2        (not on the first tick of an action: no time has passed)
    p̂ ← p̂ + K·(z − p̂)

K is the steady-state Kalman gain of that model for a fix of standard deviation σ
(`sensor_noise`) and prediction noise of density q (`PROCESS_NOISE`, m/√s): with λ = q²·dt/σ²,
K = (−λ + √(λ² + 4λ))/2. Without sensor noise K = 1 and the estimate is the true position, so
a noise-free world flies exactly as without the filter. The controller, the settle test and
the observation all read the estimate.
"""

from __future__ import annotations

import math

PROCESS_NOISE = 0.02
"""Density (m/√s) of what the velocity prediction misses (integration error, unmodelled pushes)."""


def filter_gain(sensor_noise: float, dt: float, process_noise: float = PROCESS_NOISE) -> float:
    """Steady-state Kalman gain K in (0, 1] of the position filter; 1 without sensor noise."""
    var = sensor_noise * sensor_noise
    if var <= 0.0:  # no noise, or so little that its square underflows
        return 1.0
    lam = process_noise * process_noise * dt / var
    if lam == 0.0:
        return 0.0
    if lam > 1e8:  # the same gain without the cancellation (and overflow) of the form below
        return 2.0 / (1.0 + math.sqrt(1.0 + 4.0 / lam))
    return 0.5 * (-lam + math.sqrt(lam * lam + 4.0 * lam))
