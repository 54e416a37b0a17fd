"""The plant: the simulated Bebop 2 behind PX4's simulator protocol (docs/architecture.md)."""

from sitl_common.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()
