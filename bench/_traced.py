"""Run a module with tracemalloc on demand, for bench/long_flight.py --tracemalloc: `python -m
bench._traced OUT_PREFIX MODULE ARGS...` runs MODULE as `python -m MODULE ARGS...` would; the
first SIGUSR1 starts tracemalloc (25 frames; not from the start: tracing the start-up, numba's
cache loads included, makes it minutes long), each later one dumps a snapshot to
OUT_PREFIX-N.snap (compare two with `tracemalloc.Snapshot.load(...).compare_to(...)`)."""

from __future__ import annotations

import runpy
import signal
import sys
import tracemalloc


def main() -> None:
    prefix, module, *args = sys.argv[1:]
    count = [0]

    def dump(signum, frame) -> None:
        if not tracemalloc.is_tracing():
            tracemalloc.start(25)
            return
        count[0] += 1
        tracemalloc.take_snapshot().dump(f"{prefix}-{count[0]}.snap")

    signal.signal(signal.SIGUSR1, dump)
    sys.argv = [module, *args]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
