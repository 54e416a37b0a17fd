"""Inertial dead reckoning: the FC's position and attitude read-out when the motion-capture
ODOMETRY is lost or rejected in flight (docs/sensor-faults.md, "Position loss").

The estimate is normally a direct read-out of ODOMETRY (fc/estimation/estimator.py). Without it
the controllers would have no attitude or position at all; PX4's EKF in that case goes on
predicting with the IMU (strapdown) and the failsafe lands the vehicle. This is that prediction,
without a filter: from the last accepted estimate, each step

    q ← q ⊗ δq(ω Δt)                    (the gyro's body rates, exact rotation of |ω| Δt)
    P̈ = L_IB(q) f + g                  (the accelerometer's specific force)
    P ← P + V Δt + ½ P̈ Δt²,  V ← V + P̈ Δt

written into the estimate in place of the odometry (which, rejected, may still arrive). The
vertical channel is aided by the barometer, as PX4's EKF falls back to baro height: a second-
order complementary correction toward the baro height h_b (natural frequency `baro_omega`,
damping 1: P_z += 2ω (z_b − P_z) Δt, V_z += ω² (z_b − P_z) Δt). Without it the touchdown would go
unseen (the ground stops the vehicle without the IMU seeing the deceleration integrate to the
landing speed exactly), and the land detector would wait forever. It runs only while the
position is declared lost, so a fault-free flight never computes it. Its horizontal error grows
with the IMU's: with the plant's noise-free IMU it stays within centimetres over a landing; with
a faulted IMU it is as wrong as the IMU.
"""

from __future__ import annotations

import math

import numpy as np

from fc.estimation.estimator import GRAVITY_NED_M_S2
from fc.jit import quat_to_dcm, quat_to_euler
from fc.state import Estimate


class DeadReckoning:
    def __init__(self, baro_omega_rad_s: float = 2.0) -> None:
        self.baro_omega_rad_s = baro_omega_rad_s
        self.active = False
        self.since_us = -1
        self._time_us = -1
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._v = np.zeros(3)
        self._p = np.zeros(3)

    def start(self, estimate: Estimate, from_us: int) -> None:
        """From the estimate as it stands (the last accepted odometry, of time `from_us`)."""
        self.active = True
        self.since_us = estimate.time_us
        self._time_us = from_us
        self._q[:] = estimate.quaternion
        self._v[:] = estimate.velocity_ned_m_s
        self._p[:] = estimate.position_ned_m

    def stop(self) -> None:
        self.active = False

    def propagate(self, estimate: Estimate, baro_down_m: float | None = None) -> None:
        """Bring the dead-reckoned state to the estimate's time with its IMU data (and the
        barometer's height as NED down, if there is one to trust), and write it into the estimate
        (position, velocity, attitude, P̈)."""
        t = estimate.time_us
        dt = (t - self._time_us) * 1e-6
        if dt <= 0.0:
            return
        self._time_us = t
        w = estimate.rate_body_rad_s
        angle = math.sqrt(float(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])) * dt
        q = self._q
        if angle > 0.0:
            axis = w / (angle / dt)
            s = math.sin(0.5 * angle)
            dq = np.array([math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s])
            w0, x0, y0, z0 = q
            a0, b0, c0, d0 = dq
            q[:] = (w0 * a0 - x0 * b0 - y0 * c0 - z0 * d0, w0 * b0 + x0 * a0 + y0 * d0 - z0 * c0,
                    w0 * c0 - x0 * d0 + y0 * a0 + z0 * b0, w0 * d0 + x0 * c0 - y0 * b0 + z0 * a0)
            q /= math.sqrt(float(q @ q))
        dcm = quat_to_dcm(q)
        accel = dcm @ estimate.specific_force_body_m_s2 + GRAVITY_NED_M_S2
        self._p += self._v * dt + 0.5 * accel * dt * dt
        self._v += accel * dt
        if baro_down_m is not None and math.isfinite(baro_down_m):
            w = self.baro_omega_rad_s
            error = baro_down_m - self._p[2]
            self._p[2] += 2.0 * w * error * dt
            self._v[2] += w * w * error * dt
        estimate.quaternion[:] = q
        estimate.body_to_ned[:] = dcm
        estimate.euler_rad[:] = quat_to_euler(q)
        estimate.velocity_ned_m_s[:] = self._v
        estimate.position_ned_m[:] = self._p
        estimate.accel_ned_m_s2[:] = accel
