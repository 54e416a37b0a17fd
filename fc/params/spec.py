"""What one parameter is: `ParamSpec` (name, type, default, range, unit, meaning) and the rules a
value must pass to be taken (`ParamSpec.coerce`)."""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from sitl_common.mavlink_io import mavlink

ParamKind = Literal["float", "int"]
ParamValue = float | int

_NAME_PATTERN = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")  # PX4-style, and PARAM_VALUE.param_id is char[16]
# Integers whose float32 bit pattern is a signalling NaN (−8388607 … −4194305) do not survive a
# float round trip in Python (the NaN is quietened), and the bytewise/cast disambiguation
# (fc/params/wire.py) needs |v| < 2²³: int parameters must stay inside this window.
INT_PARAM_MIN = -(1 << 22)
INT_PARAM_MAX = (1 << 23) - 1
_FLOAT32_MAX = 3.4028234663852886e38


class ParamValueError(ValueError):
    """A value a parameter cannot take; the message says why (it is sent to the GCS)."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (PX4-style UPPER_SNAKE, ≤ 16 characters), default, type, range.

    Bounds are inclusive unless `min_exclusive` / `max_exclusive`; None = unbounded.
    `choices` lists the admissible values of an enumerated int parameter with their meaning.
    `validator` may add a rule the bounds cannot express: it returns a reason, or None if fine.
    `read_only` parameters reject every value but their default.
    """

    name: str
    default: ParamValue
    kind: ParamKind
    minimum: float | None = None
    maximum: float | None = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    unit: str = ""
    description: str = ""
    group: str = ""
    choices: tuple[tuple[int, str], ...] = ()
    read_only: bool = False
    validator: Callable[[ParamValue], str | None] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not _NAME_PATTERN.match(self.name):
            raise ValueError(f"parameter name {self.name!r} must be UPPER_SNAKE, 1 to 16 characters")
        if self.kind not in ("float", "int"):
            raise ValueError(f"{self.name}: kind must be 'float' or 'int', got {self.kind!r}")
        if self.kind == "int":
            # An int parameter must be bounded (by min/max or by its choices) inside the window
            # where the bytewise and C-cast encodings cannot be confused (fc/params/wire.py).
            choice_values = [v for v, _ in self.choices]
            low = self.minimum if self.minimum is not None else (min(choice_values) if choice_values else None)
            high = self.maximum if self.maximum is not None else (max(choice_values) if choice_values else None)
            if low is None or high is None or low < INT_PARAM_MIN or high > INT_PARAM_MAX:
                raise ValueError(f"{self.name}: an int parameter needs bounds or choices inside "
                                 f"[{INT_PARAM_MIN}, {INT_PARAM_MAX}]")
            if any(not INT_PARAM_MIN <= v <= INT_PARAM_MAX for v in choice_values):
                raise ValueError(f"{self.name}: a choice lies outside [{INT_PARAM_MIN}, {INT_PARAM_MAX}]")
        elif self.choices:
            raise ValueError(f"{self.name}: only int parameters have choices")
        # The default must pass the parameter's own rules (catches typos in the table).
        self.coerce(self.default)

    @property
    def mav_param_type(self) -> int:
        return mavlink.MAV_PARAM_TYPE_INT32 if self.kind == "int" else mavlink.MAV_PARAM_TYPE_REAL32

    def coerce(self, value: object) -> ParamValue:
        """`value` as this parameter stores it (int or float), or ParamValueError saying why not."""
        if not isinstance(value, numbers.Real):
            raise ParamValueError(f"{self.name} needs a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ParamValueError(f"{self.name} must be finite, got {number}")
        if abs(number) > _FLOAT32_MAX:
            raise ParamValueError(f"{self.name}: {number:g} is outside the float32 range of MAVLink")
        result: ParamValue
        if self.kind == "int":
            if number != math.floor(number):
                raise ParamValueError(f"{self.name} is an integer parameter, got {number:g}")
            result = int(number)
        else:
            result = number
        if self.read_only and result != self.default:
            raise ParamValueError(f"{self.name} is read-only (fixed at {self.default})")
        if self.choices and result not in {v for v, _ in self.choices}:
            allowed = ", ".join(f"{v} ({label})" for v, label in self.choices)
            raise ParamValueError(f"{self.name} must be one of {allowed}, got {result}")
        if not self._in_bounds(number):
            allowed = self.range_text()
            allowed = f"in {allowed}" if allowed[0] in "([" else allowed
            raise ParamValueError(f"{self.name} must be {allowed}, got {number:g}")
        if self.validator is not None:
            reason = self.validator(result)
            if reason:
                raise ParamValueError(f"{self.name}: {reason}")
        return result

    def _in_bounds(self, number: float) -> bool:
        if self.minimum is not None:
            if number < self.minimum or (self.min_exclusive and number == self.minimum):
                return False
        if self.maximum is not None:
            if number > self.maximum or (self.max_exclusive and number == self.maximum):
                return False
        return True

    def range_text(self) -> str:
        """The admissible set in interval notation, e.g. '(1, 2)', '> 0', '[0, 60]'."""
        if self.read_only:
            return f"read-only ({self.default})"
        if self.choices:
            return "; ".join(f"{v} = {label}" for v, label in self.choices)
        low, high = self.minimum, self.maximum
        if low is None and high is None:
            return "any"
        if high is None:
            return f"{'>' if self.min_exclusive else '≥'} {low:g}"
        if low is None:
            return f"{'<' if self.max_exclusive else '≤'} {high:g}"
        return f"{'(' if self.min_exclusive else '['}{low:g}, {high:g}{')' if self.max_exclusive else ']'}"
