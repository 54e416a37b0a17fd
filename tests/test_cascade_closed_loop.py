"""The cascade flying the plant's physics in-process (no sockets): the paper's claims that a
test can check in seconds. The full scenarios over MAVLink are the ground's (docs/results.md)."""

from __future__ import annotations

import numpy as np

from ground.trajectories import Hover, Spiral
from harness.inprocess import SCENARIO3_FAULTS, fly, preset


def test_hover_hold_is_still_within_millimetres():
    trace = fly(Hover((0.0, 0.0, -2.0)), preset("intsmc"), 4.0)
    assert trace.crashed_at_s is None
    assert trace.max_error_after(2.0) < 0.005


def test_position_step_converges_in_finite_time_without_large_overshoot():
    # A 1 m step north and 0.5 m up: the initial error of a hover reference.
    trace = fly(Hover((0.0, 0.0, -2.0)), preset("intsmc"), 8.0, initial_error_m=(-1.0, 0.0, 0.5))
    errors = np.array([np.linalg.norm(e) for e in trace.position_error_m])
    north = np.array([e[0] for e in trace.position_error_m])
    assert trace.max_error_after(6.0) < 0.02
    assert north.max() < 0.3  # overshoot beyond the target stays below 30 % of the step
    assert errors[-1] < 0.01


def test_intsmc_meets_the_papers_scenario1_bound_and_beats_ntsmc():
    """§4.1: INTSMC ‖e_p‖ ≤ 0.058 m after 5.9 s; NTSMC only ≤ 0.50 m. Shortened to 12 s."""
    intsmc = fly(Spiral(), preset("intsmc"), 12.0, initial_error_m=(-2.0, -2.0, -2.0))
    ntsmc = fly(Spiral(), preset("ntsmc"), 12.0, initial_error_m=(-2.0, -2.0, -2.0))
    assert intsmc.crashed_at_s is None and ntsmc.crashed_at_s is None
    assert intsmc.max_error_after(5.9) <= 0.058
    # The paper's central claim: the sensor-based law leaves a much smaller residual.
    assert ntsmc.max_error_after(5.9) > 5 * intsmc.max_error_after(5.9)
    s = np.array([np.linalg.norm(v) for v, t in zip(intsmc.sliding_outer, intsmc.time_s) if t >= 2.2])
    assert s.max() <= 0.066  # ‖s_p‖ ≤ 0.066 m within 2.2 s


def test_intsmc_keeps_flying_through_scenario3_faults():
    """§4.3: four successive half-effectiveness rotor faults; the controller is never told."""
    trace = fly(Spiral(), preset("intsmc"), 30.0, initial_error_m=(-2.0, -2.0, -2.0), faults=SCENARIO3_FAULTS)
    assert trace.crashed_at_s is None
    assert trace.max_error_after(5.9) < 0.5
    # After the last fault all four rotors need √2 × hover speed: ≈ 1000 rad/s, within limits.
    final = np.mean(trace.rotor_cmd[-500:], axis=0)
    assert np.all(final > 900.0) and np.all(final < 1200.0)


def test_ntsmc_loses_the_vehicle_in_scenario3():
    """§4.3: the model-based law is destabilised by the first fault (paper: crashes after 10 s)."""
    trace = fly(Spiral(), preset("ntsmc"), 20.0, initial_error_m=(-2.0, -2.0, -2.0), gusts=True,
                faults=SCENARIO3_FAULTS)
    assert trace.crashed_at_s is not None and trace.crashed_at_s > 10.0
