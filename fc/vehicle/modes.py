"""PX4 custom modes: how they are encoded, which of them this FC flies, and how the three ways a
ground station asks for a mode are decoded.

PX4 packs its mode into HEARTBEAT.custom_mode as `main_mode << 16 | sub_mode << 24`
(PX4-Autopilot src/modules/commander/px4_custom_mode.h, union px4_custom_mode: bytes
reserved, reserved, main_mode, sub_mode). QGroundControl (PX4FirmwarePlugin, exact custom_mode
match), MAVSDK (px4_custom_mode.h copy) and pymavlink (mavutil.interpret_px4_mode, main mode
first) decode it with that table, so the values here must be PX4's.

A mode change arrives as (docs/connecting.md, "Vehicle identity and modes"):
* SET_MODE (11): full 32-bit custom_mode (QGC; no ACK, the heartbeat confirms);
* MAV_CMD_DO_SET_MODE (176): param2 = main mode, param3 = sub mode (MAVSDK: offboard 6/0,
  hold 4/3; pymavlink set_mode_px4);
* MAV_CMD_DO_SET_MODE with param2 = the full custom_mode (some GCSs).
A main mode is a uint8, so param2 > 255 can only be a full custom_mode. Every PX4 custom_mode
has its low 16 bits zero, so it survives the float32 of a COMMAND_LONG parameter exactly.
"""

from __future__ import annotations

import math
from enum import Enum, IntEnum

from sitl_common.mavlink_io import mavlink


class PX4MainMode(IntEnum):
    """px4_custom_mode.h PX4_CUSTOM_MAIN_MODE_*."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE_LEGACY = 8
    SIMPLE = 9
    TERMINATION = 10


class PX4AutoSubMode(IntEnum):
    """px4_custom_mode.h PX4_CUSTOM_SUB_MODE_AUTO_*."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


