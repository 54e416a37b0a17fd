"""Start and stop the plant and FC processes for a scenario run (lockstep, loopback, free ports)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sitl_common.lifeline import parent_env

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class StackOptions:
    """How the plant and FC of a run are started (none of this changes the results).

    log_profile: what the logs hold ("default" or "full", docs/logs.md).
    spin_s: both processes busy-poll this long [s] for each other's datagram before sleeping:
        faster while a core is free for each, slower when more busy processes than cores share
        the machine (docs/benchmarks.md has the numbers).
    fast_steps: the compiled steady steps of both (plant_sitl/bridge/fast_step.py,
        fc/fast_step.py); False runs every step through the library paths.
    ready_timeout_s: how long to wait for both to listen [s] (`Stack.wait_ready`).
    live_url: both (and the ground's log) stream their channels to the live view served at
        this ws:// URL (sitl_common.live); None: no live view.
    warm_start: both are forked from a starter that has imported them and loaded their kernels
        once (ground/warm_start.py; what a batch of flights does), instead of started as fresh
        interpreters; the same processes, results and logs, ~1.5 s of a core less each.
    """

    log_profile: str = "default"
    spin_s: float = 0.0
    fast_steps: bool = True
    ready_timeout_s: float = 300.0
    live_url: str | None = None
    warm_start: bool = False


def wait_for_file(path: Path, proc, timeout_s: float) -> str:
    """The text a starting process writes to `path` (its port, its ports), once it is there;
    RuntimeError if the process exits first, TimeoutError after timeout_s. (A process binds
    port 0 and reports the port it got: no port is ever probed for another process to bind.)"""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and (text := path.read_text().strip()):
            return text
        if proc.poll() is not None:
            raise RuntimeError(f"{' '.join(map(str, proc.args[1:3]))} exited with {proc.returncode} before it was "
                               f"ready; see {path.parent}/*.stderr")
        time.sleep(0.02)
    raise TimeoutError(f"{path.name} not written within {timeout_s:g} s")


def child_env() -> dict[str, str]:
    """The environment of a child process: this checkout first on the import path, then the
    directory the ground was started from (where a user's `--controller mymodule:MyController`
    lives, as `python -m fc` run there would find it; docs/controllers.md), and the launcher
    named so that the child ends with it (sitl_common/lifeline.py)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), os.getcwd(), env.get("PYTHONPATH", "")) if p)
    env.update(parent_env())
    return env


class Managed:
    """A child process (`python -m <args>`, or its fork from the warm starter: `warm_start`)
    whose stderr goes to `<dir>/<name>.stderr`."""

    def __init__(self, name: str, args: list[str], run_dir: Path, warm_start: bool = False,
                 start_timeout_s: float = 600.0) -> None:
        self.name = name
        self.stderr_path = run_dir / f"{name}.stderr"
        self._stderr = open(self.stderr_path, "wb")  # noqa: SIM115 - closed in terminate()
        try:
            if warm_start:
                from ground.warm_start import WarmProcess

                self.proc: subprocess.Popen | WarmProcess = WarmProcess(args, self.stderr_path, REPO, child_env(),
                                                                            start_timeout_s)
            else:
                self.proc = subprocess.Popen([sys.executable, "-m", *args], cwd=REPO, stdout=subprocess.DEVNULL,
                                             stderr=self._stderr, env=child_env())
        except BaseException:
            self._stderr.close()
            raise

    def wait(self, timeout_s: float) -> int | None:
        """The exit code once the process has ended by itself, or None after timeout_s."""
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def terminate(self, sig: int = signal.SIGTERM, timeout_s: float = 15.0) -> int:
        """Send `sig` (SIGTERM: the process closes its log and exits), SIGKILL after timeout_s;
        the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        self._stderr.close()
        return self.proc.returncode

    def stop(self, timeout_s: float = 15.0) -> int:
        return self.terminate(signal.SIGTERM, timeout_s)

    def ready(self, path: Path, timeout_s: float) -> str:
        """`wait_for_file(path)` for this process; if it never gets ready it is stopped, not
        left running behind the caller's exception."""
        try:
            return wait_for_file(path, self.proc, timeout_s)
        except BaseException:
            self.stop()
            raise

    def stderr(self) -> str:
        if not self._stderr.closed:
            self._stderr.flush()
        return self.stderr_path.read_text(errors="replace")


