"""The plant's ahead-of-time compilation switch.

The physics runs five model evaluations per 2 ms control period; interpreted Python needs about
100 µs for one (bench/), numba about 1 µs. `NUMBA_DISABLE_JIT=1` runs the same source interpreted,
which is how a reader steps through it with a debugger.
"""

from __future__ import annotations

import numba

# cache=True keeps compiled code in __pycache__, so a new plant process starts in about a second.
jit = numba.njit(cache=True, fastmath=False, nogil=True)
