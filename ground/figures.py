"""The paper's figure set for a run, and side-by-side comparisons, as PNG (matplotlib, Agg).

Every figure is drawn from the logs (ground.metrics.load_run), so `ground report` redraws them.

Figures are built on matplotlib's object API (`matplotlib.figure.Figure` rendered by the Agg
canvas), not pyplot: no global figure registry, so runs flown side by side (`ground demo
--jobs`) draw their figures in parallel threads, and pyplot's import (~1 s) is never paid.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from ground.metrics import RunData, load_run, outer_sliding_variable
from sitl_common.airframe import BEBOP2
from sitl_common.sim_protocol import ROTOR_SPEED_MAX_RAD_S, ROTOR_SPEED_MIN_RAD_S

_DPI = 110

_LABELS = {"intsmc": "INTSMC", "ntsmc": "NTSMC", "vhg-ntsmc": "VHG-NTSMC"}


def _label(d: RunData) -> str:
    return _LABELS.get(d.run["controller"], d.run["controller"])


def _fault_lines(ax, d: RunData) -> None:
    for f in d.run.get("faults", []):
        if f["time_s"] <= d.t[-1]:
            ax.axvline(f["time_s"], color="0.6", lw=0.8, ls=":")


def figure_set(run_dir: Path) -> list[Path]:
    d = load_run(run_dir)
    out = []
    out.append(_trajectory_3d([d], run_dir / "fig_trajectory_3d.png"))
    out.append(_position([d], run_dir / "fig_position_errors.png"))
    out.append(_attitude(d, run_dir / "fig_attitude_thrust.png"))
    out.append(_rotors([d], run_dir / "fig_rotor_speeds.png"))
    out.append(_residuals([d], run_dir / "fig_residual_perturbations.png"))
    out.append(_inner_sliding([d], run_dir / "fig_inner_sliding.png"))
    if np.nanmax(np.abs(d.wind)) > 0:
        out.append(_gusts(d, run_dir / "fig_gusts.png"))
    return out


def comparison_set(run_dirs: list[Path], out_dir: Path, stem: str) -> list[Path]:
    runs = [load_run(r) for r in run_dirs]
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        _trajectory_3d(runs, out_dir / f"{stem}_trajectory_3d.png"),
        _position(runs, out_dir / f"{stem}_position_errors.png"),
        _rotors(runs, out_dir / f"{stem}_rotor_speeds.png"),
        _residuals(runs, out_dir / f"{stem}_residual_perturbations.png"),
        _inner_sliding(runs, out_dir / f"{stem}_inner_sliding.png"),
    ]


def _figure(figsize: tuple[float, float], wspace_in: float = 0.0) -> Figure:
    """A figure with fixed margins in inches (room for tick labels, axis labels and a title).
    Fixed margins instead of tight/constrained layout, and titles at a fixed height (`y=1.0`,
    no placement search): those lay every tick label out again on each pass, which was most of
    a figure's cost."""
    width, height = figsize
    fig = Figure(figsize=figsize)
    fig.subplots_adjust(left=0.95 / width, right=1.0 - 0.2 / width, bottom=0.55 / height, top=1.0 - 0.4 / height,
                        hspace=0.15, wspace=wspace_in / (width / 2.0))
    return fig


def _save(fig: Figure, path: Path) -> Path:
    # zlib level 1: a third of the encoding time for files ~1.5× larger.
    fig.savefig(path, dpi=_DPI, pil_kwargs={"compress_level": 1})
    return path


