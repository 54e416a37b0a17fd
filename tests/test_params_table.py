"""The parameter table (fc/params/table.py, fc/params/specs/*.toml): the group files load into the
built-in table, malformed files are refused with the file and parameter named, and a controller
can register its own parameters without moving anyone's param_index."""

from __future__ import annotations

from pathlib import Path

import pytest

from fc.params.cascade import CASCADE_PARAM_NAMES, cascade_config_from_values
from fc.params.spec import ParamSpec
from fc.params.store import ParameterStore
from fc.params.table import BUILTIN_GROUPS, PARAMETERS, SPECS_DIR, ParamTable, load_builtin_specs, load_group
from fc.quadrotor.cascade_config import CascadeConfig
from sitl_common.config_io import ConfigError
from sitl_common.sim_protocol import SYSTEM_ID

CONTROLLER_GAIN = ParamSpec("CTL_GAIN", 0.5, "float", minimum=0.0, min_exclusive=True, group="My controller",
                            description="a registered controller's gain")


def test_builtin_groups_are_the_spec_files_in_table_order():
    assert sorted(BUILTIN_GROUPS) == sorted(p.stem for p in SPECS_DIR.glob("*.toml"))
    groups = [spec.group for spec in PARAMETERS]
    # Each file is one contiguous group, in BUILTIN_GROUPS order.
    assert [g for i, g in enumerate(groups) if i == 0 or groups[i - 1] != g] == [
        load_group(SPECS_DIR / f"{name}.toml")[0].group for name in BUILTIN_GROUPS]
    assert ParamTable.builtin().specs == PARAMETERS


def test_defaults_agree_with_the_code_they_mirror():
    """The TOML defaults are literals; these are the values they stand for."""
    defaults = {spec.name: spec.default for spec in PARAMETERS}
    assert cascade_config_from_values(defaults) == CascadeConfig()
    assert defaults["MAV_SYS_ID"] == SYSTEM_ID
    assert CASCADE_PARAM_NAMES == {n for n in defaults if n.startswith(("TR_", "RO_", "FC_", "UNC_"))}


def write_group(tmp_path: Path, body: str, group: str = 'group = "Test group"\n') -> Path:
    path = tmp_path / "test.toml"
    path.write_text(group + body, encoding="utf-8")
    return path


@pytest.mark.parametrize("body, expected", [
    ('[A_B]\ndefault = 1\ndescription = "d"\n', dict(kind="float", default=1.0)),
    ('[A_B]\ntype = "int"\ndefault = 2\nmin = 0\nmax = 3\ndescription = "d"\n',
     dict(kind="int", default=2, minimum=0, maximum=3, min_exclusive=False)),
    ('[A_B]\ndefault = 1.5\nabove = 1.0\nbelow = 2.0\nunit = "m"\ndescription = "d"\n',
     dict(minimum=1.0, maximum=2.0, min_exclusive=True, max_exclusive=True, unit="m")),
    ('[A_B]\ntype = "int"\ndefault = 0\nchoices = { 0 = "off", 1 = "on" }\ndescription = "d"\n',
     dict(choices=((0, "off"), (1, "on")))),
    ('[A_B]\ntype = "int"\ndefault = 7\nmin = 0\nmax = 9\nread_only = true\ndescription = "d"\n',
     dict(read_only=True)),
])
def test_group_file_keys_map_onto_param_spec(tmp_path, body, expected):
    (spec,) = load_group(write_group(tmp_path, body))
    assert spec.name == "A_B" and spec.group == "Test group" and spec.description == "d"
    for field, value in expected.items():
        assert getattr(spec, field) == value and type(getattr(spec, field)) is type(value), field


