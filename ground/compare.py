"""`ground compare BEFORE AFTER`: do two sets of runs give the same results? For a change of code,
machine or version: two demos, a demo against its `ground report` replay, two sweeps.

Runs are paired by their path below each directory (scenario/controller/results.json). A pair
agrees when both crashed or neither did, the crash times are within one control step, every other
discrete value is equal and every continuous metric is within a relative tolerance (default 1 %).
Prints one line per run, and every violation with its relative difference; `ground compare`
exits 1 when any pair disagrees.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Iterator, TextIO

# Not metrics: the paper's reference numbers and the run's description.
_SKIP = {"paper", "scenario", "controller", "duration_s"}


def leaves(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted path, value) of every scalar in a results.json tree."""
    if isinstance(value, dict):
        for key, item in value.items():
            if not prefix and key in _SKIP:
                continue
            yield from leaves(item, f"{prefix}{key}.")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from leaves(item, f"{prefix}{i}.")
    else:
        yield prefix.rstrip("."), value


def relative_difference(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b))


def compare(before: dict, after: dict, step_s: float, rel: float) -> tuple[list[str], list[tuple[str, float]]]:
    """(violations, differences within tolerance as (path, relative difference)) for one pair."""
    problems, notes = [], []
    if before.get("crashed") != after.get("crashed"):
        problems.append(f"crashed {before.get('crashed')} → {after.get('crashed')}")
    tb, ta = before.get("crash_time_s"), after.get("crash_time_s")
    if tb is not None and ta is not None and abs(tb - ta) > step_s + 1e-9:
        problems.append(f"crash time {tb} → {ta} s")
    a_leaves = dict(leaves(after))
    for path, vb in leaves(before):
        va = a_leaves.pop(path, "missing")
        if isinstance(vb, bool) or isinstance(va, bool) or not isinstance(vb, (int, float)) \
                or not isinstance(va, (int, float)):
            if vb != va:
                problems.append(f"{path}: {vb!r} → {va!r}")
            continue
        if math.isnan(vb) and math.isnan(va):
            continue
        d = relative_difference(float(vb), float(va))
        if d > rel:
            problems.append(f"{path}: {vb} → {va} ({d:.2%})")
        elif d > 0:
            notes.append((path, d))
    problems += [f"{path}: new in the second set ({v!r})" for path, v in a_leaves.items()]
    return problems, notes


def compare_dirs(before_dir: Path, after_dir: Path, step_s: float = 0.002, rel: float = 0.01,
                 verbose: bool = False, out: TextIO = sys.stdout) -> int:
    """Compare every run below `before_dir` with the run at the same path below `after_dir`;
    print the verdicts to `out` and return the number of runs that disagree (or are missing)."""
    runs = sorted(p.relative_to(before_dir) for p in before_dir.rglob("results.json"))
    if not runs:
        raise ValueError(f"no results.json below {before_dir}")
    failed = 0
    for run in runs:
        other = after_dir / run
        if not other.exists():
            print(f"{run.parent}: missing in {after_dir}", file=out)
            failed += 1
            continue
        before, after = (json.loads(p.read_text()) for p in (before_dir / run, other))
        problems, notes = compare(before, after, step_s, rel)
        worst = max((d for _, d in notes), default=0.0)
        state = "CRASHED" if after.get("crashed") else "flew"
        verdict = "DIFFERS" if problems else ("identical" if not notes else f"within {rel:.0%} (largest {worst:.1e})")
        print(f"{run.parent}: {state}; {verdict}", file=out)
        for line in problems + ([f"{path}: {d:.1e}" for path, d in notes] if verbose else []):
            print(f"    {line}", file=out)
        failed += bool(problems)
    print(f"{len(runs) - failed} of {len(runs)} runs agree", file=out)
    return failed
