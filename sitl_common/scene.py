"""The 3D scene of a run as Foxglove `foxglove.SceneUpdate` messages (protobuf): the vehicle
(arms and rotors as primitives, each rotor coloured by its effectiveness μ, thrust arrows) and
paths drawn segment by segment (docs/foxglove.md).

Frames are those of the logs' /tf (sitl_common.foxglove_schemas): the vehicle entity lives in
``body`` (FRD, frame-locked, so it moves with /tf), the paths in ``ned``.

Encoding. Building the SDK's message objects costs ~0.3 ms per vehicle update here, too much
next to a 54 µs plant step. A message of a fixed shape is therefore encoded once by the SDK with
marker values, and each update patches the numbers into a copy of those bytes
(`ProtobufTemplate`): doubles are fixed 8-byte fields in protobuf, and the timestamp's varints
are written at the marker's 5-byte width (a varint may carry redundant continuation bytes; every
protobuf parser reads them). tests/test_foxglove.py decodes the patched bytes against the SDK's
own encoding of the same values.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np

from sitl_common.airframe import Airframe
from sitl_common.jit import jit

__all__ = [
    "PATH_SEGMENT_S",
    "SCENE_PERIOD_S",
    "PathSegments",
    "ProtobufTemplate",
    "VehicleScene",
    "mu_colour",
    "scene_schema",
]

SCENE_PERIOD_S = 0.04  # the vehicle scene at 25 Hz of simulated time
PATH_SEGMENT_S = 0.5  # a path entity per half second (points at SCENE_PERIOD_S)
_SEGMENT_POINTS = round(PATH_SEGMENT_S / SCENE_PERIOD_S) + 1  # and the previous segment's last point
_MARK_SEC, _MARK_NSEC = 0x7FFFFFF3, 999_999_937  # 5-byte varints
_NS_PER_S = 1_000_000_000
_HEALTHY = (0.15, 0.8, 0.25)
_LOST = (0.9, 0.1, 0.1)
_HEALTHY_RGB, _LOST_RGB = np.array(_HEALTHY), np.array(_LOST)
ARROW_HOVER_LENGTH_M = 0.15  # a rotor's thrust arrow at the thrust of hover (weight / 4)


def scene_schema() -> tuple[str, str, bytes]:
    """(name, encoding, data) of foxglove.SceneUpdate's protobuf schema, from the SDK."""
    from foxglove.messages import SceneUpdate

    schema = SceneUpdate.get_schema()
    return schema.name, schema.encoding, bytes(schema.data)


def _varint5(value: int) -> bytes:
    """`value` (< 2**35) as a 5-byte protobuf varint (redundant continuation bytes)."""
    out = bytearray(5)
    for k in range(5):
        out[k] = (value >> (7 * k)) & 0x7F | (0x80 if k < 4 else 0)
    return bytes(out)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


class ProtobufTemplate:
    """The bytes of one message with `marks` (distinct doubles) and the timestamp markers at
    known offsets; `fill` returns a copy with the values written there."""

    def __init__(self, encoded: bytes, marks: Sequence[float], text_marks: Sequence[bytes] = ()) -> None:
        self.template = np.frombuffer(encoded, np.uint8).copy()
        offsets = [self._find(encoded, struct.pack("<d", m)) for m in marks]
        self._double_index = (np.array(offsets, np.int64)[:, None] + np.arange(8)).ravel() if offsets else \
            np.zeros(0, np.int64)
        self._sec = self._find_all(encoded, _varint(_MARK_SEC))
        self._nsec = self._find_all(encoded, _varint(_MARK_NSEC))
        self._texts = [(self._find(encoded, t), len(t)) for t in text_marks]
        self._out = self.template.copy()

    @staticmethod
    def _find(data: bytes, pattern: bytes) -> int:
        first = data.find(pattern)
        if first < 0 or data.find(pattern, first + 1) >= 0:
            raise ValueError("a template marker must occur exactly once")
        return first

    @staticmethod
    def _find_all(data: bytes, pattern: bytes) -> list[int]:
        found, pos = [], data.find(pattern)
        while pos >= 0:
            found.append(pos)
            pos = data.find(pattern, pos + 1)
        return found

    def fill(self, time_ns: int, values: np.ndarray, texts: Sequence[bytes] = ()) -> bytes:
        out = self._out
        if self._double_index.size:
            out[self._double_index] = np.ascontiguousarray(values, np.float64).reshape(-1).view(np.uint8)
        sec, nsec = divmod(int(time_ns), _NS_PER_S)
        sec_bytes, nsec_bytes = np.frombuffer(_varint5(sec), np.uint8), np.frombuffer(_varint5(nsec), np.uint8)
        for pos in self._sec:
            out[pos:pos + 5] = sec_bytes
        for pos in self._nsec:
            out[pos:pos + 5] = nsec_bytes
        for (pos, n), text in zip(self._texts, texts):
            out[pos:pos + n] = np.frombuffer(text, np.uint8)
        return out.tobytes()


