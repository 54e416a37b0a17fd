"""The warm starter's process (`python -m ground.starter`, started by ground/warm_start.py):
imports the plant and the FC, loads every kernel their start-up loads, then forks one plant or
FC per request, each becoming `python -m <package> <args>`.

Its pipe to the ground, one JSON object per line:
- in (stdin): `{"id": n, "args": [package, ...], "env": {...}, "stderr": path, "cwd": dir,
  "paths": [dir, ...]}` to start a child, `{"signal": pid, "number": signum}` to signal one;
- out (the stdout it was started with, which the warm-up and the children never see): per start
  request `{"id": n, "started": pid}` or `{"id": n, "error": text}`, and `{"ended": pid, "code":
  status}` once a child has ended (`subprocess.Popen.returncode`'s convention: the exit status, or
  minus the signal that ended it). A pid's "ended" always comes before a later child's "started"
  with the same pid (only the starter reaps its children, and it reports each at once).
- Signals go through the starter because only it knows, race-free, whether a pid is still its
  unreaped child: a signal for any other pid is dropped.
End of stdin (the ground has ended, however) ends the starter, and the kernel then sends each
child still running SIGTERM (its lifeline: sitl_common/lifeline.py), on which it closes its
log and exits.
"""

from __future__ import annotations

import gc
import json
import os
import runpy
import select
import signal
import sys
import traceback

import setproctitle

from sitl_common.lifeline import PARENT_PID_ENV, hold_on_to_parent


def warm_up() -> None:
    """What a fresh plant and FC load before their first step, done once here: their imports
    and every kernel their `warm_up`s load (numba's cache), the FC's compiled step included
    (which needs a flight controller: a throwaway one, logging into a scratch directory, its
    plant's port file never written so it sends nothing, then closed)."""
    import tempfile
    from pathlib import Path

    from fc import app as fc_app
    from fc.links.udp_link import LinkConfig
    from plant_sitl import app as plant_app
    from plant_sitl.config import PlantConfig

    plant_app.warm_up(PlantConfig())  # (its compiled step too, on a throwaway plant)
    with tempfile.TemporaryDirectory(prefix="warm-starter-") as scratch:
        fc = fc_app.FlightController(fc_app.FcConfig(
            plant_port_file=Path(scratch) / "plant.port", gcs=LinkConfig("gcs", 0, None),
            api=LinkConfig("api", 0, None), log_path=Path(scratch) / "fc.mcap", quiet=True, hold_at_start=True))
        fc.close()


