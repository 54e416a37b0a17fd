"""Scenario files: a variant extends its base and states only what differs."""

from __future__ import annotations

import pytest

from ground.scenario import load_scenario
from sitl_common.config_io import ConfigError


def test_shipped_variants_are_their_base_plus_the_difference():
    s2, s3, axis = (load_scenario(n) for n in ("scenario2", "scenario3", "scenario3_axis_priority"))
    assert s3.gusts == s2.gusts and s3.uncertainty == s2.uncertainty and s3.initial == s2.initial
    assert len(s3.faults) == 4 and not s2.faults  # paper §4.3: Scenario 2 plus the rotor faults
    assert (axis.faults, axis.gusts, axis.trajectory) == (s3.faults, s3.gusts, s3.trajectory)
    assert axis.fc_params == {"FC_ALLOC": 1} and axis.paper == s3.paper and axis.name == "scenario3_axis_priority"
    s44 = load_scenario("section4_4")
    assert s44.controllers == ("vhg-ntsmc",) and set(s44.paper) == {"vhg-ntsmc"}  # not Scenario 3's numbers


def test_tables_merge_arrays_replace_and_paths_are_relative(tmp_path):
    (tmp_path / "base.toml").write_text(
        'duration_s = 10.0\ncontrollers = ["intsmc", "ntsmc"]\n[trajectory]\nkind = "hover"\n'
        '[fc_params]\nFC_ALLOC = 1\nTR_K1_X = 2.0\n[[faults]]\ntime_s = 1.0\nrotor = 1\neffectiveness = 0.5\n'
        '[paper.intsmc]\nmax_ep_after_5p9_m = 0.1\n[paper.ntsmc]\ncrashed = true\n')
    (tmp_path / "variant.toml").write_text(
        'extends = "base.toml"\ncontrollers = ["intsmc"]\n[fc_params]\nTR_K1_X = 3.0\n'
        '[[faults]]\ntime_s = 2.0\nrotor = 2\neffectiveness = 0.0\n')
    v = load_scenario(str(tmp_path / "variant.toml"))
    assert v.name == "variant" and v.duration_s == 10.0
    assert v.fc_params == {"FC_ALLOC": 1, "TR_K1_X": 3.0}
    assert [(f.time_s, f.rotor) for f in v.faults] == [(2.0, 2)]
    assert v.paper == {"intsmc": {"max_ep_after_5p9_m": 0.1}}


@pytest.mark.parametrize("files, message", [
    ({"a.toml": 'extends = "b.toml"\n', "b.toml": 'extends = "a.toml"\n'}, "extends itself"),
    ({"a.toml": 'extends = "missing.toml"\n'}, "unknown scenario"),
    ({"a.toml": "extends = 3\n"}, "extends must be"),
])
def test_bad_extends_is_a_clear_error(tmp_path, files, message):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_scenario(str(tmp_path / "a.toml"))