class PX4PosctlSubMode(IntEnum):
    """px4_custom_mode.h PX4_CUSTOM_SUB_MODE_POSCTL_*."""

    POSCTL = 0
    ORBIT = 1
    SLOW = 2


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 (main, sub) mode: main << 16 | sub << 24."""
    if not (0 <= main <= 255 and 0 <= sub <= 255):
        raise ValueError(f"PX4 main and sub modes are uint8, got main={main}, sub={sub}")
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a 32-bit custom_mode (the low 16 bits are reserved in PX4)."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


class PX4Mode(Enum):
    """The PX4 modes a GCS can name, as (main, sub), with the names QGC shows
    (PX4FirmwarePlugin's mode table)."""

    MANUAL = (PX4MainMode.MANUAL, 0)
    STABILIZED = (PX4MainMode.STABILIZED, 0)
    ACRO = (PX4MainMode.ACRO, 0)
    ALTCTL = (PX4MainMode.ALTCTL, 0)
    POSCTL = (PX4MainMode.POSCTL, PX4PosctlSubMode.POSCTL)
    POSCTL_ORBIT = (PX4MainMode.POSCTL, PX4PosctlSubMode.ORBIT)
    OFFBOARD = (PX4MainMode.OFFBOARD, 0)
    AUTO_READY = (PX4MainMode.AUTO, PX4AutoSubMode.READY)
    AUTO_TAKEOFF = (PX4MainMode.AUTO, PX4AutoSubMode.TAKEOFF)
    AUTO_LOITER = (PX4MainMode.AUTO, PX4AutoSubMode.LOITER)
    AUTO_MISSION = (PX4MainMode.AUTO, PX4AutoSubMode.MISSION)
    AUTO_RTL = (PX4MainMode.AUTO, PX4AutoSubMode.RTL)
    AUTO_LAND = (PX4MainMode.AUTO, PX4AutoSubMode.LAND)
    AUTO_FOLLOW_TARGET = (PX4MainMode.AUTO, PX4AutoSubMode.FOLLOW_TARGET)
    AUTO_PRECLAND = (PX4MainMode.AUTO, PX4AutoSubMode.PRECLAND)

    @property
    def main(self) -> int:
        return int(self.value[0])

    @property
    def sub(self) -> int:
        return int(self.value[1])

    @property
    def custom_mode(self) -> int:
        return encode_custom_mode(self.main, self.sub)

    @property
    def display_name(self) -> str:
        return _QGC_NAMES[self]

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> PX4Mode | None:
        """The mode PX4 would enter for (main, sub), or None if PX4 has no such mode. PX4's
        commander reads the sub mode only for AUTO and POSCTL, so it is ignored otherwise."""
        if main not in (PX4MainMode.AUTO, PX4MainMode.POSCTL):
            sub = 0
        for mode in cls:
            if mode.main == main and mode.sub == sub:
                return mode
        return None


_QGC_NAMES = {
    PX4Mode.MANUAL: "Manual", PX4Mode.STABILIZED: "Stabilized", PX4Mode.ACRO: "Acro",
    PX4Mode.ALTCTL: "Altitude", PX4Mode.POSCTL: "Position", PX4Mode.POSCTL_ORBIT: "Orbit",
    PX4Mode.OFFBOARD: "Offboard", PX4Mode.AUTO_READY: "Ready", PX4Mode.AUTO_TAKEOFF: "Takeoff",
    PX4Mode.AUTO_LOITER: "Hold", PX4Mode.AUTO_MISSION: "Mission", PX4Mode.AUTO_RTL: "Return",
    PX4Mode.AUTO_LAND: "Land", PX4Mode.AUTO_FOLLOW_TARGET: "Follow Me", PX4Mode.AUTO_PRECLAND: "Precision Land",
}


class FlightMode(Enum):
    """The flight modes this FC flies, each one PX4 mode (value = the PX4Mode)."""

    POSCTL = PX4Mode.POSCTL
    ALTCTL = PX4Mode.ALTCTL  # sticks: tilt, climb rate, yaw rate (fc/vehicle/sticks.py)
    HOLD = PX4Mode.AUTO_LOITER
    TAKEOFF = PX4Mode.AUTO_TAKEOFF
    LAND = PX4Mode.AUTO_LAND
    OFFBOARD = PX4Mode.OFFBOARD
    ORBIT = PX4Mode.POSCTL_ORBIT  # entered by MAV_CMD_DO_ORBIT (fc/vehicle/orbit.py)
    MISSION = PX4Mode.AUTO_MISSION
    RTL = PX4Mode.AUTO_RTL

    @property
    def px4(self) -> PX4Mode:
        return self.value

    @property
    def custom_mode(self) -> int:
        return self.value.custom_mode

    @property
    def display_name(self) -> str:
        """The name QGC shows: Position, Altitude, Hold, Takeoff, Land, Offboard, Orbit, Mission, Return."""
        return self.value.display_name

    @property
    def is_auto(self) -> bool:
        """PX4's AUTO main mode (flag_control_auto_enabled in vehicle_control_mode)."""
        return self.value.main == PX4MainMode.AUTO

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode | None:
        mode = PX4Mode.from_main_sub(*decode_custom_mode(custom_mode))
        return _FLOWN.get(mode) if mode is not None else None


_FLOWN = {m.px4: m for m in FlightMode}
_FLOWN_NAMES = ", ".join(m.display_name for m in FlightMode)


def _resolve(main: int, sub: int) -> FlightMode | str:
    mode = PX4Mode.from_main_sub(main, sub)
    if mode is None:
        return f"unknown PX4 mode (main {main}, sub {sub})"
    flown = _FLOWN.get(mode)
    if flown is None:
        return f"{mode.display_name} mode is not supported by this vehicle (it flies {_FLOWN_NAMES})"
    return flown


def mode_from_set_mode(base_mode: int, custom_mode: int) -> FlightMode | str:
    """The mode a SET_MODE asks for, or the reason it cannot be flown.

    The custom-mode bit must be set (QGC's PX4FirmwarePlugin::setFlightMode always sets it);
    without it base_mode is a legacy MAV_MODE, which names no mode this FC flies. The armed
    bit of base_mode is ignored: arming is MAV_CMD_COMPONENT_ARM_DISARM's job.
    """
    if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base_mode {int(base_mode)} without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: only PX4 custom modes are supported"
    return _resolve(*decode_custom_mode(int(custom_mode) & 0xFFFFFFFF))


def _as_uint(value: float | None, what: str, limit: int) -> int | str:
    if value is None or not math.isfinite(value):
        return f"{what} missing ({value})"
    if value != math.floor(value) or not 0 <= value <= limit:
        return f"{what} must be an integer in [0, {limit}], got {value:g}"
    return int(value)


def mode_from_do_set_mode(param1: float, param2: float, param3: float) -> FlightMode | str:
    """The mode a MAV_CMD_DO_SET_MODE asks for, or the reason it cannot be flown.

    param1 = base_mode (needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), then either param2 = main mode
    and param3 = sub mode (MAVSDK, pymavlink; PX4's commander reads them so), or param2 = a full
    32-bit custom_mode (> 255, since a main mode is a uint8; param3 is then ignored).
    """
    base = _as_uint(param1, "param1 (base_mode)", 255)
    if isinstance(base, str):
        return base
    if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base_mode {base} without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: only PX4 custom modes are supported"
    main_or_full = _as_uint(param2, "param2 (custom main mode)", 0xFFFFFFFF)
    if isinstance(main_or_full, str):
        return main_or_full
    if main_or_full > 255:
        return _resolve(*decode_custom_mode(main_or_full))
    sub = 0 if param3 is None or (isinstance(param3, float) and math.isnan(param3)) else param3
    sub_mode = _as_uint(sub, "param3 (custom sub mode)", 255)
    if isinstance(sub_mode, str):
        return sub_mode
    return _resolve(main_or_full, sub_mode)
