"""The flight controller's parameters, PX4-style (docs/parameters.md, "Where the parameters are
defined"):

* `specs/*.toml` — the table, one file per group; `table.py` loads it (`PARAMETERS`, the
  built-in table) and holds `ParamTable`, into which a controller registers its own parameters;
* `spec.py` — what one parameter is (`ParamSpec`) and the rules a value must pass;
* `store.py` — `ParameterStore`, the values, validated, with change listeners;
* `cascade.py` — the controller parameters ↔ `CascadeConfig`;
* `wire.py` — the bytewise MAVLink encoding of values;
* `doc.py` — docs/parameters.md (`python -m fc.params.doc`).

The parameter protocol itself (PARAM_REQUEST_LIST / _READ / PARAM_SET) lives with the links it
serves, in fc/links/param_protocol.py. Import from the submodules: this package imports nothing,
so that reading the table does not load the controller.
"""
