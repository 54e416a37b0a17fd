"""Start the real processes for tests: free ports, port files, bounded waits, clean shutdown.

No port is ever chosen here for another process to bind: the plant and the FC bind port 0 and
write the ports they got to a file, and a socket of ours that the FC sends to (the GCS peer's)
is bound to port 0 before the FC starts and its port passed on. (Probing for a free port and
closing it before someone else binds it is a race with every other test on the machine.)"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

from ground.processes import Managed
from ground.warm_start import process_alive

REPO = Path(__file__).resolve().parents[2]


def command_line(pid: int | None) -> str:
    """A process's command line, its arguments joined by spaces ("" once it has gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def parent_pid(pid: int | None) -> int | None:
    """A process's parent (None once it has gone)."""
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError):
        return None


def processes_naming(text: str | Path) -> dict[int, str]:
    """pid → command line of every live (not zombie) process whose command line contains
    `text` (a run directory: its plant and FC; Linux /proc)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and str(text) in (cmdline := command_line(entry.name)) \
                and process_alive(int(entry.name)):
            found[int(entry.name)] = cmdline
    return found


class PlantProcess:
    """`python -m plant_sitl run` on a free loopback port (ground.processes.Managed: stderr to a
    file, SIGTERM then SIGKILL)."""

    def __init__(self, tmp: Path, *args: str, log: bool = True, port_file: Path | None = None,
                 log_dir: Path | None = None) -> None:
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        self.port_file = port_file if port_file is not None else tmp / f"plant-port-{time.monotonic_ns()}"
        self.port_file.unlink(missing_ok=True)
        self.log_dir = log_dir if log_dir is not None else tmp / "run"
        cmd = ["plant_sitl", "run", "--port", "0", "--port-file", str(self.port_file), "--quiet"]
        cmd += ["--log-dir", str(self.log_dir)] if log else ["--no-log"]
        cmd += list(args)
        self._managed = Managed(f"plant-{time.monotonic_ns()}", cmd, tmp)
        self.proc = self._managed.proc
        # First start compiles the physics with numba (cached afterwards): allow for it.
        self.port = int(self._managed.ready(self.port_file, 120.0))
        self.address = ("127.0.0.1", self.port)

    @property
    def log_path(self) -> Path:
        return self.log_dir / "plant.mcap"

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout=timeout_s)

    def terminate(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        return self._managed.terminate(sig, timeout_s)

    def stderr(self) -> str:
        return self._managed.stderr()

    def __enter__(self) -> "PlantProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.terminate()


class ImpairProcess:
    """`python -m sitl_common.impair` (the seeded impairment proxy) on free loopback ports:
    `ports["listen"]` is where the client sends, `ports["upstream"]` where the server hears it
    from. `stats()` stops it and returns its JSON summary."""

    def __init__(self, tmp: Path, *args: str) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        stamp = time.monotonic_ns()
        self.port_file = tmp / f"impair-ports-{stamp}.json"
        self.stats_file = tmp / f"impair-stats-{stamp}.json"
        cmd = ["sitl_common.impair", "--port-file", str(self.port_file), "--stats-file", str(self.stats_file), *args]
        self._managed = Managed(f"impair-{stamp}", cmd, tmp)
        self.proc = self._managed.proc
        self.ports = json.loads(self._managed.ready(self.port_file, 60.0))

    def stats(self) -> dict:
        self._managed.terminate(signal.SIGTERM)
        return json.loads(self.stats_file.read_text())

    def terminate(self) -> None:
        self._managed.terminate(signal.SIGTERM)


class FcProcess:
    """`python -m fc` on free loopback ports (in `ports`: "gcs", "api", "plant_local"), talking
    to `plant_port`; its GCS link sends to `gcs_port` (a GcsPeer's port), its API link to
    `api_port` (0: to no one until a client speaks to it, as MAVSDK's udpout:// does)."""

    def __init__(self, tmp: Path, plant_port: int | Path, gcs_port: int, api_port: int, *args: str,
                 log: bool = True, quiet: bool = True, log_dir: Path | None = None) -> None:
        """plant_port: the plant's port, or the path of the file the plant writes its port to
        (the FC re-reads it when the plant is lost: a restarted plant may be elsewhere)."""
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        self.ports_file = tmp / f"fc-ports-{time.monotonic_ns()}.json"
        self.log_dir = log_dir if log_dir is not None else tmp / "run"
        plant = (["--plant-port-file", str(plant_port)] if isinstance(plant_port, Path)
                 else ["--plant", f"127.0.0.1:{plant_port}"])
        cmd = ["fc", *plant,
               "--gcs-port", str(gcs_port), "--gcs-local-port", "0",
               "--api-port", str(api_port), "--api-local-port", "0",
               "--ports-file", str(self.ports_file)]
        cmd += ["--log-dir", str(self.log_dir)] if log else ["--no-log"]
        cmd += ["--quiet"] if quiet else []
        cmd += list(args)
        self._managed = Managed(f"fc-{time.monotonic_ns()}", cmd, tmp)
        self.proc = self._managed.proc
        # (A hang detector, as the plant's: a loaded 2-core machine starts the FC in 10–60 s.)
        self.ports = json.loads(self._managed.ready(self.ports_file, 120.0))

    @property
    def log_path(self) -> Path:
        return self.log_dir / "fc.mcap"

    def alive(self) -> bool:
        return self.proc.poll() is None

    def terminate(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        return self._managed.terminate(sig, timeout_s)

    def stderr(self) -> str:
        return self._managed.stderr()


class Stack:
    """Plant (lockstep) + FC + a GCS peer (tests/support/fc_peer.py) on the FC's GCS link, all
    on free loopback ports, logs under `tmp`. `plant_args` go to the plant (e.g. IN_AIR_2M),
    `fc_args` to the FC (with "--script-hold" the clock stands still, costing no CPU, until
    `gcs.advance(s)`), `gcs_signing_key` to the peer (it signs with it). The FC's API link
    sends to no one until a client speaks to it, so no other test's client can be reached by
    accident; a real client connects to the FC's ports
    (`fc.ports["api"]`, `fc.ports["gcs"]`) as to a remote PX4, from a port its own OS picks."""

    def __init__(self, tmp: Path, plant_args: tuple[str, ...] = (), fc_args: tuple[str, ...] = (),
                 gcs_signing_key: bytes | None = None) -> None:
        from tests.support.fc_peer import GcsPeer

        tmp.mkdir(parents=True, exist_ok=True)
        (tmp / "plant").mkdir(exist_ok=True)
        (tmp / "fc").mkdir(exist_ok=True)
        self.plant = PlantProcess(tmp / "plant", *plant_args)
        self.gcs = GcsPeer(gcs_signing_key)  # (a key: the peer signs, docs/security.md)
        try:
            self.fc = FcProcess(tmp / "fc", self.plant.port, self.gcs.port, 0, *fc_args)
            self.gcs.connect(30.0)
            if "--script-hold" in fc_args:
                self.gcs.horizon_ms = -1  # held before step 0: nothing runs until gcs.advance()
            else:
                # Telemetry comes from control steps: the FC has sensor data (what a ground
                # station waits for before it offers to arm; the first heartbeat may precede it).
                self.gcs.wait_for("ATTITUDE", timeout_s=30.0, since=0)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        fc = getattr(self, "fc", None)
        if fc is not None:
            fc.terminate()
        self.gcs.close()
        self.plant.terminate()

    def __enter__(self) -> "Stack":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


IN_AIR_2M = ("--set", "start.in_air=true", "--set", "start.position_ned_m=[0.0,0.0,-2.0]")