def _trajectory_3d(runs: list[RunData], path: Path) -> Path:
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)

    fig = _figure((6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    d0 = runs[0]
    ax.plot(d0.ref_p[:, 0], d0.ref_p[:, 1], -d0.ref_p[:, 2], "k--", lw=1.2, label="reference")
    for d in runs:
        ax.plot(d.position[:, 0], d.position[:, 1], -d.position[:, 2], lw=1.2, label=_label(d))
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("height −z [m]")
    ax.legend(loc="upper left")
    ax.set_title(d0.run["scenario"], y=1.0)
    return _save(fig, path)


def _position(runs: list[RunData], path: Path) -> Path:
    fig = _figure((10, 7), wspace_in=1.0)
    axes = fig.subplots(3, 2, sharex=True)
    for d in runs:
        e = d.position - d.ref_p
        s = outer_sliding_variable(d)
        for i, a in enumerate("xyz"):
            axes[i, 0].plot(d.t, e[:, i], lw=1, label=_label(d))
            axes[i, 1].plot(d.t, s[:, i], lw=1, label=_label(d))
            axes[i, 0].set_ylabel(f"e_{a} [m]")
            axes[i, 1].set_ylabel(f"s_{a} [m]")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        _fault_lines(ax, runs[0])
    axes[0, 0].legend()
    axes[0, 0].set_title("position error e_p = P − P_r", y=1.0)
    axes[0, 1].set_title("sliding variable s_p (Eq. 3)", y=1.0)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    return _save(fig, path)


def _attitude(d: RunData, path: Path) -> Path:
    fig = _figure((8, 8))
    axes = fig.subplots(4, 1, sharex=True)
    names = ["φ [deg]", "θ [deg]", "ψ [deg]"]
    for i in range(3):
        axes[i].plot(d.t, np.degrees(d.euler[:, i]), lw=1, label="η")
        axes[i].plot(d.t, np.degrees(d.eta_r[:, i]), lw=1, ls="--", label="η_r (Eq. 34)")
        axes[i].set_ylabel(names[i])
    axes[3].plot(d.t, d.thrust_n / BEBOP2.mass_kg, lw=1, label="T/m")
    axes[3].plot(d.t, d.thrust_per_mass_r, lw=1, ls="--", label="T_r/m")
    axes[3].set_ylabel("T/m [m/s²]")
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        _fault_lines(ax, d)
    axes[0].set_title(f"attitude and thrust tracking, {_label(d)}", y=1.0)
    return _save(fig, path)


def _rotors(runs: list[RunData], path: Path) -> Path:
    fig = _figure((5.5 * len(runs), 3.8), wspace_in=0.3)
    axes = fig.subplots(1, len(runs), squeeze=False, sharey=True)
    for ax, d in zip(axes[0], runs):
        for i in range(4):
            ax.plot(d.t, d.rotor_speed[:, i], lw=0.8, label=f"ω{i + 1}")
        ax.axhline(ROTOR_SPEED_MAX_RAD_S, color="r", lw=0.6)
        ax.axhline(ROTOR_SPEED_MIN_RAD_S, color="r", lw=0.6)
        ax.set_title(f"rotor speeds, {_label(d)}", y=1.0)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        _fault_lines(ax, d)
    axes[0, 0].set_ylabel("ω [rad/s]")
    axes[0, 0].legend(fontsize=8)
    return _save(fig, path)


def _residuals(runs: list[RunData], path: Path) -> Path:
    fig = _figure((9, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for d in runs:
        axes[0].plot(d.t, np.linalg.norm(d.eps_outer, axis=1), lw=0.8, label=_label(d))
        axes[1].plot(d.t, np.linalg.norm(d.eps_inner[:, :3], axis=1), lw=0.8, label=_label(d))
    axes[0].set_ylabel("‖ε_V‖ [m/s²]")
    axes[1].set_ylabel("‖ε_pqr‖ [rad/s²]")
    axes[0].set_title("residual perturbations ε = ÿ − (v_eq + v_s) (Eq. 8/15)", y=1.0)
    for ax in axes:
        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(NullLocator())  # (major decades only: minor ticks were a third of the figure's cost)
        ax.grid(alpha=0.3)
        ax.legend()
        _fault_lines(ax, runs[0])
    axes[1].set_xlabel("t [s]")
    return _save(fig, path)


def _inner_sliding(runs: list[RunData], path: Path) -> Path:
    fig = _figure((9, 8))
    axes = fig.subplots(4, 1, sharex=True)
    names = ["s_p", "s_q", "s_r", "s_T/m"]
    for d in runs:
        for i in range(4):
            axes[i].plot(d.t, d.s_inner_fc[:, i], lw=0.8, label=_label(d))
    for i, ax in enumerate(axes):
        ax.set_ylabel(names[i])
        ax.grid(alpha=0.3)
        _fault_lines(ax, runs[0])
    axes[0].legend()
    axes[0].set_title("inner-loop sliding variables (as the FC computed them)", y=1.0)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def _gusts(d: RunData, path: Path) -> Path:
    fig = _figure((8, 3))
    ax = fig.subplots()
    for i, a in enumerate(("north", "east", "down")):
        ax.plot(d.t, d.wind[:, i], label=a)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V_w [m/s]")
    ax.set_title("gust velocities in the inertial frame", y=1.0)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


# ---------------------------------------------------------------------------- sweeps
def sweep_figures(out_dir: Path, metric: str = "max_ep_after_5p9_m") -> list[Path]:
    """The maps of a finished sweep (its results.csv), INTSMC and NTSMC side by side when the
    sweep has a `controller` axis: for one numeric axis, `metric` against it (log scale, lost
    points marked ×); for two, a heat map of `metric` per controller, lost points hatched; for a
    bisection, the boundary curve. Other axes are held at each of their values in turn (one
    figure per combination, at most eight); a bisection adds its boundary curve."""
    import csv
    import itertools

    with open(out_dir / "results.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["status"] == "ok"]
    if not rows:
        return []
    columns = list(rows[0])
    axes = columns[:columns.index("status")]  # (results.csv: the axes, then status and the results)

    def numeric(axis: str) -> bool:
        try:
            [float(r[axis]) for r in rows]
            return len({r[axis] for r in rows}) > 1
        except ValueError:
            return False

    varied = [a for a in axes if a != "controller" and numeric(a)]
    if len(varied) > 2:  # (the two with the most values make the map; the others are held in turn)
        keep = sorted(varied, key=lambda a: -len({r[a] for r in rows}))[:2]
        varied = [a for a in varied if a in keep]
    held = [a for a in axes if a not in varied and a != "controller"]
    controllers = sorted({r.get("controller", "") for r in rows})
    out = []
    combos = list(itertools.product(*(sorted({r[a] for r in rows}) for a in held)))[:8]
    for n, combo in enumerate(combos):
        subset = [r for r in rows if all(r[a] == v for a, v in zip(held, combo))]
        title = ", ".join(f"{a} = {v}" for a, v in zip(held, combo))
        suffix = f"_{n}" if len(combos) > 1 else ""
        if len(varied) == 1:
            out.append(_sweep_line(subset, varied[0], controllers, metric, title, out_dir / f"sweep_{metric}{suffix}.png"))
        elif len(varied) == 2:
            out.append(_sweep_map(subset, varied, controllers, metric, title, out_dir / f"sweep_map_{metric}{suffix}.png"))
    if (out_dir / "boundary.csv").exists():
        out += _boundary_figure(out_dir)
    return out


def boundary_panels(rows: list[dict[str, str]]) -> tuple[str, list[str], list[tuple[str, ...]]] | None:
    """How a boundary table (boundary.csv's rows) is drawn: the axis the boundary runs along
    (of the varied axes, the one with the most values), the other varied axes, and their value
    combinations, one panel each; None when no axis varies."""
    others = [a for a in (rows[0] if rows else {}) if a not in ("last_survived", "first_crashed", "note", "controller")]
    varied = [a for a in others if len({r[a] for r in rows}) > 1]
    if not varied:
        return None
    x_axis = max(varied, key=lambda a: len({r[a] for r in rows}))
    panel_axes = [a for a in varied if a != x_axis]
    return x_axis, panel_axes, sorted({tuple(r[a] for a in panel_axes) for r in rows})


def _boundary_figure(out_dir: Path) -> list[Path]:
    """The bisection's boundary (last survived … first crashed) against the axis it was searched
    over (the varied axis with the most values), per controller; lines lost at both ends of the
    search are marked × at its top. When other axes vary too (a fault pair, a condition), one
    panel per combination of their values."""
    import csv
    import json

    with open(out_dir / "boundary.csv") as f:
        rows = list(csv.DictReader(f))
    spec = json.loads((out_dir / "spec.json").read_text())
    layout = boundary_panels(rows)
    if layout is None:
        return []
    x_axis, panel_axes, panels = layout
    ncols = 1 if len(panels) == 1 else 3 if len(panels) % 3 == 0 else 2
    nrows = -(-len(panels) // ncols)
    title_in = 0.13 * len(panel_axes)  # (a panel's title: one line per axis that tells panels apart)
    height = (4 if nrows == 1 else 3.0 * nrows) + title_in * nrows
    fig = _figure((7 if ncols == 1 else 4.2 * ncols, height), wspace_in=0.6)
    fig.subplots_adjust(top=1.0 - (0.25 + title_in) / height,
                        hspace=(0.45 + title_in) / max(height / nrows - 0.9 - title_in, 1.0))
    grid = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    high = float(spec["bisect"]["high"])
    for k, panel in enumerate(panels):
        ax = grid[k // ncols][k % ncols]
        mine = [r for r in rows if tuple(r[a] for a in panel_axes) == panel]
        for n, c in enumerate(sorted({r.get("controller", "") for r in rows})):
            line = [r for r in mine if r.get("controller", "") == c]
            found = sorted((float(r[x_axis]), float(r["last_survived"]), float(r["first_crashed"]))
                           for r in line if r["last_survived"] and r["first_crashed"])
            colour = f"C{n}"
            if found:
                x = [p[0] for p in found]
                ax.fill_between(x, [p[1] for p in found], [p[2] for p in found], alpha=0.3, color=colour)
            ax.plot([p[0] for p in found], [(p[1] + p[2]) / 2 for p in found], marker="o", ms=3, color=colour,
                    label=c or "boundary")
            lost = [float(r[x_axis]) for r in line if r["note"] == "crashes at both ends"]
            if lost:
                ax.plot(lost, [high] * len(lost), "x", ms=7, color=colour, label=f"{c} lost for any" if c else "lost")
        ax.grid(alpha=0.3)
        if panel_axes:
            ax.set_title("\n".join(f"{a} = {v}" for a, v in zip(panel_axes, panel)), fontsize=7, y=1.0)
        if k // ncols == nrows - 1:
            ax.set_xlabel(x_axis)
        if k % ncols == 0:
            ax.set_ylabel(f"{spec['bisect']['axis']}\nat the survival boundary")
    for k in range(len(panels), nrows * ncols):
        grid[k // ncols][k % ncols].set_visible(False)
    grid[0][0].legend(fontsize=7)
    return [_save(fig, out_dir / "sweep_boundary.png")]


def _sweep_value(r: dict, metric: str) -> float:
    return float(r[metric]) if r[metric] not in ("", None) else math.nan


def _sweep_line(rows, axis, controllers, metric, title, path: Path) -> Path:
    fig = _figure((7, 4))
    ax = fig.subplots()
    for c in controllers:
        pts = sorted((float(r[axis]), _sweep_value(r, metric), r["crashed"] == "true")
                     for r in rows if r.get("controller", "") == c)
        x = [p[0] for p in pts]
        ax.plot(x, [p[1] for p in pts], marker="o", ms=3, lw=1, label=c or metric)
        lost = [p for p in pts if p[2]]
        if lost:
            ax.plot([p[0] for p in lost], [p[1] if math.isfinite(p[1]) else 1.0 for p in lost], "x", ms=8,
                    color="red", label=f"{c} lost" if c else "lost")
    ax.set_yscale("log")
    ax.set_xlabel(axis)
    ax.set_ylabel(metric)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or f"{metric} over {axis}", y=1.0)
    return _save(fig, path)


def _sweep_map(rows, axes, controllers, metric, title, path: Path) -> Path:
    """One panel per controller: each flown point a square coloured by `metric` (log scale),
    a lost point a red ×. Points, not cells: a bisection's points do not fill a grid."""
    from matplotlib.colors import LogNorm

    fig = _figure((4.2 * len(controllers) + 0.8, 4), wspace_in=0.9)
    panels = fig.subplots(1, len(controllers), squeeze=False)[0]
    finite = [v for v in (_sweep_value(r, metric) for r in rows) if math.isfinite(v) and v > 0]
    vmin, vmax = (min(finite), max(finite)) if finite else (1e-3, 1.0)
    norm = LogNorm(vmin, max(vmax, vmin * 1.01))
    image = None
    for ax, c in zip(panels, controllers):
        mine = [r for r in rows if r.get("controller", "") == c]
        flew = [r for r in mine if r["crashed"] != "true" and math.isfinite(_sweep_value(r, metric))]
        lost = [r for r in mine if r["crashed"] == "true"]
        if flew:
            image = ax.scatter([float(r[axes[0]]) for r in flew], [float(r[axes[1]]) for r in flew],
                               c=[_sweep_value(r, metric) for r in flew], norm=norm, marker="s", s=60)
        ax.plot([float(r[axes[0]]) for r in lost], [float(r[axes[1]]) for r in lost], "x", color="red", ms=7)
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1])
        ax.grid(alpha=0.3)
        ax.set_title(f"{c} ({metric}; × lost)" if c else metric, y=1.0, fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=list(panels))
    if title:
        fig.suptitle(title, fontsize=9)
    return _save(fig, path)
