"""Pieces shared by the plant, the flight controller and the ground script.

Only facts both sides must agree on live here: the airframe table (rotor numbering, geometry,
spin), frame conventions and rotations, the MAVLink codec set-up and the MCAP logger.
"""

from sitl_common.numba_cache import configure as _configure_numba_cache  # noqa: E402

_configure_numba_cache()
