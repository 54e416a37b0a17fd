"""One flight per test run, shared by every test that examines it, even under pytest-xdist."""

from __future__ import annotations

import fcntl
import os
import pickle
import traceback
from typing import Callable, TypeVar

T = TypeVar("T")


class FlightFailed(Exception):
    pass


def once_per_run(name: str, tmp_path_factory, fly: Callable[..., T]) -> T:
    """Run `fly(tmp)` once per test run, even with pytest-xdist: the first worker to get here
    flies, the other waits on a lock and reads the pickled result (a flight costs a core for
    several seconds; two at once would also slow each other down, and a realtime one would be
    measured on a busier machine). A failed flight is recorded as such and fails the tests of
    both workers."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # shared by the workers of this run
    result = root / f"{name}.flight.pickle"
    with open(root / f"{name}.flight.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not result.exists():
            try:
                outcome = fly(root / f"{name}-flight")
            except Exception:  # noqa: BLE001 - reported to every test that needs the flight
                outcome = FlightFailed(traceback.format_exc())
            result.write_bytes(pickle.dumps(outcome))
        outcome = pickle.loads(result.read_bytes())
    if isinstance(outcome, FlightFailed):
        raise outcome
    return outcome
