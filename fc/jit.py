"""The flight controller's compilation switch for its per-step kernels.

One control step (500 Hz) evaluates a few hundred floating-point operations on 3- and 4-vectors.
As numpy ufunc calls each costs ~0.5 µs of overhead, so the laws' inner loops (`fc.smc`, the
rotational loop's kinematics, the sensor filters) are small numba kernels that the classes call
once per step: one dispatch (~1 µs) instead of tens of ufunc calls. The kernel *is* the
implementation; there is no separate numpy version of the same equation.

`cache=True` keeps the compiled code in `__pycache__`, so a fresh FC process loads it instead of
compiling (seconds the first time, well under a second afterwards). `fastmath=False`: IEEE
semantics, no reassociation, so the kernels compute what the source says, operation by operation.
`NUMBA_DISABLE_JIT=1` runs the same source interpreted (with numpy scalars; slow but identical in
meaning), for stepping through with a debugger.
"""

from __future__ import annotations

import numba

from sitl_common import rotations

jit = numba.njit(cache=True, fastmath=False, nogil=True)

# Shared helpers the kernels call, compiled from their one source (sitl_common.rotations).
wrap_pi = jit(rotations.wrap_pi)
quat_to_dcm = jit(rotations.quat_to_dcm)
quat_to_euler = jit(rotations.quat_to_euler)
