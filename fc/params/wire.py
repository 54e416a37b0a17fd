"""How parameter values travel in PARAM_VALUE / PARAM_SET.

Encoding (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, what PX4 does): an INT32 parameter
travels as the four bytes of the int32 put into the float field (struct '<i' → '<f'), with
param_type MAV_PARAM_TYPE_INT32; a float parameter as itself with MAV_PARAM_TYPE_REAL32.
Who sends what in PARAM_SET:
* QGroundControl and MAVSDK (autopilot = PX4) send int parameters bytewise with their type
  (MAVSDK: MavlinkParameterClient::send_set_param_message, get_4_float_bytes_bytewise).
* MAVProxy, once it has seen a PX4 heartbeat and downloaded the parameters, also sends them
  bytewise with their type (mavproxy_param.py: handle_px4_param_value remembers the type,
  normalize_parameter_for_param_set_send packs '>i' → '>f').
* Plain pymavlink `param_set_send(name, 1)` and MAVProxy before its download send a C-cast
  float (1.0) with MAV_PARAM_TYPE_REAL32 (mavutil.param_set_send's default type).
Both are accepted, unambiguously: every int parameter lies in [−2²², 2²³) (enforced by
`ParamSpec`), where the bytes of a bytewise value read as a float are a denormal/zero/NaN and
the bytes of a cast value (a normal float) read as an int32 are ≥ 2²³ in magnitude. So an int
parameter's PARAM_SET is decoded bytewise when that gives an in-range integer, else as a cast
when the float is an integer (see `decode_param_set_value`). The reply is always bytewise with
the true type.
"""

from __future__ import annotations

import math
import struct

from fc.params.spec import INT_PARAM_MAX, INT_PARAM_MIN, ParamKind, ParamSpec, ParamValue
from sitl_common.mavlink_io import mavlink

PARAM_ID_MAX_CHARS = 16  # PARAM_VALUE.param_id is char[16]


def encode_param_value(value: ParamValue, kind: ParamKind) -> float:
    """The float that goes into PARAM_VALUE.param_value (bytewise for int parameters)."""
    if kind == "int":
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def bytewise_int(wire_value: float) -> int:
    """The int32 whose bytes are those of the float `wire_value` (inverse of the encoding)."""
    return struct.unpack("<i", struct.pack("<f", wire_value))[0]


def as_float32(value: float) -> float:
    """`value` as it arrives after a trip through a MAVLink float field."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def decode_param_set_value(spec: ParamSpec, wire_value: float, param_type: int) -> float:
    """The value a PARAM_SET means for `spec` (see the module docstring for the rule).

    Float parameters take the float as it is (whatever param_type says). Int parameters:
    bytewise when the bytes give an int inside the int-parameter window, else the float itself
    when it is an integer (C cast, e.g. pymavlink's default REAL32 send); otherwise the float
    itself, which `coerce` then refuses with a reason.
    """
    if spec.kind == "float":
        return float(wire_value)
    as_int = bytewise_int(wire_value)
    if INT_PARAM_MIN <= as_int <= INT_PARAM_MAX and param_type != mavlink.MAV_PARAM_TYPE_REAL32:
        return float(as_int)
    if math.isfinite(wire_value) and wire_value == math.floor(wire_value):
        return float(wire_value)
    if INT_PARAM_MIN <= as_int <= INT_PARAM_MAX:
        # REAL32-typed but the bytes are a small int: a bytewise sender that mislabelled the type.
        return float(as_int)
    return float(wire_value)


def param_name_from_id(param_id: bytes | str) -> str:
    """The parameter name in a param_id field (char[16], NUL-padded unless all 16 are used)."""
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\x00", 1)[0][:PARAM_ID_MAX_CHARS]