@jit
def vehicle_values_kernel(effectiveness, thrust_n, lost, healthy, arrow_hover_m, hover_thrust_n, out):
    """The vehicle scene's numbers (plant's idle moment, 25 Hz; numpy's small-array calls cost
    60 µs here): per rotor its colour, `mu_colour`'s (μ within [0, 1], NaN as 0), for the disc
    (out[0:12]) and the arrow (out[12 + 4 i: 15 + 4 i]), and the arrow's length, arrow_hover_m
    at the hover thrust, 0 for a thrust that is not positive and finite (out[15 + 4 i])."""
    for i in range(4):
        m = effectiveness[i]
        if not m > 0.0:  # (NaN too)
            m = 0.0
        elif m > 1.0:
            m = 1.0
        for c in range(3):
            colour = lost[c] + (healthy[c] - lost[c]) * m
            out[3 * i + c] = colour
            out[12 + 4 * i + c] = colour
        t = thrust_n[i]
        out[15 + 4 * i] = arrow_hover_m * t / hover_thrust_n if 0.0 < t < math.inf else 0.0


def _marks(n: int, base: float) -> list[float]:
    return [base + 0.0078125 * k for k in range(n)]  # exact binary fractions, all distinct


def mu_colour(mu: float) -> tuple[float, float, float]:
    """Rotor colour of effectiveness μ: green when healthy (1), red when lost (0)."""
    m = float(np.nan_to_num(np.clip(mu, 0.0, 1.0), nan=0.0))
    return tuple(float(c) for c in _LOST_RGB + (_HEALTHY_RGB - _LOST_RGB) * m)


class VehicleScene:
    """The vehicle entity (id ``vehicle``, frame ``body``): a central body, four arms, four
    rotor discs coloured by μ and four thrust arrows (along −z of FRD: up) of length
    ARROW_HOVER_LENGTH_M at the hover thrust. `encode(t, μ, thrust)` patches the template."""

    def __init__(self, airframe: Airframe = Airframe()) -> None:
        from foxglove.messages import (ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, Pose, Quaternion,
                                       SceneEntity, SceneUpdate, Timestamp, Vector3)

        self.hover_thrust_n = airframe.mass_kg * airframe.gravity_m_s2 / 4.0
        hubs = airframe.rotor_positions_m
        radius = airframe.rotor_radius_aero_m
        identity = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        up = Quaternion(x=0.0, y=math.sqrt(0.5), z=0.0, w=math.sqrt(0.5))  # +x of the arrow → −z (FRD up)
        grey = Color(r=0.35, g=0.35, b=0.38, a=1.0)
        marks = iter(_marks(4 * 7, 1000.0))
        self._n_marks = 4 * 7  # per rotor: disc rgb, arrow rgb, shaft length

        def mark() -> float:
            return next(marks)

        cubes = [CubePrimitive(pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=identity),
                               size=Vector3(x=0.11, y=0.06, z=0.04), color=grey)]
        cylinders, arrows = [], []
        for x, y, z in hubs.tolist():
            half = math.atan2(y, x) / 2.0
            cubes.append(CubePrimitive(
                pose=Pose(position=Vector3(x=x / 2, y=y / 2, z=z),
                          orientation=Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))),
                size=Vector3(x=math.hypot(x, y), y=0.012, z=0.008), color=grey))
        for x, y, z in hubs.tolist():
            cylinders.append(CylinderPrimitive(
                pose=Pose(position=Vector3(x=x, y=y, z=z - 0.01), orientation=identity),
                size=Vector3(x=2 * radius, y=2 * radius, z=0.006), bottom_scale=1.0, top_scale=1.0,
                color=Color(r=mark(), g=mark(), b=mark(), a=0.85)))
        for x, y, z in hubs.tolist():
            arrows.append(ArrowPrimitive(
                pose=Pose(position=Vector3(x=x, y=y, z=z - 0.015), orientation=up),
                color=Color(r=mark(), g=mark(), b=mark(), a=0.9), shaft_length=mark(),
                shaft_diameter=0.008, head_length=0.025, head_diameter=0.02))
        entity = SceneEntity(timestamp=Timestamp(_MARK_SEC, _MARK_NSEC), frame_id="body", id="vehicle",
                             frame_locked=True, cubes=cubes, cylinders=cylinders, arrows=arrows)
        self.template = ProtobufTemplate(SceneUpdate(entities=[entity]).encode(), _marks(self._n_marks, 1000.0))
        self._values = np.zeros(self._n_marks)

    def values(self, effectiveness: np.ndarray, thrust_n: np.ndarray) -> np.ndarray:
        """The template's numbers, in marker order (disc colours, then per arrow colour, length):
        `vehicle_values_kernel` (float64 arrays of 4)."""
        vehicle_values_kernel(effectiveness, thrust_n, _LOST_RGB, _HEALTHY_RGB, ARROW_HOVER_LENGTH_M,
                              self.hover_thrust_n, self._values)
        return self._values

    def encode(self, time_ns: int, effectiveness: Sequence[float], thrust_n: Sequence[float]) -> bytes:
        return self.template.fill(time_ns, self.values(effectiveness, thrust_n))


