"""The real clients the tests drive, started one way everywhere: MAVSDK 4.x (its C++ core in the
process) and MAVProxy (headless, as a second ground station)."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Coroutine
from pathlib import Path


@contextlib.asynccontextmanager
async def mavsdk_autopilot(fc_port: int, timeout_s: float = 20.0) -> AsyncIterator[object]:
    """MAVSDK as a ground station speaking first to the FC's `fc_port` (its API or GCS port, as to
    a remote PX4), yielding the autopilot it found (mavsdk.System)."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{fc_port}")
        system = await sdk.first_autopilot(timeout_s=timeout_s)
        assert system is not None, "MAVSDK found no autopilot"
        yield system


async def until(stream, predicate, timeout_s: float, what: str):
    """The first item of a client's async stream that satisfies `predicate`, within a wall
    timeout (AssertionError naming `what` otherwise); the stream is closed either way."""
    async def scan():
        async for item in stream:
            if predicate(item):
                return item
        raise AssertionError(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        raise AssertionError(f"{what}: not within {timeout_s} s") from None
    finally:
        await stream.aclose()


def run_client_script(script: Coroutine, timeout_s: float, steps: list[str], stack) -> object:
    """Run an async client script within `timeout_s` of wall time; if it fails, say which of its
    `steps` it got through and what the FC said on `stack`'s GCS link, then re-raise."""
    try:
        return asyncio.run(asyncio.wait_for(script, timeout_s))
    except BaseException:
        print("client steps done:", steps, "\nFC said:", stack.gcs.texts(), file=sys.stderr)
        raise


def mavproxy_exe() -> str:
    exe = Path(sys.executable).with_name("mavproxy.py")
    assert exe.exists(), f"MAVProxy is not installed in {exe.parent} (make setup installs it)"
    return str(exe)


def run_mavproxy_until(workdir: Path, fc_port: int, text: str, *args: str, timeout_s: float = 60.0) -> str:
    """MAVProxy headless (`--daemon`) against the FC's `fc_port` as system 255, with `args`, until
    its output holds `text` (AssertionError with its output if it exits or `timeout_s` passes
    first); then stopped by SIGTERM. Returns its output."""
    out_path = workdir / "mavproxy.out"
    with open(out_path, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, mavproxy_exe(), f"--master=udpout:127.0.0.1:{fc_port}", "--daemon",
             f"--state-basedir={workdir}", "--source-system=255", *args],
            cwd=workdir, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
            env={**os.environ, "MAVLINK20": "1"})
        try:
            deadline = time.monotonic() + timeout_s
            while text not in out_path.read_text(errors="replace"):
                assert proc.poll() is None, out_path.read_text(errors="replace")
                assert time.monotonic() < deadline, out_path.read_text(errors="replace")
                time.sleep(0.1)
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)
                raise AssertionError("MAVProxy did not stop within 15 s of SIGTERM") from None
    return out_path.read_text(errors="replace")