def start_plant(run_dir: Path, config_path: Path, wait: bool = True, timeout_s: float = 120.0,
                options: StackOptions = StackOptions(), duration_s: float | None = None) -> tuple[Managed, int | None]:
    """The plant on a free port (it writes the port to run_dir/plant.port); with wait=False the
    port is not waited for (start the FC with `plant_port_file` meanwhile). With `duration_s`
    the plant stops by itself (its log closed) once it has simulated that long."""
    port_file = run_dir / "plant.port"
    port_file.unlink(missing_ok=True)
    plant = Managed("plant", ["plant_sitl", "run", "--port", "0", "--port-file", str(port_file), "--config",
                              str(config_path), "--log-dir", str(run_dir), "--quiet",
                              "--set", f'log.profile="{options.log_profile}"', "--set", f"clock.spin_s={options.spin_s!r}",
                              "--set", f"clock.fast_step={'true' if options.fast_steps else 'false'}",
                              *(["--duration", repr(duration_s)] if duration_s is not None else []),
                              *(["--live", options.live_url] if options.live_url else [])], run_dir,
                    options.warm_start, options.ready_timeout_s)
    if not wait:
        return plant, None
    return plant, int(plant.ready(port_file, timeout_s))


def start_fc(run_dir: Path, plant_port: int | None, gcs_port: int, controller: str, params: dict[str, float],
             timeout_s: float = 60.0, script_hold: bool = True,
             options: StackOptions = StackOptions(), wait: bool = True,
             control_period_us: int = 2000) -> tuple[Managed, dict | None]:
    """The FC, talking to the plant at `plant_port` (None: the port run_dir/plant.port will
    hold), sending to the ground's `gcs_port`, its API link silent until someone speaks. Returns
    its ports (run_dir/fc.ports) once it listens; with wait=False, None at once."""
    ports_file = run_dir / "fc.ports"
    ports_file.unlink(missing_ok=True)
    plant = (["--plant-port-file", str(run_dir / "plant.port")] if plant_port is None
             else ["--plant", f"127.0.0.1:{plant_port}"])
    args = ["fc", *plant, "--gcs-port", str(gcs_port), "--gcs-local-port", "0",
            "--api-local-port", "0", "--api-port", "0", "--controller", controller,
            "--ports-file", str(ports_file), "--log-dir", str(run_dir), "--quiet", "--log-profile", options.log_profile,
            "--spin", repr(options.spin_s), "--control-period-us", str(control_period_us),
            *([] if options.fast_steps else ["--no-fast-step"]),
            *(["--live", options.live_url] if options.live_url else [])]
    if script_hold:
        args.append("--script-hold")
    for name, value in params.items():
        args += ["--param", f"{name}={value!r}"]
    fc = Managed("fc", args, run_dir, options.warm_start, options.ready_timeout_s)
    if not wait:
        return fc, None
    return fc, json.loads(fc.ready(ports_file, timeout_s))


@dataclass
class Stack:
    """A run's plant and FC processes, launched together."""

    run_dir: Path
    plant: Managed
    fc: Managed

    def wait_ready(self, timeout_s: float = 300.0) -> None:
        """Returns once both listen (their port files are written); stops both if either fails.
        A child that exits is reported at once; the timeout only catches a hang, and is long
        because the first start after a source change compiles every kernel (minutes on a busy
        2-core machine, two stacks compiling at once: `ground warm-up` does it beforehand)."""
        try:
            wait_for_file(self.run_dir / "fc.ports", self.fc.proc, timeout_s)
            wait_for_file(self.run_dir / "plant.port", self.plant.proc, timeout_s)
        except BaseException:
            self.stop()
            raise

    def stop(self) -> dict[str, int]:
        """Both stopped (SIGTERM, then SIGKILL after a grace period); their exit codes."""
        return {"plant": self.plant.stop(), "fc": self.fc.stop()}


def launch_stack(run_dir: Path, config_path: Path, gcs_port: int, controller: str, params: dict[str, float],
                 options: StackOptions = StackOptions(), plant_duration_s: float | None = None,
                 control_period_us: int = 2000) -> Stack:
    """Plant and FC launched at the same time, without waiting for them: their imports and
    kernel loading overlap each other and whatever the caller does meanwhile (`Stack.wait_ready`
    before talking to them). `control_period_us` is the FC's; the plant's step is its config's
    `clock.control_period_s` (the caller writes both from one value)."""
    plant, _ = start_plant(run_dir, config_path, wait=False, options=options, duration_s=plant_duration_s)
    try:
        fc, _ = start_fc(run_dir, None, gcs_port, controller, params, options=options, wait=False,
                         control_period_us=control_period_us)
    except BaseException:
        plant.stop()
        raise
    return Stack(run_dir, plant, fc)
