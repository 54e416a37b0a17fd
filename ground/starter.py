"""The warm starter's process (`python -m ground.starter`, started by ground/warm_start.py):
imports the plant and the FC, loads every kernel their start-up loads, then forks one plant or
FC per request, each becoming exactly `python -m <package> <args>`.

Its pipe to the ground, one JSON object per line:
- in (stdin): `{"args": [package, ...], "stderr": path, "cwd": dir, "paths": [dir, ...]}`;
- out (stdout): `{"started": pid}` (or `{"error": text}`) per request, in order, and
  `{"ended": pid, "code": status}` when a child has ended (`subprocess.Popen.returncode`'s
  convention: the exit status, or minus the signal that ended it).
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
    """In a forked child: `python -m <request["args"]>` with stdout on /dev/null, stderr
    appended to request["stderr"], in request["cwd"] with request["paths"] first on the import
    path (what `ground.processes.child_env` gives a fresh interpreter), holding on to the
    starter. Never returns: the process exits with the module's status."""
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        null = os.open(os.devnull, os.O_RDWR)
        stderr = os.open(request["stderr"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.dup2(null, 0)
        os.dup2(null, 1)
        os.dup2(stderr, 2)
        for fd in (null, stderr, *starter_fds):
            os.close(fd)
        os.chdir(request["cwd"])
        sys.path[:0] = [p for p in request["paths"] if p not in sys.path]
        os.environ[PARENT_PID_ENV] = str(starter_pid)
        sys.argv = list(request["args"])
        # What ps, top and /proc/PID/cmdline show: the command a fresh start would have run.
        setproctitle.setproctitle(" ".join([sys.executable, "-m", *request["args"]]))
        # As `python -m`: the package's __main__ as "__main__", which takes its lifeline and
        # ends with sys.exit(main()).
        runpy.run_module(request["args"][0], run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as stop:
        if stop.code is None or isinstance(stop.code, int):
            code = stop.code or 0
        else:
            print(stop.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 - reported as the interpreter would, then status 1
        traceback.print_exc()
    finally:
        # What the interpreter's own exit does that matters here: join the threads, run the
        # exit handlers, flush. (Not the starter's clean-up: os._exit.)
        try:
            import threading

            threading._shutdown()  # type: ignore[attr-defined]
            import atexit

            atexit._run_exitfuncs()
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def serve() -> int:
    replies = sys.stdout
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    signal.set_wakeup_fd(wake_w)
    starter_pid = os.getpid()
    starter_fds = (0, wake_r, wake_w)  # (stdout, fd 1, is replaced by /dev/null in the child)

    def reply(message: dict) -> None:
        replies.write(json.dumps(message) + "\n")
        replies.flush()

    pending = b""
    while True:
        try:
            ready, _, _ = select.select([0, wake_r], [], [])
        except InterruptedError:
            continue
        if wake_r in ready:
            os.read(wake_r, 4096)
        while True:  # reap every child that has ended
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            reply({"ended": pid, "code": os.waitstatus_to_exitcode(status)})
        if 0 in ready:
            chunk = os.read(0, 65536)
            if not chunk:  # the ground has ended: so does the starter, and its children's lifelines
                return 0
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for line in lines:
                try:
                    request = json.loads(line)
                    sys.stdout.flush()
                    pid = os.fork()
                except Exception as error:  # noqa: BLE001 - a bad request is answered, not fatal
                    reply({"error": f"{type(error).__name__}: {error}"})
                    continue
                if pid == 0:
                    become(request, starter_fds, starter_pid)
                reply({"started": pid})


def main() -> int:
    hold_on_to_parent()
    # Ctrl-C reaches the whole process group: the ground and the children handle it (they close
    # their logs); the starter ends when the ground does (its pipe), without a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warm_up()
    gc.freeze()  # (what the children inherit stays out of their collector's way: copy-on-write)
    return serve()


if __name__ == "__main__":
    sys.exit(main())
