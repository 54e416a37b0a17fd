"""Shared helpers of the benchmarks: machine description, statistics, repository path."""

from __future__ import annotations

import os
import platform
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

PAPER_CONFIG = REPO / "plant_sitl" / "configs" / "paper.toml"


def machine() -> dict[str, object]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu_model": cpu,
        "nproc": os.cpu_count(),
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "load_average": os.getloadavg(),
    }


def summary(values_us: list[float]) -> dict[str, float]:
    """min / median / max of per-repeat means (µs)."""
    return {
        "min": min(values_us),
        "median": statistics.median(values_us),
        "max": max(values_us),
    }


def hover_excursion_m(plant_log, start_ms: float, end_ms: float) -> float:
    """The largest distance [m] of the plant's position over [start_ms, end_ms] of simulated
    time from where it hovered in the half second before (`plant_log`: a LogFile of plant.mcap)."""
    import numpy as np

    state = plant_log.table("/plant/state")
    t_ms = state.t_ns / 1e6
    position = state["position_ned_m"]
    before = position[(t_ms >= start_ms - 500) & (t_ms < start_ms)].mean(axis=0)
    window = (t_ms >= start_ms) & (t_ms <= end_ms)
    return float(np.linalg.norm(position[window] - before, axis=1).max())
