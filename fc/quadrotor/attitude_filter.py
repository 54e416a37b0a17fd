"""Second-order command filter turning φ_r, θ_r from Eq. (34) into smooth η_c, η̇_c, η̈_c.

The inner loop (n = 4) needs ÿ_r, i.e. η̈_r, but the outer loop hands it only η_r. The paper is
silent; the usual answer is a critically damped second-order filter ẍ = ω²(x_r − x) − 2ζω ẋ
whose bandwidth sits above the outer loop's and below the inner loop's (docs/controller.md,
"Choices where the paper is silent", attitude command filter). It is discretised exactly
(zero-order hold of x_r over a step): a 2 × 2 matrix exponential, once.
"""

from __future__ import annotations

import numpy as np

from fc.jit import jit


@jit
def filter_update_kernel(ad, bd, a, b, position, rate, accel, target):
    """One exact ZOH step of every channel: [x; ẋ] ← Ad [x; ẋ] + Bd x_r, then ẍ = A[1] [x; ẋ] + B[1] x_r."""
    for i in range(position.size):
        x0, x1, x_r = position[i], rate[i], target[i]
        position[i] = ad[0, 0] * x0 + ad[0, 1] * x1 + bd[0] * x_r
        rate[i] = ad[1, 0] * x0 + ad[1, 1] * x1 + bd[1] * x_r
        accel[i] = a[1, 0] * position[i] + a[1, 1] * rate[i] + b[1] * x_r


class AttitudeCommandFilter:
    """`position`, `rate`, `accel`: the outputs, new arrays unless `outputs` gives three
    (e.g. views into the caller's η_c, η̇_c, η̈_c), which are then written in place."""

    def __init__(self, natural_freq_rad_s: float, damping: float, step_s: float, channels: int = 2,
                 outputs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        w, z = natural_freq_rad_s, damping
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        b = np.array([0.0, w * w])
        # Exact ZOH discretisation via the augmented matrix exponential.
        m = np.zeros((3, 3))
        m[:2, :2] = a * step_s
        m[:2, 2] = b * step_s
        from scipy.linalg import expm  # (only here: scipy.linalg costs a quarter second to import)

        e = expm(m)
        self.ad = e[:2, :2].copy()
        self.bd = e[:2, 2].copy()
        self.a = a
        self.b = b
        if outputs is None:
            outputs = (np.zeros(channels), np.zeros(channels), np.zeros(channels))
        if any(out.shape != (channels,) for out in outputs):
            raise ValueError(f"outputs must be three arrays of {channels} channels")
        self.position, self.rate, self.accel = outputs

    def reset(self, position: np.ndarray) -> None:
        self.position[:] = position
        self.rate[:] = 0.0
        self.accel[:] = 0.0

    def update(self, target) -> None:  # an array or tuple of floats, one per channel
        """Advance one step toward `target`; position, rate, accel are then the new outputs."""
        if len(target) != self.position.size:
            raise ValueError(f"need {self.position.size} targets, got {len(target)}")
        filter_update_kernel(self.ad, self.bd, self.a, self.b, self.position, self.rate, self.accel, target)
