"""Plant and FC processes forked from a warmed-up starter instead of started as fresh
interpreters: what a batch of flights (a sweep, `ground demo`) pays once instead of per flight.

A plant or FC started as `python -m plant_sitl` / `python -m fc` spends over a second of a core
importing numpy, numba and its own modules and loading its compiled kernels from numba's cache
before it listens (docs/benchmarks.md, "Flights side by side"), twice per flight. With
`StackOptions.warm_start` one starter process (ground/starter.py) does that once, and each plant
and FC is a fork of it: a new process with its own memory, sockets, log and simulation, which
then runs the package's own `__main__` with the same arguments, environment, working directory,
import path, exit status and command line (setproctitle) as a fresh start. What differs: the
modules are already imported (the plant's and the FC's together) and the interpreter's hash seed
is the starter's. A flight flown so has the same results and logs as with fresh interpreters
(tests/test_warm_start.py compares them message for message).

One starter per ground process (`reserve_child`), started with the first warm start and kept
until the ground ends, or replaced when the source files have changed since it imported them: a
Ray worker flying point after point keeps its own. What ends them: the starter holds on to the
ground and each child to the starter (PR_SET_PDEATHSIG, sitl_common/lifeline.py), and the
starter exits when its pipe from the ground closes, so kill -9 of the ground (or of the Ray
worker) takes the starter and then the plant and FC with it.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ground.processes import REPO
from sitl_common.numba_cache import PACKAGES


@dataclass
class Child:
    """One requested child, as the ground knows it: its pid once started, its status once ended."""

    args: list[str]
    pid: int | None = None
    code: int | None = None
    error: str | None = None
    abandoned: bool = False  # (its start timed out: stopped as soon as it is reported)
    answered: threading.Event = field(default_factory=threading.Event)


class WarmStarter:
    """The starter process and the ground's end of its pipe (protocol: ground/starter.py)."""

    def __init__(self, cwd: Path, env: dict[str, str]) -> None:
        self.tree_stamp = tree_stamp()
        self._lock = threading.Condition()
        self._write_lock = threading.Lock()  # (the pipe's writers; never held with _lock)
        self._ids = itertools.count()
        self._requested: dict[int, Child] = {}  # request id → child, until answered
        self._running: dict[int, Child] = {}  # pid → child, until it has ended
        self.closed = False
        # The starter is started by the thread that reads its replies, which lives exactly as
        # long as the starter: its lifeline (PR_SET_PDEATHSIG) follows the thread that forked it,
        # and the caller's thread (a batch's flight thread) may end first.
        launched = threading.Event()
        self._launch_error: BaseException | None = None
        self._reader = threading.Thread(target=self._serve, args=(cwd, env, launched), name="warm-starter", daemon=True)
        self._reader.start()
        launched.wait()
        if self._launch_error is not None:
            raise self._launch_error

    def reserve(self, args: list[str]) -> tuple[int, Child]:
        """A request for a child about to be started (`start`): the starter counts as busy from
        now, so it is not closed under its caller."""
        with self._lock:
            if self.closed:
                raise RuntimeError("the warm starter has ended (its error is on the ground's stderr)")
            request_id = next(self._ids)
            child = self._requested[request_id] = Child(list(args))
            return request_id, child

    def release(self, reserved: tuple[int, Child]) -> None:
        """A reservation given up unused."""
        with self._lock:
            self._requested.pop(reserved[0], None)

    def start(self, reserved: tuple[int, Child], env: dict[str, str], stderr_path: Path, cwd: Path, paths: list[str],
              timeout_s: float) -> Child:
        """Fork `python -m <args>` (the reserved child's) with `env`; the child once started.
        timeout_s: for the first one, the starter's own warm-up (minutes when the kernels compile
        after a source change). A start given up (timeout, Ctrl-C, a cancelled Ray task) leaves
        nothing running: its child is stopped as soon as it is reported."""
        request_id, child = reserved
        line = json.dumps({"id": request_id, "args": child.args, "env": env, "stderr": str(stderr_path),
                           "cwd": str(cwd), "paths": paths}).encode() + b"\n"
        try:
            self._write(line)
        except (OSError, ValueError):  # (the starter has gone or is closing: its reader marks it closed)
            self.release(reserved)
            raise RuntimeError("the warm starter has ended (its error is on the ground's stderr)") from None
        deadline = time.monotonic() + timeout_s
        try:
            # In slices: a starter that ends meanwhile (Ctrl-C in its warm-up) answers every request.
            while not child.answered.wait(0.2):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"the warm starter did not start {child.args[0]} within {timeout_s:g} s")
        except BaseException:
            with self._lock:
                started = child.answered.is_set() and child.pid is not None
                child.abandoned = True
            if started:
                self.send_signal(child, signal.SIGTERM)
            raise
        if child.error is not None:
            raise RuntimeError(f"the warm starter could not start {child.args[0]}: {child.error}")
        if child.pid is None:
            raise RuntimeError(f"the warm starter ended before starting {child.args[0]} "
                               "(its error is on the ground's stderr)")
        return child

    def _write(self, line: bytes) -> None:
        with self._write_lock:
            self._proc.stdin.write(line)
            self._proc.stdin.flush()

    @property
    def busy(self) -> bool:
        """Whether a child of it is still starting or running (an ended starter is not)."""
        with self._lock:
            return not self.closed and bool(self._requested or self._running)

    def wait(self, child: Child, timeout_s: float | None) -> int | None:
        """The child's exit status once it has ended, None after timeout_s."""
        with self._lock:
            self._lock.wait_for(lambda: child.code is not None, timeout_s)
            return child.code

    def send_signal(self, child: Child, signum: int) -> None:
        """Through the starter, which delivers it only while the pid is its unreaped child."""
        with self._lock:
            if child.code is not None or child.pid is None:
                return
            closed = self.closed
        if not closed:
            try:
                self._write(json.dumps({"signal": child.pid, "number": int(signum)}).encode() + b"\n")
                return
            except (OSError, ValueError):
                pass
        _signal_orphan(child.pid, signum)  # (no starter: the child is init's now)

    def close(self) -> None:
        """End the starter (its children get their lifelines' SIGTERM)."""
        with self._write_lock:
            try:
                self._proc.stdin.close()
            except OSError:
                pass
        self._proc.wait()
        self._reader.join(timeout=60.0)  # (its last act: `closed`, and its children's statuses)

    def _serve(self, cwd: Path, env: dict[str, str], launched: threading.Event) -> None:
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "ground.starter"], cwd=cwd, env=env,
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        except BaseException as error:  # noqa: BLE001 - handed to the constructor
            self._launch_error = error
            launched.set()
            return
        launched.set()
        try:
            for line in self._proc.stdout:
                try:
                    reply = json.loads(line)
                except ValueError:
                    print(f"warm starter: not a reply, ignored: {line[:200]!r}", file=sys.stderr)
                    continue
                self._apply(reply)
        finally:
            with self._lock:
                self.closed = True
                for child in self._requested.values():
                    child.abandoned = True
                    child.answered.set()
                self._requested.clear()
                orphans = list(self._running.values())
                self._lock.notify_all()
            if self._proc.poll() is None:  # (the replies stopped making sense: end it, and its children)
                self._proc.terminate()
            self._proc.wait()
            self._reap_orphans(orphans)

    def _apply(self, reply: dict) -> None:
        abandoned = None
        with self._lock:
            if "ended" in reply:
                child = self._running.pop(reply["ended"], None)
                if child is not None:
                    child.code = reply["code"]
                    self._lock.notify_all()
                return
            child = self._requested.pop(reply.get("id"), None)
            if child is None:
                return
            if "started" in reply:
                child.pid = reply["started"]
                self._running[child.pid] = child
                if child.abandoned:
                    abandoned = child
            else:
                child.error = str(reply.get("error"))
            child.answered.set()
        if abandoned is not None:  # (its start timed out: nobody manages it, so it stops now)
            self.send_signal(abandoned, signal.SIGTERM)

    def _reap_orphans(self, orphans: list[Child]) -> None:
        """The starter has gone (it never does before the ground unless it crashed or was
        killed): its children got SIGTERM from their lifelines and are init's now. Each counts as
        ended once it has (it closes its log first), SIGKILL after 30 s for those left."""
        deadline = time.monotonic() + 30.0
        while any(process_alive(c.pid) for c in orphans) and time.monotonic() < deadline:
            time.sleep(0.05)
        for child in orphans:
            if process_alive(child.pid):
                _signal_orphan(child.pid, signal.SIGKILL)
            with self._lock:
                self._running.pop(child.pid, None)
                if child.code is None:
                    child.code = -signal.SIGTERM  # (its real status went to whoever reaped it)
                    self._lock.notify_all()


