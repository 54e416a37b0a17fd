"""The sensor-based terms of INTSMC (paper Eq. (13)–(14)): the measured output acceleration ÿ0
and the measured actuator state u0, for both loops, passed through one and the same filter.

Why filter, and why the same filter (paper-notes, "sensor-based terms"): the incremental law
subtracts ÿ0 and adds u0, so any lag between them is an error the law acts on every sample.
Filtering both identically keeps them synchronised, as INDI implementations do (Sun's FTC
simulation: first order, T = 0.02 s; Paparazzi: second-order Butterworth). Without a filter
the rotor spin-up reaction torque makes the yaw channel oscillate at half the sampling rate
(shown in docs/controller.md).

Measurements (all from sensors, nothing from the controllers' model):
- outer loop: ÿ0 = P̈ measured = L_IB f + g (accelerometer f, attitude from odometry);
  u0 = L_IB [0, 0, f_z]: the measured thrust vector per mass (the accelerometer's body-z
  specific force is the thrust per mass plus the small aerodynamic z force);
- inner loop: Ω̇ by backward difference of the gyro, T/m = −f_z; u0 = ω² from RAW_RPM.
"""

from __future__ import annotations

import numpy as np

from fc.state import Estimate


class FirstOrderFilter:
    """y_k = y_{k-1} + α (x_k − y_{k-1}), α = Δt/(T + Δt) (backward Euler of T ẏ + y = x).
    T = 0 passes the input through."""

    def __init__(self, size: int, time_constant_s: float, step_s: float) -> None:
        self.alpha = 1.0 if time_constant_s <= 0 else step_s / (time_constant_s + step_s)
        self.value = np.zeros(size)
        self.initialised = False

    def update(self, x: np.ndarray) -> np.ndarray:
        if not self.initialised:
            self.value[:] = x
            self.initialised = True
        else:
            self.value += self.alpha * (x - self.value)
        return self.value

    def reset(self) -> None:
        self.initialised = False


class IncrementalTerms:
    """Filtered ÿ0 / u0 for the translational (3) and rotational (Ω̇, T/m, ω²) loops."""

    def __init__(self, time_constant_s: float, step_s: float) -> None:
        self.step_s = step_s
        # One filter per signal, all with the same dynamics (synchronisation).
        self._accel = FirstOrderFilter(3, time_constant_s, step_s)
        self._thrust_vec = FirstOrderFilter(3, time_constant_s, step_s)
        self._rate_dot = FirstOrderFilter(3, time_constant_s, step_s)
        self._thrust_per_mass = FirstOrderFilter(1, time_constant_s, step_s)
        self._rotor_sq = FirstOrderFilter(4, time_constant_s, step_s)
        self._last_rate = np.zeros(3)
        self._have_rate = False
        self.rate_dot_raw = np.zeros(3)  # unfiltered gyro derivative (for ε logging)
        self.accel_ned_0 = np.zeros(3)
        self.thrust_vector_0 = np.zeros(3)
        self.rate_dot_0 = np.zeros(3)
        self.thrust_per_mass_0 = 0.0
        self.rotor_speed_sq_0 = np.zeros(4)
        self._buf3 = np.zeros(3)
        self._buf1 = np.zeros(1)

    def reset(self) -> None:
        for f in (self._accel, self._thrust_vec, self._rate_dot, self._thrust_per_mass, self._rotor_sq):
            f.reset()
        self._have_rate = False

    def update(self, est: Estimate, body_to_ned: np.ndarray) -> None:
        rate = est.rate_body_rad_s
        if self._have_rate:
            np.subtract(rate, self._last_rate, out=self.rate_dot_raw)
            self.rate_dot_raw /= self.step_s
        else:
            self.rate_dot_raw[:] = 0.0
            self._have_rate = True
        self._last_rate[:] = rate
        f_z = est.specific_force_body_m_s2[2]
        self.accel_ned_0[:] = self._accel.update(est.accel_ned_m_s2)
        np.multiply(body_to_ned[:, 2], f_z, out=self._buf3)
        self.thrust_vector_0[:] = self._thrust_vec.update(self._buf3)
        self.rate_dot_0[:] = self._rate_dot.update(self.rate_dot_raw)
        self._buf1[0] = -f_z
        self.thrust_per_mass_0 = float(self._thrust_per_mass.update(self._buf1)[0])
        self.rotor_speed_sq_0[:] = self._rotor_sq.update(est.rotor_speed_rad_s * est.rotor_speed_rad_s)