@pytest.mark.parametrize("body, group, message", [
    ('[A]\ndefault = 1.0\ndescription = "d"\n', "", "needs group"),
    ("", 'group = "G"\n', "defines no parameters"),
    ('[A]\ndefault = 1.0\ndescription = "d"\nmn = 0.0\n', None, "unknown key(s) mn"),
    ('[A]\ndefault = 1.0\n', None, "missing description"),
    ('[A]\ndefault = "1"\ndescription = "d"\n', None, "[A].default: expected int or float"),
    ('[A]\ndefault = true\ndescription = "d"\n', None, "[A].default: expected int or float"),
    ('[A]\ntype = "bool"\ndefault = 1\ndescription = "d"\n', None, '[A].type: expected "float" or "int"'),
    ('[A]\ntype = "int"\ndefault = 1.0\nmin = 0\nmax = 2\ndescription = "d"\n', None, "must be an integer"),
    ('[A]\ntype = "int"\ndefault = 1\ndescription = "d"\n', None, "needs bounds or choices"),
    ('[A]\ndefault = 1.0\nmin = 0.0\nabove = 0.0\ndescription = "d"\n', None, "min (≥) or above (>)"),
    ('[A]\ndefault = 3.0\nmax = 2.0\ndescription = "d"\n', None, "A must be ≤ 2, got 3"),
    ('[A]\ntype = "int"\ndefault = 0\nchoices = { x = "off" }\ndescription = "d"\n', None, "integer values"),
    ('[lower]\ndefault = 1.0\ndescription = "d"\n', None, "UPPER_SNAKE"),
    ('A = 1\n', None, "[A]: expected a table"),
    ('[A\n', None, "invalid TOML"),
])
def test_malformed_group_files_are_refused_naming_file_and_parameter(tmp_path, body, group, message):
    path = write_group(tmp_path, body, 'group = "G"\n' if group is None else group)
    with pytest.raises(ConfigError) as error:
        load_group(path)
    assert message in str(error.value) and str(path) in str(error.value)


def test_a_spec_file_missing_from_builtin_groups_is_an_error(tmp_path):
    for name in BUILTIN_GROUPS:
        (tmp_path / f"{name}.toml").write_text((SPECS_DIR / f"{name}.toml").read_text(encoding="utf-8"),
                                               encoding="utf-8")
    assert load_builtin_specs(tmp_path) == PARAMETERS
    write_group(tmp_path, '[A_B]\ndefault = 1.0\ndescription = "d"\n')
    with pytest.raises(ConfigError, match="test.toml not in BUILTIN_GROUPS"):
        load_builtin_specs(tmp_path)


def test_a_controller_registers_its_parameters_after_the_builtin_ones():
    table = ParamTable.builtin()
    table.register([CONTROLLER_GAIN])
    assert table.specs[:len(PARAMETERS)] == PARAMETERS and table.specs[-1] is CONTROLLER_GAIN
    assert "CTL_GAIN" in table and len(table) == len(PARAMETERS) + 1
    store = ParameterStore(table)
    assert store.index_of("CTL_GAIN") == len(PARAMETERS) and store.get("CTL_GAIN") == 0.5
    assert store.set("CTL_GAIN", 2.0).accepted and not store.set("CTL_GAIN", 0.0).accepted
    assert store.to_cascade_config() == CascadeConfig()  # the built-in mapping is untouched
    table.register([ParamSpec("CTL_OTHER", 1.0, "float", group="My controller")])
    assert store.count == len(PARAMETERS) + 1  # the store copied the table when it was built
    assert len(ParamTable.builtin()) == len(PARAMETERS)  # no table shares state with another


@pytest.mark.parametrize("specs, error, message", [
    ([PARAMETERS[0]], ValueError, "TR_LAM_X is defined twice"),
    ([CONTROLLER_GAIN, CONTROLLER_GAIN], ValueError, "CTL_GAIN is defined twice"),
    ([ParamSpec("CTL_X", 1.0, "float")], ValueError, "needs a group"),
    ([CONTROLLER_GAIN, {"name": "CTL_Y"}], TypeError, "ParamSpec objects"),
])
def test_register_refuses_duplicates_and_bad_specs_all_or_nothing(specs, error, message):
    table = ParamTable.builtin()
    with pytest.raises(error, match=message):
        table.register(specs)
    assert table.specs == PARAMETERS
    with pytest.raises(error, match=message):
        ParameterStore([*PARAMETERS, *specs])