def become(request: dict, starter_fds: tuple[int, ...], starter_pid: int) -> None:
    """In a forked child: `python -m <request["args"]>` with request["env"] as its environment,
    stdin and stdout on /dev/null, stderr appended to request["stderr"], in request["cwd"] with
    request["paths"] first on the import path (what `ground.processes.child_env` gives a fresh
    interpreter's), holding on to the starter. Never returns: the process exits with the
    module's status, as a fresh `python -m` would."""
    code, interrupted = 1, False
    try:
        signal.set_wakeup_fd(-1)
        for signum, handler in ((signal.SIGCHLD, signal.SIG_DFL), (signal.SIGINT, signal.default_int_handler)):
            signal.signal(signum, handler)
        null = os.open(os.devnull, os.O_RDWR)
        stderr = os.open(request["stderr"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.dup2(null, 0)
        os.dup2(null, 1)
        os.dup2(stderr, 2)
        for fd in (null, stderr, *starter_fds):
            if fd > 2:
                os.close(fd)
        # What ps, top and /proc/PID/cmdline show: the command a fresh start would have run.
        setproctitle.setproctitle(" ".join([sys.executable, "-m", *request["args"]]))
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.path[:0] = [p for p in request["paths"] if p not in sys.path]
        os.environ[PARENT_PID_ENV] = str(starter_pid)
        sys.argv = list(request["args"])
        # As `python -m`: the package's __main__ as "__main__", which takes its lifeline and
        # ends with sys.exit(main()).
        runpy.run_module(request["args"][0], run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as stop:
        if stop.code is None or isinstance(stop.code, int):
            code = stop.code or 0
        else:
            print(stop.code, file=sys.stderr)
    except KeyboardInterrupt:  # (ends by SIGINT, as the interpreter ends an uncaught Ctrl-C)
        traceback.print_exc()
        interrupted = True
    except BaseException:  # noqa: BLE001 - reported as the interpreter would, then status 1
        traceback.print_exc()
    # What the interpreter's own exit does that a plant or FC needs: join its threads, run the
    # exit handlers, flush the standard streams. Not the rest of it (tearing down the ~900
    # modules and objects inherited from the starter takes 0.5-1 s of a core, long enough for
    # the FC to report its plant lost between a plant's end and its own stop): both close
    # their logs and files themselves before they return.
    try:
        import atexit
        import threading

        if hasattr(threading, "_shutdown"):
            threading._shutdown()
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        if interrupted:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGINT)
        os._exit(code & 0xFF)


def _single_threaded() -> bool:
    """fork(2) copies only the calling thread: a starter with another Python thread (a warm-up
    that left one running, such as the live view's) would hand its children whatever that thread
    held (a lock, the state it was changing). The native thread pools numpy's and scipy's OpenBLAS start at import
    are not counted: OpenBLAS shuts its pool down around fork (pthread_atfork), as it must for
    every forking Python program that imports numpy."""
    import threading

    return threading.active_count() == 1


def serve(reply_fd: int) -> int:
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    signal.set_wakeup_fd(wake_w)
    starter_pid = os.getpid()
    starter_fds = (reply_fd, wake_r, wake_w)
    children: set[int] = set()

    def reply(message: dict) -> None:
        data = memoryview(json.dumps(message).encode() + b"\n")
        while data:  # (a signal may cut a write to a full pipe short)
            data = data[os.write(reply_fd, data):]

    pending = b""
    while True:
        try:
            ready, _, _ = select.select([0, wake_r], [], [])
        except InterruptedError:
            continue
        if wake_r in ready:
            os.read(wake_r, 4096)
        while children:  # reap every child that has ended, and say so before anything else
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            children.discard(pid)
            reply({"ended": pid, "code": os.waitstatus_to_exitcode(status)})
        if 0 not in ready:
            continue
        chunk = os.read(0, 65536)
        if not chunk:  # the ground has ended: so does the starter, and its children's lifelines
            return 0
        pending += chunk
        *lines, pending = pending.split(b"\n")
        for line in lines:
            request = None
            try:
                request = json.loads(line)
                if "signal" in request:
                    if request["signal"] in children:  # (not yet reaped: the pid is still that child)
                        os.kill(request["signal"], int(request["number"]))
                    continue
                if not _single_threaded():
                    raise RuntimeError("the starter has more than one thread: refusing to fork")
                pid = os.fork()
            except Exception as error:  # noqa: BLE001 - a bad request is answered, not fatal
                reply({"id": request.get("id") if isinstance(request, dict) else None,
                       "error": f"{type(error).__name__}: {error}"})
                continue
            if pid == 0:
                try:
                    become(request, starter_fds, starter_pid)
                finally:  # (a signal landing in become's last lines: the child still never runs on here)
                    os._exit(1)
            children.add(pid)
            reply({"id": request["id"], "started": pid})


def main() -> int:
    hold_on_to_parent()
    # setproctitle claims the memory of argv and the environment strings on first use, which
    # the children's titles need: now, before a child replaces its environment.
    setproctitle.setproctitle(setproctitle.getproctitle())
    # The replies get a descriptor of their own; fd 1 becomes stderr, so that nothing the warm-up
    # prints (numba's cache debugging, a warning) can corrupt them.
    reply_fd = os.dup(1)
    os.dup2(2, 1)
    try:
        warm_up()
    except KeyboardInterrupt:  # (Ctrl-C while warming up: the ground is being stopped too)
        return 130
    # Ctrl-C reaches the whole process group: the ground and the children handle it (they close
    # their logs); the starter ends when the ground does (its pipe), without a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    gc.collect()  # (what the warm-up left in cycles, its throwaway sockets and selectors, goes now)
    gc.freeze()  # (what the children inherit stays out of their collector's way: copy-on-write)
    return serve(reply_fd)


if __name__ == "__main__":
    sys.exit(main())
