"""Build frozen configuration dataclasses from TOML tables, with clear errors.

Used by the plant's configuration file, the FC's and the ground's scenario files, so a user's typo
("mass_kgg") is reported with its dotted path instead of being ignored.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the offending key."""


def load_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"configuration file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None


def from_dict(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Instantiate dataclass `cls` from `data`, recursing into nested dataclasses and tuples."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a table, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown key(s) {', '.join(unknown)}; "
            f"known: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(hints[name], value, f"{where}.{name}" if where else name)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from None


def replace_path(obj: T, dotted: str, value: Any) -> T:
    """Return a copy of a nested frozen dataclass with `a.b.c` set to `value` (converted)."""
    head, _, rest = dotted.partition(".")
    fields = {f.name for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
    if head not in fields:
        raise ConfigError(f"unknown setting {dotted!r}; known here: {', '.join(sorted(fields))}")
    current = getattr(obj, head)
    if rest:
        new = replace_path(current, rest, value)
    else:
        new = _convert(typing.get_type_hints(type(obj))[head], value, dotted)
    try:
        return dataclasses.replace(obj, **{head: new})  # type: ignore[type-var]
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{dotted}: {exc}") from None


def with_overrides(obj: T, overrides: list[tuple[str, Any]]) -> T:
    """Apply dotted-key overrides together, validating once at the end (so that settings that
    depend on each other, like a start in the air and its altitude, can change together)."""
    data = to_dict(obj)
    for dotted, value in overrides:
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"unknown setting {dotted!r}")
            node = node[part]
        if not isinstance(node, dict) or parts[-1] not in node:
            known = ", ".join(sorted(node)) if isinstance(node, dict) else ""
            raise ConfigError(f"unknown setting {dotted!r}; known here: {known}")
        node[parts[-1]] = value
    return from_dict(type(obj), data, "")


def toml_text(data: dict[str, Any], table: str = "") -> str:
    """Nested tables of scalars and arrays of scalars as TOML text (what the run files need; the
    standard library reads TOML but does not write it). Floats keep every digit (repr)."""
    scalars, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            scalars.append(f"{key} = {_toml_value(value, f'{table}.{key}' if table else key)}")
    out = ([f"[{table}]"] if table and scalars else []) + scalars
    for key, value in tables:
        out.append(toml_text(value, f"{table}.{key}" if table else key))
    return "\n".join(line for line in out if line)


def _toml_value(value: Any, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    raise ConfigError(f"{where}: cannot write {type(value).__name__} to TOML")


def to_dict(obj: Any) -> Any:
    """Dataclass → plain dict (for logging the configuration a run used)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _convert(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in args:
            if option is type(None):
                if value is None:
                    return None
                continue
            try:
                return _convert(option, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: invalid value {value!r}")
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        return from_dict(hint, value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if typing.get_origin(hint) is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: expected one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    return value
