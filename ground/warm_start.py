"""Plant and FC processes forked from a warmed-up starter instead of started as fresh
interpreters: what a batch of flights (a sweep, `ground demo`) pays once instead of per flight.

A plant or FC started as `python -m plant_sitl` / `python -m fc` spends over a second of a core
importing numpy, numba and its own modules and loading its compiled kernels from numba's cache
before it listens (docs/benchmarks.md, "Start-up"), twice per flight. With `StackOptions.warm_start`
one starter process (ground/starter.py) does that once, and each plant and FC is a fork of it: a
new process with its own memory, sockets, log and simulation, started from the state a fresh
interpreter reaches before it reads its arguments, which then runs the package's own `__main__`
with the same arguments, working directory, import path and exit status. A flight flown so has
the same results and logs as with fresh interpreters (tests/test_warm_start.py compares them).

One starter per ground process, started with the first warm start and kept until the ground
ends (`process_starter`): a Ray worker flying point after point keeps its own. What ends them:
the starter holds on to the ground and each child to the starter (PR_SET_PDEATHSIG,
sitl_common/lifeline.py), and the starter exits when its pipe from the ground closes, so kill -9
of the ground (or of the Ray worker) takes the starter and then the plant and FC with it.
"""

from __future__ import annotations

import functools
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path


class WarmStarter:
    """The starter process and the ground's end of its pipe (protocol: ground/starter.py)."""

    def __init__(self, cwd: Path, env: dict[str, str]) -> None:
        self._request_lock = threading.Lock()
        self._started: queue.Queue[dict] = queue.Queue()
        self._ended = threading.Condition()
        self._codes: dict[int, int] = {}
        self._running: set[int] = set()
        self.closed = False
        # The starter is started by the thread that reads its replies, which lives exactly as
        # long as the starter: its lifeline (PR_SET_PDEATHSIG) follows the thread that forked it,
        # and the caller's thread (a batch's flight thread) may end first.
        launched: queue.Queue[subprocess.Popen | BaseException] = queue.Queue()
        threading.Thread(target=self._serve, args=(cwd, env, launched), name="warm-starter", daemon=True).start()
        proc = launched.get()
        if isinstance(proc, BaseException):
            raise proc
        self._proc = proc

    def start(self, args: list[str], stderr_path: Path, cwd: Path, paths: list[str], timeout_s: float) -> int:
        """Fork `python -m <args>`; its pid. timeout_s: for the first one, the starter's own
        warm-up (minutes when the kernels compile after a source change)."""
        request = json.dumps({"args": args, "stderr": str(stderr_path), "cwd": str(cwd), "paths": paths})
        with self._request_lock:
            if self.closed:
                raise RuntimeError("the warm starter has ended (see the ground's stderr)")
            self._proc.stdin.write(request.encode() + b"\n")
            self._proc.stdin.flush()
            try:
                reply = self._started.get(timeout=timeout_s)
            except queue.Empty:
                raise TimeoutError(f"the warm starter did not start {args[0]} within {timeout_s:g} s") from None
        if "error" in reply:
            raise RuntimeError(f"the warm starter could not start {args[0]}: {reply['error']}")
        if "closed" in reply:
            raise RuntimeError("the warm starter has ended (see the ground's stderr)")
        with self._ended:
            self._running.add(reply["started"])
        return reply["started"]

    def returncode(self, pid: int) -> int | None:
        with self._ended:
            return self._codes.get(pid)

    def wait(self, pid: int, timeout_s: float | None) -> int | None:
        """The exit status of `pid` once it has ended, None after timeout_s."""
        with self._ended:
            self._ended.wait_for(lambda: pid in self._codes, timeout_s)
            return self._codes.get(pid)

    def _serve(self, cwd: Path, env: dict[str, str], launched: queue.Queue) -> None:
        try:
            proc = subprocess.Popen([sys.executable, "-m", "ground.starter"], cwd=cwd, env=env,
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        except BaseException as error:  # noqa: BLE001 - handed to the constructor
            launched.put(error)
            return
        launched.put(proc)
        for line in proc.stdout:
            reply = json.loads(line)
            if "ended" in reply:
                with self._ended:
                    self._codes[reply["ended"]] = reply["code"]
                    self._running.discard(reply["ended"])
                    self._ended.notify_all()
            else:
                self._started.put(reply)
        # The starter has gone (it never does before the ground unless it crashed): its children
        # get SIGTERM from their lifelines; each counts as ended once it has (it closes its log).
        self.closed = True
        proc.wait()
        self._started.put({"closed": True})
        with self._ended:
            orphans = set(self._running)
        for pid in orphans:
            deadline = time.monotonic() + 30.0
            while _alive(pid) and time.monotonic() < deadline:
                time.sleep(0.05)
            with self._ended:
                self._codes[pid] = -signal.SIGTERM
                self._ended.notify_all()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@functools.cache
def process_starter(cwd: Path, env_items: tuple[tuple[str, str], ...]) -> WarmStarter:
    """This process's starter for children in `cwd` with that environment, started on first
    use and kept while this process lives (as the standard library keeps its forkserver)."""
    return WarmStarter(cwd, dict(env_items))


class WarmProcess:
    """A forked plant or FC with the part of `subprocess.Popen`'s interface the ground uses:
    `args`, `pid`, `poll`, `wait`, `send_signal`, `kill`, `returncode`."""

    def __init__(self, module_args: list[str], stderr_path: Path, cwd: Path, env: dict[str, str],
                 timeout_s: float = 600.0) -> None:
        self.args = [sys.executable, "-m", *module_args]
        paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        # The starter's own environment is the children's: the launcher's pid is this process's.
        key = (cwd, tuple(sorted(env.items())))
        if process_starter(*key).closed:  # (it crashed: a new one)
            process_starter.cache_clear()
        self._starter = process_starter(*key)
        self.pid = self._starter.start(module_args, stderr_path, cwd, paths, timeout_s)

    @property
    def returncode(self) -> int | None:
        return self._starter.returncode(self.pid)

    def poll(self) -> int | None:
        return self._starter.returncode(self.pid)

    def wait(self, timeout: float | None = None) -> int:
        code = self._starter.wait(self.pid, timeout)
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return code

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)
