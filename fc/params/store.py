"""The FC's parameter values: `ParameterStore` keeps them, by name and by param_index, validates
every change (range, type, finiteness, and group consistency: a gain change must still give a
valid `CascadeConfig`), tells its `on_change` listeners, and maps the controller parameters
one-to-one onto `fc.quadrotor.cascade_config.CascadeConfig` (fc/params/cascade.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from fc.params.cascade import CASCADE_PARAM_NAMES, cascade_config_from_values, values_from_cascade_config
from fc.params.spec import ParamSpec, ParamValue, ParamValueError
from fc.params.table import PARAMETERS, ParamTable
from fc.params.wire import as_float32
from fc.quadrotor.cascade_config import CascadeConfig


@dataclass(frozen=True)
class SetResult:
    """Outcome of `ParameterStore.set`: whether the value was taken, the value the parameter has
    now (the old one when refused; None for an unknown name) and why it was refused."""

    accepted: bool
    value_now: ParamValue | None
    reason: str = ""


ChangeListener = Callable[[str, ParamValue], None]


class ParameterStore:
    """The FC's parameter values, by name and by 0-based index (= order of the table).

    Built from a `ParamTable` (the built-in one plus what a controller registered) or any
    sequence of specs, which goes through the same checks. The store copies the table: the
    parameters, and so every param_index, are fixed for the store's life.

    `on_change` is a list of listeners `f(name, new_value)`, called after every accepted change
    that alters a value (not for a set to the value it already has).
    """

    def __init__(self, table: ParamTable | Iterable[ParamSpec] = PARAMETERS) -> None:
        if not isinstance(table, ParamTable):
            table = ParamTable(table)  # refuses duplicates and non-specs
        self._specs: tuple[ParamSpec, ...] = table.specs
        self._index: dict[str, int] = {spec.name: i for i, spec in enumerate(self._specs)}
        self._values: dict[str, ParamValue] = {s.name: s.default for s in self._specs}
        self._cascade_names = CASCADE_PARAM_NAMES & self._index.keys()
        self._has_cascade = self._cascade_names == CASCADE_PARAM_NAMES
        self.on_change: list[ChangeListener] = []

    # -- lookup
    @property
    def count(self) -> int:
        return len(self._specs)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self._specs)

    @property
    def specs(self) -> tuple[ParamSpec, ...]:
        return self._specs

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def index_of(self, name: str) -> int:
        return self._index[name]

    def spec(self, name: str) -> ParamSpec:
        return self._specs[self._index[name]]

    def spec_at(self, index: int) -> ParamSpec:
        return self._specs[index]

    def get(self, name: str) -> ParamValue:
        return self._values[name]

    def get_at(self, index: int) -> ParamValue:
        return self._values[self._specs[index].name]

    def snapshot(self) -> dict[str, ParamValue]:
        return dict(self._values)

    # -- changes
    def set(self, name: str, value: object) -> SetResult:
        """Validate and set one parameter; refused values leave the store untouched."""
        if name not in self._index:
            return SetResult(False, None, f"unknown parameter {name!r}")
        spec = self.spec(name)
        current = self._values[name]
        try:
            new = spec.coerce(value)
        except ParamValueError as exc:
            return SetResult(False, current, str(exc))
        if spec.kind == "float" and as_float32(float(new)) == as_float32(float(current)):
            # A GCS echoes back what it read (a float32): keep the exact stored value rather than
            # nudging e.g. γ = 5/3 to float32(5/3) when someone re-saves an unchanged parameter.
            return SetResult(True, current)
        if new == current:
            return SetResult(True, current)
        if name in self._cascade_names and self._has_cascade:
            candidate = dict(self._values)
            candidate[name] = new
            try:
                cascade_config_from_values(candidate)
            except ValueError as exc:
                return SetResult(False, current, f"{name} = {new:g} would make the controller configuration "
                                                 f"invalid: {exc}")
        self._values[name] = new
        self._notify(name, new)
        return SetResult(True, new)

    def update(self, values: Mapping[str, object]) -> tuple[str, ...]:
        """Set several parameters at once, all or nothing (ValueError naming the first refusal).
        Returns the names whose value changed."""
        coerced: dict[str, ParamValue] = {}
        for name, value in values.items():
            if name not in self._index:
                raise ValueError(f"unknown parameter {name!r}")
            try:
                coerced[name] = self.spec(name).coerce(value)
            except ParamValueError as exc:
                raise ValueError(str(exc)) from None
        candidate = dict(self._values)
        candidate.update(coerced)
        if self._has_cascade and coerced.keys() & self._cascade_names:
            cascade_config_from_values(candidate)  # raises ValueError if inconsistent
        changed = tuple(n for n in self.names if n in coerced and coerced[n] != self._values[n])
        self._values = candidate
        for name in changed:
            self._notify(name, candidate[name])
        return changed

    def reset_defaults(self) -> tuple[str, ...]:
        return self.update({s.name: s.default for s in self._specs if not s.read_only})

    def _notify(self, name: str, value: ParamValue) -> None:
        for listener in list(self.on_change):
            listener(name, value)

    # -- CascadeConfig mapping
    def to_cascade_config(self) -> CascadeConfig:
        """The controller configuration the parameters describe (always valid: every change was
        checked against it)."""
        return cascade_config_from_values(self._values)

    def from_cascade_config(self, config: CascadeConfig) -> tuple[str, ...]:
        """Set every controller parameter from `config` (all or nothing); returns changed names."""
        return self.update(values_from_cascade_config(config))

    def apply_preset(self, name: str) -> tuple[str, ...]:
        """`intsmc`, `ntsmc` or `vhg-ntsmc` (CascadeConfig.preset): a preset is a whole
        CascadeConfig, so it also resets the other controller parameters to Table 2."""
        return self.from_cascade_config(CascadeConfig.preset(name))