class PathSegments:
    """A path in ``ned`` drawn as line-strip entities ``<prefix>/<k>`` of PATH_SEGMENT_S each
    (lifetime 0: they stay), so every message has the same small size however long the run.
    `add(t, p)` at SCENE_PERIOD_S; returns a finished segment's message, or None."""

    def __init__(self, prefix: str, colour: tuple[float, float, float], thickness_m: float = 0.02) -> None:
        from foxglove.messages import Color, LinePrimitive, LinePrimitiveLineType, Point3, SceneEntity, SceneUpdate, Timestamp

        n = _SEGMENT_POINTS
        marks = _marks(3 * n, 2000.0)
        points = [Point3(x=marks[3 * k], y=marks[3 * k + 1], z=marks[3 * k + 2]) for k in range(n)]
        self._id_mark = f"{prefix}/#####9".encode()
        line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=thickness_m, scale_invariant=False,
                             points=points, color=Color(r=colour[0], g=colour[1], b=colour[2], a=1.0))
        entity = SceneEntity(timestamp=Timestamp(_MARK_SEC, _MARK_NSEC), frame_id="ned", id=self._id_mark.decode(),
                             lines=[line])
        self.prefix = prefix
        self.template = ProtobufTemplate(SceneUpdate(entities=[entity]).encode(), marks, [self._id_mark])
        self._points = np.zeros((n, 3))
        self._count = 0
        self._segment = 0
        self.last_time_ns = 0  # the newest point's time: the closing segment's (see flush)

    def add(self, time_ns: int, position_ned_m: Sequence[float]) -> bytes | None:
        self.last_time_ns = time_ns
        pts = self._points
        if self._count == 0 and self._segment == 0:
            pts[0] = position_ned_m  # the first segment starts where the path does
            self._count = 1
        pts[self._count] = position_ned_m
        self._count += 1
        if self._count < pts.shape[0]:
            return None
        return self._emit(time_ns)

    def flush(self) -> bytes | None:
        """The unfinished segment (its last point repeated), at the end of a run, stamped with
        its newest point's time (`last_time_ns`), not the time the run was stopped at: where a
        SIGTERM lands between two steps must not change a lockstep log."""
        if self._count <= 1:
            return None
        self._points[self._count:] = self._points[self._count - 1]
        return self._emit(self.last_time_ns)

    def _emit(self, time_ns: int) -> bytes:
        data = self.template.fill(time_ns, self._points, [self.entity_id(self._segment).encode()])
        self._points[0] = self._points[-1]
        self._count = 1
        self._segment += 1
        return data

    def entity_id(self, segment: int) -> str:
        return f"{self.prefix}/{segment:06d}"
