"""Metrics of a run, recomputed from its MCAP logs alone (never from the controller's claims):
the vehicle's true state from plant.mcap, the reference from ground.mcap, the attitude and
thrust commands and residual perturbations from fc.mcap.

Definitions (docs/results.md):
- e_p = P − P_r (plant ground truth − trajectory), s_p = e_p + Λ_tr sig(ė_p)^γ_tr (Eq. (3), the
  FC's own `fc.smc.surface` kernel) with the gains the FC flew with, read from fc.mcap (its
  parameter snapshot at start and every change after); a log without them is an error, never a
  silent fall-back to Table 2;
- max ‖e_p‖ for t ≥ 5.9 s and max ‖s_p‖ for t ≥ 2.2 s (the paper's §4.1 statements); per axis
  max |e_i| for t ≥ 5.9 s and max |s_i| for t ≥ 2.2 s;
- crash: the plant's ground-contact crash detector;
- inner loop: e_η = η − η_r with η_r = (φ_r, θ_r) of Eq. (34) and ψ_r of the trajectory, and also
  against the command filter's η_c; e_T/m = (T − T_r)/m with T the plant's true rotor thrust;
  per fault: the peak in [t_f, t_f + 1.5 s) and the maximum from t_f + 1.5 s to the next fault;
- s_ro = e_ro + Λ_ro sig(ė_ro)^γ_ro recomputed from the true attitude, rates and body-z specific
  force against η_c and ∫∫T_r/m; recovery time = first time after a fault from which ‖s_ro‖ ≤ 0.03 until the
  next fault;
- chattering: total variation of the rotor speed commands per second (rad/s per s, mean over the
  rotors) and the RMS of their step-to-step change;
- ε (Eq. (8)/(15)) as the FC logged it: ÿ measured − (v_eq + v_s);
- sensor faults (only for a run that has them, docs/sensor-faults.md): from the first one's time
  t_s to the crash or the end, max ‖e_p‖, and ‖e_p‖ at the end (null after a crash); the first
  health text ("Gyro #0 fail: STALE") and the first failsafe ("…: switching to Land") the FC
  sent, with their delays after t_s; the peaks of
  INTSMC's measured angular acceleration (‖inner.y_ddot_0[:3]‖∞, rad/s²) and of its inner
  increment (|inner.delta_u|, rad²/s²) as /fc/control/terms logged them, in the fault's first
  half second (before a vehicle that departs tumbles and the Euler-rate map makes any η̈ huge)
  and in the second before it (null for a law that logs none: NTSMC's are 0).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


from fc.log import OUTPUT_CODES
from fc.quadrotor.euler_kinematics import euler_rates
from fc.smc.surface import sliding_variable_kernel
from sitl_common.airframe import BEBOP2
from sitl_common.mcap_log import LogFile, read_topic
from sitl_common.rotations import wrap_pi  # works on arrays too

SRO_RECOVERED = 0.03  # the paper's ‖s_ro‖ bound after faults (§4.4)
INNER_SETTLE_S = 1.5  # the paper's recovery window after each fault (§4.3)
SENSOR_FAULT_WINDOW_S = 0.5  # the incremental terms' peaks: the sensor fault's first half second


@dataclass(frozen=True)
class LoopGainsInForce:
    """One loop's surface gains of Eq. (3) at each step of a run, as the FC used them: (n, k)."""

    lambda_: np.ndarray
    gamma: np.ndarray


# The FC parameters holding each loop's Eq. (3) gains, per channel (docs/parameters.md).
_SURFACE_PARAMS = {"translational": ("TR", "XYZ"), "rotational": ("RO", "RPYT")}


