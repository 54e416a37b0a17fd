"""Results tables: our metrics next to the paper's, as text (terminal) and Markdown (docs)."""

from __future__ import annotations

import json
import math
from pathlib import Path

# (label, path in results.json, key in the scenario's [paper] table, unit)
ROWS = (
    ("max ‖e_p‖, t ≥ 5.9 s", ("outer", "max_ep_after_5p9_m"), "max_ep_after_5p9_m", "m"),
    ("max ‖s_p‖, t ≥ 2.2 s", ("outer", "max_sp_after_2p2_m"), "max_sp_after_2p2_m", "m"),
    ("max ‖s_p‖, all t", ("outer", "max_sp_m"), "max_sp_m", "m"),
    ("max |e_x|", ("outer", "max_abs_ex_m"), "max_abs_ex_m", "m"),
    ("max |e_y|", ("outer", "max_abs_ey_m"), "max_abs_ey_m", "m"),
    ("max |e_z|", ("outer", "max_abs_ez_m"), "max_abs_ez_m", "m"),
    ("max |s_x|", ("outer", "max_abs_sx_m"), "max_abs_sx_m", "m"),
    ("max |s_y|", ("outer", "max_abs_sy_m"), "max_abs_sy_m", "m"),
    ("max |s_z|", ("outer", "max_abs_sz_m"), "max_abs_sz_m", "m"),
    ("crashed", ("crashed",), "crashed", ""),
    ("crash time", ("crash_time_s",), "crash_after_s", "s"),
    ("max ‖e_η‖ after recovery", ("inner", "max_eeta_after_recovery_deg"), "max_eeta_after_recovery_deg", "deg"),
    ("max |e_T/m| after recovery", ("inner", "max_et_after_recovery_m_s2"), "max_et_after_recovery_m_s2", "m/s²"),
    ("‖s_ro‖ ≤ 0.03 recovery", ("inner", "sro_recovery_s"), "sro_recovery_s", "s"),
    ("rotor cmd total variation", ("chattering", "rotor_cmd_total_variation_rad_s_per_s"), None, "rad/s²"),
    ("max ‖ε_V‖ (outer), t ≥ 2.2 s", ("residual_perturbation", "max_eps_outer_m_s2"), None, "m/s²"),
    ("rms ‖ε_pqr‖ (inner), t ≥ 2.2 s", ("residual_perturbation", "rms_eps_inner_pqr"), None, "rad/s²"),
)


def _get(results: dict, path: tuple[str, ...]):
    value = results
    for key in path:
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return value


def _fmt(value, unit: str) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            return "—"
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


def load_results(run_dirs: list[Path]) -> list[dict]:
    return [json.loads((r / "results.json").read_text()) for r in run_dirs if (r / "results.json").exists()]


def table(results: list[dict], markdown: bool = True) -> str:
    """One table per scenario: a row per metric, columns (ours, paper) per controller."""
    by_scenario: dict[str, list[dict]] = {}
    for r in results:
        by_scenario.setdefault(r["scenario"], []).append(r)
    chunks = []
    for scenario, runs in by_scenario.items():
        header = ["metric", "unit"]
        for r in runs:
            header += [f"{r['controller']} (ours)", f"{r['controller']} (paper)"]
        rows = []
        for label, path, paper_key, unit in ROWS:
            cells = [label, unit]
            interesting = False
            for r in runs:
                ours = _get(r, path)
                paper = (r.get("paper") or {}).get(r["controller"], {}).get(paper_key) if paper_key else None
                interesting |= ours is not None or paper is not None
                cells += [_fmt(ours, unit), _fmt(paper, unit)]
            if interesting:
                rows.append(cells)
        if markdown:
            lines = [f"**{scenario}**", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(c) + " |" for c in rows]
        else:
            widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
            fmt = "  ".join(f"{{:<{w}}}" for w in widths)
            lines = [f"== {scenario} ==", fmt.format(*header)] + [fmt.format(*c) for c in rows]
        chunks.append("\n".join(lines))
    return "\n\n".join(chunks)


# ---------------------------------------------------------------------------- a sweep's table in a page
def _csv_cell(text: str) -> str:
    """A results.csv cell as the docs show it: yes/no, — for empty; numbers to three significant
    digits below 10 (1.00, 0.0009), two decimals below 100 (a crash time to 10 ms), whole up to
    10⁵, then as 1.62e8."""
    if text in ("true", "false"):
        return _fmt(text == "true", "")
    try:
        value = float(text) if text.strip() else math.nan
    except ValueError:
        return text.replace("|", "\\|")
    size = abs(value)
    if not math.isfinite(value):
        return "—"
    if size < 10:
        return f"{value:#.3g}" if size >= 0.1 else f"{value:.3g}"
    if size < 100:
        return f"{value:.2f}"
    if size < 1e5:
        return f"{value:.0f}"
    mantissa, exponent = f"{value:.2e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def csv_markdown(csv_path: Path, columns: tuple[str, ...] | list[str], labels: dict[str, str] | None = None) -> str:
    """The Markdown table of `columns` of a results.csv: a row per row of the file, in its order."""
    import csv

    labels = labels or {}
    with open(csv_path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in columns if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{csv_path}: no column {', '.join(missing)}")
        rows = [[_csv_cell(row[c]) for c in columns] for row in reader]
    lines = ["| " + " | ".join(labels.get(c, c) for c in columns) + " |", "|" + "---|" * len(columns)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def block_markers(block: str) -> tuple[str, str]:
    return f"<!-- {block}: begin -->", f"<!-- {block}: end -->"


def write_block(page_path: Path, block: str, text: str) -> None:
    """Replace what stands between the page's `<!-- BLOCK: begin -->` and `<!-- BLOCK: end -->`
    lines with `text`; the rest of the page is kept byte for byte."""
    begin, end = block_markers(block)
    page = page_path.read_text()
    head, found, rest = page.partition(begin)
    if not found or end not in rest or begin in rest:
        raise ValueError(f"{page_path}: needs one {begin!r} line followed by {end!r}")
    page_path.write_text(f"{head}{begin}\n{text}\n{end}{rest.partition(end)[2]}")


def sweep_table(spec_path: Path, csv_path: Path) -> Path:
    """`ground sweep-table`: the sweep file's [table] columns of `csv_path` (its results.csv, or
    the copy a study keeps in docs/) written into the [table] page's block; returns the page."""
    from ground.sweep import load_spec

    spec = load_spec(spec_path)
    if spec.table is None:
        raise ValueError(f"{spec_path}: no [table] (page, block, columns) to write")
    write_block(spec.table.page, spec.table.block, csv_markdown(csv_path, spec.table.columns, spec.table.labels))
    return spec.table.page
