"""Start the real processes for tests: free ports, port files, bounded waits, clean shutdown."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def wait_for_file(path: Path, timeout_s: float, proc: subprocess.Popen | None = None) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            text = path.read_text().strip()
            if text:
                return text
        if proc is not None and proc.poll() is not None:
            out = proc.stderr.read().decode() if proc.stderr else ""
            raise RuntimeError(f"process exited with {proc.returncode} before writing {path}: {out}")
        time.sleep(0.02)
    raise TimeoutError(f"{path} not written within {timeout_s} s")


class PlantProcess:
    """`python -m plant_sitl run` on a free loopback port."""

    def __init__(self, tmp: Path, *args: str, log: bool = True) -> None:
        self.tmp = tmp
        self.port_file = tmp / f"plant-port-{time.monotonic_ns()}"
        self.log_dir = tmp / "run"
        cmd = [sys.executable, "-m", "plant_sitl", "run", "--port", "0", "--port-file", str(self.port_file), "--quiet"]
        cmd += ["--log-dir", str(self.log_dir)] if log else ["--no-log"]
        cmd += list(args)
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env())
        # First start compiles the physics with numba (cached afterwards): allow for it.
        self.port = int(wait_for_file(self.port_file, 120.0, self.proc))
        self.address = ("127.0.0.1", self.port)

    @property
    def log_path(self) -> Path:
        return self.log_dir / "plant.mcap"

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout=timeout_s)

    def terminate(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(timeout=timeout_s)

    def stderr(self) -> str:
        return self.proc.stderr.read().decode() if self.proc.stderr else ""

    def __enter__(self) -> "PlantProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.terminate()


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env
