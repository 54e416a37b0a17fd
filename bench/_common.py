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