def process_alive(pid: int | None) -> bool:
    """Whether pid is a live (not zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _signal_orphan(pid: int | None, signum: int) -> None:
    if pid is not None and process_alive(pid):
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass


def tree_stamp() -> str:
    """A digest of (path, size, modification time) of every file of the four packages (the
    Python sources and the data they read at import, such as the parameter specs): a starter
    that imported another tree is replaced, as a fresh interpreter would read the new one."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*")):
            if "__pycache__" in path.parts:
                continue
            try:
                st = path.lstat()  # (an editor's lock file may be a dangling link; a file may go)
            except OSError:
                continue
            if stat.S_ISREG(st.st_mode):
                digest.update(f"{path.relative_to(REPO)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return digest.hexdigest()


_starter_lock = threading.Lock()
_starters: list[WarmStarter] = []  # (this process's current starter, once started: `reserve_child`)
_retired: list[WarmStarter] = []  # (replaced ones, closed once their last child has ended)


def reserve_child(env: dict[str, str], args: list[str]) -> tuple[WarmStarter, tuple[int, Child]]:
    """This process's starter and a reservation on it for a child `args`. The starter is
    started on first use (with `env`: its children get their own in each request) and kept while
    the process lives, as the standard library keeps its forkserver; replaced when it has ended
    or the sources have changed since it imported them (a replaced one is closed once the flights
    it started have ended)."""
    with _starter_lock:
        if _starters and (_starters[0].closed or _starters[0].tree_stamp != tree_stamp()):
            _retired.append(_starters.pop())
        idle = [s for s in _retired if not s.busy]
        for old in idle:
            _retired.remove(old)
        if not _starters:
            _starters.append(WarmStarter(REPO, env))
        starter = _starters[0]
        reserved = starter.reserve(args)
    for old in idle:  # (outside the lock: one warming up takes as long as it takes)
        old.close()
    return starter, reserved


class WarmProcess:
    """A forked plant or FC with the part of `subprocess.Popen`'s interface the ground uses:
    `args`, `pid`, `poll`, `wait`, `send_signal`, `kill`, `returncode`."""

    def __init__(self, module_args: list[str], stderr_path: Path, cwd: Path, env: dict[str, str],
                 timeout_s: float = 600.0) -> None:
        self.args = [sys.executable, "-m", *module_args]
        paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        self._starter, reserved = reserve_child(env, module_args)
        self._child = self._starter.start(reserved, env, stderr_path, cwd, paths, timeout_s)
        self.pid: int = self._child.pid

    @property
    def returncode(self) -> int | None:
        return self._child.code

    def poll(self) -> int | None:
        return self._child.code

    def wait(self, timeout: float | None = None) -> int:
        code = self._starter.wait(self._child, timeout)
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return code

    def send_signal(self, sig: int) -> None:
        self._starter.send_signal(self._child, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)
