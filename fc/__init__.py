"""The flight controller (docs/architecture.md)."""

from sitl_common.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()