def logged_surface_gains(fc_log: LogFile, times_us: np.ndarray, loop: str) -> LoopGainsInForce:
    """Λ and γ of `loop` at each of `times_us`, from the FC's log: the parameter snapshot it
    wrote at start (metadata "parameters") and every change on /fc/params after (in force from
    its log time on). Raises ValueError when the log does not hold them: metrics computed with
    assumed gains would hide a logging bug."""
    prefix, axes = _SURFACE_PARAMS[loop]
    names = [f"{prefix}_{kind}_{a}" for kind in ("LAM", "GAM") for a in axes]
    snapshot = fc_log.metadata.get("parameters")
    if snapshot is None:
        raise ValueError(f"{fc_log.path}: no parameter snapshot (metadata 'parameters'): the FC's gains are unknown")
    missing = [n for n in names if n not in snapshot]
    if missing:
        raise ValueError(f"{fc_log.path}: the parameter snapshot lacks {', '.join(missing)}")
    values = np.empty((len(times_us), len(names)))
    values[:] = [float(snapshot[n]) for n in names]
    for t_ns, change in fc_log.topic_messages("/fc/params"):
        if change.get("name") in names and change.get("accepted", True) and change.get("value") is not None:
            values[times_us >= t_ns // 1000, names.index(change["name"])] = float(change["value"])
    k = len(axes)
    return LoopGainsInForce(np.ascontiguousarray(values[:, :k]), np.ascontiguousarray(values[:, k:]))


def surface(e: np.ndarray, e_dot: np.ndarray, gains: LoopGainsInForce) -> np.ndarray:
    """Eq. (3), s = e + Λ sig(ė)^γ, row by row with the gains in force: the FC's kernel."""
    return sliding_variable_kernel(np.ascontiguousarray(e, dtype=np.float64),
                                   np.ascontiguousarray(e_dot, dtype=np.float64), gains.lambda_, gains.gamma)


@dataclass
class RunData:
    t: np.ndarray  # s, the common step grid
    position: np.ndarray  # (n, 3) true
    velocity: np.ndarray
    euler: np.ndarray  # (n, 3) rad, true
    rate: np.ndarray  # (n, 3) rad/s, true
    rotor_speed: np.ndarray  # (n, 4) true
    thrust_n: np.ndarray  # (n,) true rotor thrust
    specific_force_z: np.ndarray  # (n,) true body-z specific force (what the accelerometer reads)
    wind: np.ndarray  # (n, 3)
    crashed: np.ndarray  # (n,) bool
    effectiveness: np.ndarray  # (n, 4)
    ref_p: np.ndarray
    ref_v: np.ndarray
    ref_yaw: np.ndarray
    eta_r: np.ndarray  # (n, 3) Eq. (34) output + ψ_r (NaN where the FC did not control)
    eta_c: np.ndarray  # (n, 3) command filter output
    eta_c_dot: np.ndarray
    thrust_per_mass_r: np.ndarray
    rotor_cmd: np.ndarray  # (n, 4)
    eps_outer: np.ndarray  # (n, 3)
    eps_inner: np.ndarray  # (n, 4)
    s_inner_fc: np.ndarray  # (n, 4) the FC's own s_ro (for the figures)
    outer_gains: LoopGainsInForce  # Λ_tr, γ_tr at each step
    inner_gains: LoopGainsInForce  # Λ_ro, γ_ro at each step
    run: dict


def _rows_at(table_t_us: np.ndarray, times: np.ndarray) -> np.ndarray:
    """For each time, the row of a table logged at it, or −1 (tables are in time order)."""
    order = np.argsort(table_t_us, kind="stable")
    sorted_t = table_t_us[order]
    k = np.clip(np.searchsorted(sorted_t, times), 0, max(0, len(sorted_t) - 1))
    found = (len(sorted_t) > 0) & (sorted_t[k] == times) if len(sorted_t) else np.zeros(len(times), bool)
    return np.where(found, order[k] if len(sorted_t) else -1, -1)


def _take(column: np.ndarray, rows: np.ndarray, width: int | None = None) -> np.ndarray:
    """column[rows] with NaN where rows is −1; shape (n,) or (n, width)."""
    shape = (len(rows),) if column.ndim == 1 else (len(rows), column.shape[1])
    out = np.full(shape, math.nan)
    ok = rows >= 0
    out[ok] = column[rows[ok]]
    return out if width is None or out.ndim == 2 else out.reshape(-1, 1)


def load_run(run_dir: Path) -> RunData:
    """The signals the metrics and figures use, on the ground's setpoint grid, from the three
    logs of a run (any log format version: docs/logs.md)."""
    run = json.loads((run_dir / "run.json").read_text())
    plant_log, ground_log, fc_log = (LogFile(run_dir / name) for name in ("plant.mcap", "ground.mcap", "fc.mcap"))
    plant = plant_log.table("/plant/state")
    # Format 1 kept the force breakdown in its own channel at every step; 2 has the thrust and
    # specific force in the state.
    forces = plant_log.table("/plant/forces") if plant_log.format_version == 1 else plant
    ref = ground_log.table("/ground/reference")
    fc = fc_log.table("/fc/control")
    plant_t, forces_t, ref_t, fc_t = (table.t_ns // 1000 for table in (plant, forces, ref, fc))
    times = np.intersect1d(np.intersect1d(ref_t, plant_t), forces_t)
    times = times[times <= round(run["duration_s"] * 1e6)]
    if not len(times):
        raise ValueError(f"{run_dir}: the logs have no common time steps")
    at_plant, at_forces, at_ref, at_fc = (_rows_at(t, times) for t in (plant_t, forces_t, ref_t, fc_t))
    if fc_log.format_version >= 2:
        # The cascade's signals are those of the last control step; a step that did not control
        # (idle, stopped) has none, as format 1's records left them out.
        controlled = _take(fc["status.output"], at_fc) == OUTPUT_CODES["control"]
        at_fc_control = np.where(controlled, at_fc, -1)
    else:
        at_fc_control = at_fc

    def fc_column(path: str, width: int) -> np.ndarray:
        column = fc.get(path, width)
        return _take(column, at_fc_control, width)

    # ψ_r is the trajectory's heading (Eq. (34) takes the measured ψ as input).
    ref_yaw = _take(ref["yaw_rad"], at_ref)
    eta_r = np.column_stack([fc_column("conversion.roll_r", 1), fc_column("conversion.pitch_r", 1), ref_yaw])
    eta_r[~np.isfinite(eta_r[:, 0]), 2] = math.nan
    return RunData(
        t=times / 1e6,
        position=_take(plant["position_ned_m"], at_plant), velocity=_take(plant["velocity_ned_m_s"], at_plant),
        euler=np.radians(_take(plant["euler_deg"], at_plant)), rate=_take(plant["rate_body_rad_s"], at_plant),
        rotor_speed=_take(plant["rotor_speed_rad_s"], at_plant),
        thrust_n=-_take(forces["rotor_force_n"], at_forces)[:, 2],
        specific_force_z=_take(forces["specific_force_m_s2"], at_forces)[:, 2],
        wind=_take(plant["wind_ned_m_s"], at_plant), crashed=_take(plant["crashed"], at_plant) > 0.5,
        effectiveness=_take(plant["effectiveness"], at_plant),
        ref_p=_take(ref["position_ned_m"], at_ref), ref_v=_take(ref["velocity_ned_m_s"], at_ref), ref_yaw=ref_yaw,
        eta_r=eta_r, eta_c=fc_column("conversion.eta_c", 3), eta_c_dot=fc_column("conversion.eta_c_dot", 3),
        thrust_per_mass_r=fc_column("conversion.thrust_per_mass_r", 1)[:, 0],
        rotor_cmd=fc_column("allocation.rotor_speed", 4),
        eps_outer=fc_column("outer.epsilon", 3), eps_inner=fc_column("inner.epsilon", 4),
        s_inner_fc=fc_column("inner.s", 4),
        outer_gains=logged_surface_gains(fc_log, times, "translational"),
        inner_gains=logged_surface_gains(fc_log, times, "rotational"), run=run,
    )


def outer_sliding_variable(d: RunData) -> np.ndarray:
    """s_p = e + Λ sig(ė)^γ (paper Eq. (3)) of the outer loop from the true position and
    velocity against the reference, with the gains the FC flew with; (n, 3)."""
    return surface(d.position - d.ref_p, d.velocity - d.ref_v, d.outer_gains)


def _max_after(t: np.ndarray, x: np.ndarray, t0: float, t1: float = math.inf) -> float:
    mask = (t >= t0) & (t < t1) & np.isfinite(x)
    return float(np.max(x[mask])) if np.any(mask) else math.nan


def _clean(value):
    if isinstance(value, float):
        return None if not math.isfinite(value) else round(value, 9)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def compute_metrics(run_dir: Path) -> dict:
    d = load_run(run_dir)
    run = d.run
    t = d.t
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.002
    # Outer loop.
    e = d.position - d.ref_p
    s = outer_sliding_variable(d)
    e_norm = np.linalg.norm(e, axis=1)
    s_norm = np.linalg.norm(s, axis=1)
    crash_idx = np.flatnonzero(d.crashed)
    crash_time = float(t[crash_idx[0]]) if len(crash_idx) else None
    alive = t < crash_time if crash_time is not None else np.ones_like(t, dtype=bool)
    end = crash_time if crash_time is not None else math.inf

    outer = {
        "max_ep_after_5p9_m": _max_after(t, e_norm, 5.9, end),
        "max_sp_after_2p2_m": _max_after(t, s_norm, 2.2, end),
        "max_sp_m": _max_after(t, s_norm, 0.0, end),
        **{f"max_abs_e{a}_m": _max_after(t, np.abs(e[:, i]), 5.9, end) for i, a in enumerate("xyz")},
        **{f"max_abs_s{a}_m": _max_after(t, np.abs(s[:, i]), 2.2, end) for i, a in enumerate("xyz")},
        "time_of_max_ex_s": _argmax_time(t, np.abs(e[:, 0]), 5.9, end),
        "time_of_max_ey_s": _argmax_time(t, np.abs(e[:, 1]), 5.9, end),
        "rms_ep_after_5p9_m": _rms_after(t, e_norm, 5.9, end),
    }
    # Inner loop, true attitude against the commands.
    eta_err_r = d.euler - d.eta_r
    eta_err_r[:, 2] = wrap_pi(eta_err_r[:, 2])
    eta_err_c = d.euler - d.eta_c
    eta_err_c[:, 2] = wrap_pi(eta_err_c[:, 2])
    eta_r_norm_deg = np.degrees(np.linalg.norm(eta_err_r, axis=1))
    eta_c_norm_deg = np.degrees(np.linalg.norm(eta_err_c, axis=1))
    e_tm = d.thrust_n / BEBOP2.mass_kg - d.thrust_per_mass_r
    # s_ro from the truth. Channel 4 integrates (T/m − T_r/m) with T/m the quantity the loop
    # regulates, the body-z specific force (rotor thrust plus the small aerodynamic z force),
    # here the plant's true one; e_T/m above uses the rotor thrust alone (the paper's T).
    e4_dot = np.nancumsum(np.nan_to_num(-d.specific_force_z - d.thrust_per_mass_r)) * dt
    e4 = np.cumsum(e4_dot) * dt
    eta_dot = np.empty((len(t), 3))
    euler_rates(np.ascontiguousarray(d.euler), np.ascontiguousarray(d.rate), eta_dot)
    e_ro = np.column_stack([eta_err_c, e4])
    e_ro_dot = np.column_stack([eta_dot - d.eta_c_dot, e4_dot])
    s_ro = surface(e_ro, e_ro_dot, d.inner_gains)
    s_ro_norm = np.linalg.norm(s_ro, axis=1)
    faults = sorted({f["time_s"] for f in run.get("faults", [])})
    per_fault = []
    bounds = faults + [run["duration_s"]]
    for i, tf in enumerate(faults):
        nxt = min(bounds[i + 1], end)
        per_fault.append({
            "fault_time_s": tf,
            "peak_eeta_first_1p5s_deg": _max_after(t, eta_r_norm_deg, tf, min(tf + INNER_SETTLE_S, nxt)),
            "max_eeta_after_1p5s_deg": _max_after(t, eta_r_norm_deg, tf + INNER_SETTLE_S, nxt),
            "max_eeta_c_after_1p5s_deg": _max_after(t, eta_c_norm_deg, tf + INNER_SETTLE_S, nxt),
            "max_et_after_1p5s_m_s2": _max_after(t, np.abs(e_tm), tf + INNER_SETTLE_S, nxt),
            "sro_recovery_s": _recovery_time(t, s_ro_norm, tf, nxt),
        })
    first_fault = faults[0] if faults else end
    inner = {
        "max_eeta_deg_1p5s_to_first_fault": _max_after(t, eta_r_norm_deg, 1.5, first_fault),
        "max_eeta_c_deg_1p5s_to_first_fault": _max_after(t, eta_c_norm_deg, 1.5, first_fault),
        "max_et_m_s2_1p5s_to_first_fault": _max_after(t, np.abs(e_tm), 1.5, first_fault),
        "faults": per_fault,
        "max_eeta_after_recovery_deg": _nanmax([f["max_eeta_after_1p5s_deg"] for f in per_fault]),
        "max_et_after_recovery_m_s2": _nanmax([f["max_et_after_1p5s_m_s2"] for f in per_fault]),
        "sro_recovery_s": _nanmax([f["sro_recovery_s"] for f in per_fault]),
    }
    # Chattering: how much the rotor commands move.
    cmd = d.rotor_cmd[alive]
    diffs = np.abs(np.diff(cmd, axis=0))
    duration_alive = float(np.sum(alive)) * dt
    chatter = {
        "rotor_cmd_total_variation_rad_s_per_s": float(np.nanmean(np.nansum(diffs, axis=0)) / duration_alive) if duration_alive > 0 else math.nan,
        "rotor_cmd_step_rms_rad_s": float(np.sqrt(np.nanmean(diffs ** 2))) if diffs.size else math.nan,
        "rotor_speed_total_variation_rad_s_per_s": float(np.nanmean(np.nansum(np.abs(np.diff(d.rotor_speed[alive], axis=0)), axis=0)) / duration_alive) if duration_alive > 0 else math.nan,
    }
    eps = {
        "max_eps_outer_m_s2": _max_after(t, np.linalg.norm(d.eps_outer, axis=1), 2.2, end),
        "rms_eps_outer_m_s2": _rms_after(t, np.linalg.norm(d.eps_outer, axis=1), 2.2, end),
        "max_eps_inner_pqr": _max_after(t, np.linalg.norm(d.eps_inner[:, :3], axis=1), 2.2, end),
        "rms_eps_inner_pqr": _rms_after(t, np.linalg.norm(d.eps_inner[:, :3], axis=1), 2.2, end),
        "max_eps_inner_thrust_m_s2": _max_after(t, np.abs(d.eps_inner[:, 3]), 2.2, end),
    }
    sensor = {"sensor_faults": _sensor_fault_metrics(run_dir, run, t, e_norm, end)} if run.get("sensor_faults") else {}
    return _clean({
        "scenario": run["scenario"], "controller": run["controller"], "duration_s": run["duration_s"],
        "crashed": crash_time is not None, "crash_time_s": crash_time,
        "outer": outer, "inner": inner, "chattering": chatter, "residual_perturbation": eps,
        "max_wind_m_s": float(np.nanmax(np.abs(d.wind))) if len(t) else math.nan,
        "steps": int(len(t)), **sensor,
    })


def _sensor_fault_metrics(run_dir: Path, run: dict, t: np.ndarray, e_norm: np.ndarray, end: float) -> dict:
    """What a sensor fault did (the module docstring's list), from its time to `end`."""
    t_s = min(f["time_s"] for f in run["sensor_faults"])
    texts = [(t_ns / 1e9, m["message"]) for t_ns, m in read_topic(run_dir / "fc.mcap", "/fc/log")
             if t_s <= t_ns / 1e9 < end]
    flagged = next(((ts, m) for ts, m in texts if " fail: " in m), (math.nan, None))
    failsafe = next(((ts, m) for ts, m in texts if ": switching to " in m), (math.nan, None))
    terms = LogFile(run_dir / "fc.mcap").table("/fc/control/terms")
    tt = terms.t_ns / 1e9
    rate_dot = np.max(np.abs(terms.get("inner.y_ddot_0", 4)[:, :3]), axis=1)
    delta_u = np.max(np.abs(terms.get("inner.delta_u", 4)), axis=1)
    incremental = bool(np.any(delta_u != 0.0))  # (a law without an incremental term logs zeros)

    def peak(x: np.ndarray, t0: float, t1: float) -> float:
        return _max_after(tt, x, t0, t1) if incremental else math.nan

    return {
        "time_s": t_s,
        "max_ep_after_fault_m": _max_after(t, e_norm, t_s, end),
        "final_ep_m": float(e_norm[-1]) if math.isinf(end) and len(e_norm) else math.nan,
        "flagged": flagged[1], "flagged_after_s": flagged[0] - t_s,
        "failsafe": failsafe[1], "failsafe_after_s": failsafe[0] - t_s,
        "max_rate_dot_0_fault_0p5s_rad_s2": peak(rate_dot, t_s, min(end, t_s + SENSOR_FAULT_WINDOW_S)),
        "max_rate_dot_0_before_fault_rad_s2": peak(rate_dot, t_s - 1.0, t_s),
        "max_delta_u_fault_0p5s_rad2_s2": peak(delta_u, t_s, min(end, t_s + SENSOR_FAULT_WINDOW_S)),
        "max_delta_u_before_fault_rad2_s2": peak(delta_u, t_s - 1.0, t_s),
    }


def _argmax_time(t, x, t0, t1):
    mask = (t >= t0) & (t < t1) & np.isfinite(x)
    if not np.any(mask):
        return math.nan
    idx = np.flatnonzero(mask)
    return float(t[idx[np.argmax(x[mask])]])


def _rms_after(t, x, t0, t1=math.inf):
    mask = (t >= t0) & (t < t1) & np.isfinite(x)
    return float(np.sqrt(np.mean(x[mask] ** 2))) if np.any(mask) else math.nan


def _recovery_time(t, x, t0, t1):
    mask = (t >= t0) & (t < t1)
    if not np.any(mask):
        return math.nan
    tt, xx = t[mask], x[mask]
    above = np.flatnonzero(~(xx <= SRO_RECOVERED))
    if len(above) == 0:
        return 0.0
    if above[-1] == len(xx) - 1:
        return math.nan  # never recovered in the window
    return float(tt[above[-1] + 1] - t0)


def _nanmax(values):
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return max(finite) if finite else math.nan


def write_results(run_dir: Path, paper: dict | None = None) -> dict:
    metrics = compute_metrics(run_dir)
    metrics["paper"] = paper or {}
    (run_dir / "results.json").write_text(json.dumps(metrics, indent=2, sort_keys=True))
    return metrics
