"""Second-order command filter turning φ_r, θ_r from Eq. (34) into smooth η_c, η̇_c, η̈_c.

The inner loop (n = 4) needs ÿ_r, i.e. η̈_r, but the outer loop hands it only η_r. The paper is
silent; the usual answer is a critically damped second-order filter ẍ = ω²(x_r − x) − 2ζω ẋ
whose bandwidth sits above the outer loop's and below the inner loop's (paper-notes). It is
discretised exactly (zero-order hold of x_r over a step): a 2 × 2 matrix exponential, once.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


class AttitudeCommandFilter:
    def __init__(self, natural_freq_rad_s: float, damping: float, step_s: float, channels: int = 2) -> None:
        w, z = natural_freq_rad_s, damping
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        b = np.array([0.0, w * w])
        # Exact ZOH discretisation via the augmented matrix exponential.
        m = np.zeros((3, 3))
        m[:2, :2] = a * step_s
        m[:2, 2] = b * step_s
        e = expm(m)
        self._ad = e[:2, :2].copy()
        self._bd = e[:2, 2].copy()
        self._a = a
        self._b = b
        self.position = np.zeros(channels)
        self.rate = np.zeros(channels)
        self.accel = np.zeros(channels)

    def reset(self, position: np.ndarray) -> None:
        self.position[:] = position
        self.rate[:] = 0.0
        self.accel[:] = 0.0

    def update(self, target: np.ndarray) -> None:
        """Advance one step toward `target`; position, rate, accel are then the new outputs."""
        ad, bd, a, b = self._ad, self._bd, self._a, self._b
        x0 = self.position.copy()
        x1 = self.rate
        self.position[:] = ad[0, 0] * x0 + ad[0, 1] * x1 + bd[0] * target
        new_rate = ad[1, 0] * x0 + ad[1, 1] * x1 + bd[1] * target
        self.rate[:] = new_rate
        self.accel[:] = a[1, 0] * self.position + a[1, 1] * self.rate + b[1] * target
