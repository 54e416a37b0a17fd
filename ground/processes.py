"""Start and stop the plant and FC processes for a scenario run (lockstep, loopback, free ports)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_file(path: Path, proc: subprocess.Popen, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and (text := path.read_text().strip()):
            return text
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args[2]} exited with {proc.returncode} before it was ready; see {path.parent}/*.stderr")
        time.sleep(0.02)
    raise TimeoutError(f"{path.name} not written within {timeout_s:g} s")


class Managed:
    """A child process whose stderr goes to a file in the run directory."""

    def __init__(self, name: str, args: list[str], run_dir: Path) -> None:
        self.name = name
        self.stderr_path = run_dir / f"{name}.stderr"
        self._stderr = open(self.stderr_path, "wb")
        env = dict(os.environ)
        env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen([sys.executable, "-m", *args], cwd=REPO, stdout=subprocess.DEVNULL,
                                     stderr=self._stderr, env=env)

    def stop(self, timeout_s: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        self._stderr.close()
        return self.proc.returncode


def start_plant(run_dir: Path, config_path: Path, timeout_s: float = 120.0) -> tuple[Managed, int]:
    port_file = run_dir / "plant.port"
    plant = Managed("plant", ["plant_sitl", "run", "--port", "0", "--port-file", str(port_file), "--config",
                              str(config_path), "--log-dir", str(run_dir), "--quiet"], run_dir)
    return plant, int(_wait_for_file(port_file, plant.proc, timeout_s))


def start_fc(run_dir: Path, plant_port: int, gcs_port: int, controller: str, params: dict[str, float],
             timeout_s: float = 60.0, script_hold: bool = True) -> tuple[Managed, dict]:
    ports_file = run_dir / "fc.ports"
    args = ["fc", "--plant", f"127.0.0.1:{plant_port}", "--gcs-port", str(gcs_port), "--gcs-local-port", "0",
            "--api-local-port", "0", "--api-port", str(free_udp_port()), "--controller", controller,
            "--ports-file", str(ports_file), "--log-dir", str(run_dir), "--quiet"]
    if script_hold:
        args.append("--script-hold")
    for name, value in params.items():
        args += ["--param", f"{name}={value!r}"]
    fc = Managed("fc", args, run_dir)
    return fc, json.loads(_wait_for_file(ports_file, fc.proc, timeout_s))
