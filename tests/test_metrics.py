"""The ground's metrics use the FC's own equations and the gains the FC flew with."""

from __future__ import annotations

import numpy as np
import pytest

from fc.quadrotor.euler_kinematics import euler_rates
from fc.quadrotor.rotational import inner_loop_signals
from fc.smc.surface import sliding_variable_kernel
from ground.metrics import LoopGainsInForce, logged_surface_gains, surface
from sitl_common.mcap_log import LogFile, McapLog

_PARAMS = {**{f"TR_LAM_{a}": v for a, v in zip("XYZ", (2.0, 2.0, 1.0))},
           **{f"TR_GAM_{a}": "1.4" for a in "XYZ"},
           **{f"RO_LAM_{a}": "1.0" for a in "RPYT"}, **{f"RO_GAM_{a}": "1.4" for a in "RPYT"}}


def test_trajectory_euler_rates_are_the_inner_loops_bits():
    # The metrics' η̇ over a logged trajectory and the FC's η̇ of one step: the same bits.
    rng = np.random.default_rng(7)
    n = 500
    euler = rng.uniform([-1.2, -1.2, -3.1], [1.2, 1.2, 3.1], (n, 3))
    rate = rng.normal(0.0, 3.0, (n, 3))
    rows = np.empty((n, 3))
    euler_rates(euler, rate, rows)
    z3, z4 = np.zeros(3), np.zeros(4)
    for k in range(n):
        eta_dot = np.empty(3)
        inner_loop_signals(euler[k], rate[k], z3, None, z3, z3, z3, 0.0, 0.0, 0.0, 0.0, 0.0,
                           np.empty((3, 3)), np.empty((3, 3)), eta_dot, np.empty(3), np.empty(4), np.empty(4),
                           np.empty(4), np.empty(4), z4)
        assert rows[k].tobytes() == eta_dot.tobytes(), k
    nan_rows = np.empty((1, 3))
    euler_rates(np.array([[np.nan, 0.1, 0.0]]), np.ones((1, 3)), nan_rows)
    assert np.isnan(nan_rows).all()


def test_surface_with_gains_in_force_is_eq3_kernel_row_by_row():
    rng = np.random.default_rng(3)
    e, e_dot = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    lam = np.tile([2.0, 2.0, 1.0], (50, 1))
    gam = np.full((50, 3), 1.4)
    lam[25:] = 3.0
    s = surface(e, e_dot, LoopGainsInForce(lam, gam))
    for k in (0, 24, 25, 49):
        assert s[k].tobytes() == sliding_variable_kernel(e[k], e_dot[k], lam[k], gam[k]).tobytes()


def _fc_log(path, snapshot, changes=()):
    with McapLog(path) as log:
        if snapshot is not None:
            log.metadata("parameters", {k: repr(v) if not isinstance(v, str) else v for k, v in snapshot.items()})
        channel = log.channel("/fc/params", "fc.Param", {"type": "object"})
        for t_us, name, value in changes:
            log.write(channel, t_us * 1000, {"name": name, "value": value})
    return LogFile(path)


def test_gains_come_from_the_log_and_follow_its_changes(tmp_path):
    times_us = np.arange(0, 10_000, 2_000)
    log = _fc_log(tmp_path / "fc.mcap", _PARAMS, [(4_000, "TR_LAM_Z", 3.0), (6_000, "RO_GAM_T", 1.2)])
    tr = logged_surface_gains(log, times_us, "translational")
    assert tr.lambda_.tolist() == [[2.0, 2.0, 1.0]] * 2 + [[2.0, 2.0, 3.0]] * 3
    assert (tr.gamma == 1.4).all()
    ro = logged_surface_gains(log, times_us, "rotational")
    assert ro.gamma[:, 3].tolist() == [1.4, 1.4, 1.4, 1.2, 1.2] and (ro.lambda_ == 1.0).all()


@pytest.mark.parametrize("snapshot, message", [
    (None, "no parameter snapshot"),
    ({k: v for k, v in _PARAMS.items() if k != "TR_GAM_Y"}, "lacks TR_GAM_Y"),
])
def test_missing_gains_are_an_error_not_table2(tmp_path, snapshot, message):
    log = _fc_log(tmp_path / "fc.mcap", snapshot)
    with pytest.raises(ValueError, match=message):
        logged_surface_gains(log, np.arange(3) * 2_000, "translational")
