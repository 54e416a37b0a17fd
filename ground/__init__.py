"""The ground script: scenarios, sweeps, metrics and figures over MAVLink (docs/architecture.md)."""

from sitl_common.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()
