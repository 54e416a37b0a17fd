"""Plant and FC forked from the warm starter (ground/warm_start.py, ground/starter.py): the same
processes, results and logs as fresh interpreters, the same failures reported, and nothing left
running when the ground is killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from ground.metrics import write_results
from ground.processes import StackOptions, start_fc
from ground.runner import run_scenario
from ground.scenario import load_scenario
from tests.support.logs import deterministic_messages
from ground.warm_start import process_alive
from tests.support.processes import REPO, command_line, parent_pid, processes_naming

SHORT_S3 = REPO / "tests" / "scenarios" / "short_s3.toml"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the starter's lifelines need Linux")


@pytest.mark.timeout(300)
def test_a_warm_started_flight_is_the_fresh_flight(tmp_path):
    scenario = load_scenario(str(SHORT_S3))
    runs = {}
    parents = {}
    for name, warm in (("fresh", False), ("warm", True), ("warm-again", True)):
        runs[name] = tmp_path / name

        def progress(simulated_s, error_m, crashed, run=runs[name], name=name):
            if name not in parents:  # (mid-flight: whose children the plant and FC are)
                parents[name] = {(parent_pid(pid), command_line(parent_pid(pid))) for pid in processes_naming(run)
                                 if pid != os.getpid()}

        summary = run_scenario(scenario, "intsmc", runs[name], options=StackOptions(spin_s=0.0, warm_start=warm),
                               progress=progress)
        # Both ended as they do when started fresh: the plant by itself at the run's end, the
        # FC on the ground's SIGTERM (its log closed: 128 + 15).
        assert summary["timing"]["exit_codes"] == {"plant": 0, "fc": 143}, name
    # Started fresh, the plant and the FC are the test's children; warm, the starter's.
    assert parents["fresh"] == {(os.getpid(), command_line(os.getpid()))}
    # (one parent for both warm flights' plant and FC: the same starter served the second)
    assert len(parents["warm"]) == 1 and parents["warm"] == parents["warm-again"], parents
    assert " -m ground.starter" in next(iter(parents["warm"]))[1], parents
    results = {name: write_results(run, scenario.paper) for name, run in runs.items()}
    assert results["warm"] == results["fresh"] == results["warm-again"]
    assert results["fresh"]["steps"] == 1501  # (a real flight: 3 s at 500 Hz)
    for log in ("plant.mcap", "fc.mcap"):
        fresh = deterministic_messages(runs["fresh"] / log)
        assert deterministic_messages(runs["warm"] / log) == fresh, log
        assert deterministic_messages(runs["warm-again"] / log) == fresh, log


@pytest.mark.parametrize("warm", [False, True], ids=["fresh", "warm"])
def test_a_child_that_fails_at_start_is_reported_alike(tmp_path, warm):
    # An FC refusing its arguments exits with status 2 and says why on its stderr, started
    # either way; the ground reports the status and where to read the reason.
    with pytest.raises(RuntimeError, match=r"-m fc exited with 2 before it was ready"):
        start_fc(tmp_path, 9, 9, "intsmc", {"NO_SUCH_PARAM": 1.0}, timeout_s=300.0,
                 options=StackOptions(warm_start=warm))
    assert "NO_SUCH_PARAM" in (tmp_path / "fc.stderr").read_text()


@pytest.mark.parametrize("warm", [False, True], ids=["fresh", "warm"])
def test_an_fc_that_cannot_bind_closes_its_log(tmp_path, warm):
    # Its GCS port taken: status 1, the reason on stderr, and the log it had opened closed (a
    # finished file that reads back with its format record), not left half-written.
    import socket

    from ground.processes import Managed
    from sitl_common.mcap_log import LogFile, is_finished

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        fc = Managed("fc", ["fc", "--plant", "127.0.0.1:9", "--gcs-port", "9", "--gcs-local-port",
                            str(taken.getsockname()[1]), "--log-dir", str(tmp_path), "--quiet"], tmp_path,
                     warm_start=warm, start_timeout_s=300.0)
        assert fc.wait(120.0) == 1
    finally:
        taken.close()
    assert "cannot bind a link" in fc.stderr()
    assert is_finished(tmp_path / "fc.mcap")
    assert "log_format" in LogFile(tmp_path / "fc.mcap").metadata


_GROUND = """
import sys
from pathlib import Path
from ground.processes import StackOptions
from ground.runner import run_scenario
from ground.scenario import load_scenario
said = []
def progress(simulated_s, error_m, crashed):
    if simulated_s >= 1.0 and not said:  # (the test kills us once it reads this)
        said.append(print("flying", flush=True))
run_scenario(load_scenario("scenario1"), "intsmc", Path(sys.argv[1]), options=StackOptions(warm_start=True),
             progress=progress)
"""


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the processes")
@pytest.mark.timeout(300)
def test_a_killed_ground_takes_its_warm_started_stack_with_it(tmp_path):
    # kill -9 of the ground mid-flight (nothing of it runs to stop its children): its starter
    # sees its pipe close and exits, and the plant and FC, holding on to the starter, follow.
    run = tmp_path / "killed"
    stderr = open(tmp_path / "ground.stderr", "w")  # noqa: SIM115 - (a file: a pipe nobody reads could fill)
    ground = subprocess.Popen([sys.executable, "-c", _GROUND, str(run)], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=stderr, text=True)
    try:
        # A second of the flight flown (blocking read: the test's timeout mark bounds it).
        assert ground.stdout.readline() == "flying\n", (tmp_path / "ground.stderr").read_text()
        stack = {pid: c for pid, c in processes_naming(run).items() if pid != ground.pid}  # (its argv names it)
        # Found by their command lines, which read as a fresh start's (setproctitle).
        assert sorted(c.split(" -m ")[1].split()[0] for c in stack.values()) == ["fc", "plant_sitl"], stack
        starters = [pid for pid, c in processes_naming("-m ground.starter").items() if parent_pid(pid) == ground.pid]
        assert len(starters) == 1 and all(parent_pid(pid) == starters[0] for pid in stack)
        ground.send_signal(signal.SIGKILL)
        ground.wait(timeout=30.0)
        deadline = time.monotonic() + 30.0
        while (left := {**processes_naming(run), **{p: "starter" for p in starters if process_alive(p)}}) \
                and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not left, f"left running: {left}"
        # The FC and plant closed their logs on the lifeline's SIGTERM (finished files), with
        # the flight's per-step records: over 1 s flown at 500 Hz, less at most the 0.3 s
        # before the kill a log may lose (issue 10's bar).
        from sitl_common.mcap_log import is_finished, read_topic

        for log, topic in (("plant.mcap", "/plant/state"), ("fc.mcap", "/fc/control")):
            assert is_finished(run / log), log
            assert len(read_topic(run / log, topic)) > 0.7 * 500, log
    finally:
        stderr.close()
        if ground.poll() is None:
            ground.kill()
        for pid in processes_naming(run):  # (the test's own clean-up if it failed)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.timeout(300)  # (its warm-up on a loaded machine)
def test_the_starter_answers_a_bad_request_and_goes_on(tmp_path):
    # Its pipe's protocol (ground/starter.py): a line that is not a request is answered with an
    # error, not a crash; the next request is forked and its end reported with the module's own
    # status (an FC refusing an option: 2, as argparse exits); end of input ends the starter.
    from ground.processes import child_env

    env = child_env()
    starter = subprocess.Popen([sys.executable, "-m", "ground.starter"], cwd=REPO, env=env,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        request = {"id": 7, "args": ["fc", "--no-such-option"], "env": env, "stderr": str(tmp_path / "fc.stderr"),
                   "cwd": str(REPO), "paths": []}
        starter.stdin.write(b"not json\n" + json.dumps(request).encode() + b"\n")
        starter.stdin.flush()
        replies = [json.loads(starter.stdout.readline()) for _ in range(3)]  # (blocking: the timeout mark)
        assert "error" in replies[0] and replies[0]["id"] is None
        assert replies[1]["id"] == 7
        assert replies[2] == {"ended": replies[1]["started"], "code": 2}
        assert "--no-such-option" in (tmp_path / "fc.stderr").read_text()
        starter.stdin.close()
        assert starter.wait(timeout=30.0) == 0
    finally:
        if starter.poll() is None:
            starter.kill()


@pytest.mark.timeout(300)
def test_stacks_started_side_by_side_share_one_starter_and_a_late_start_is_stopped(tmp_path):
    # A batch's flight threads start their processes at the same time: one starter serves them
    # all. A start that times out (here: before the starter has even warmed up) leaves nothing
    # behind and shifts no other start's answer.
    import threading

    from ground.processes import Managed, child_env
    from ground.warm_start import WarmStarter

    late = WarmStarter(REPO, child_env())
    try:
        timed_out = late.reserve(["plant_sitl", "run", "--port", "0", "--port-file", str(tmp_path / "late.port")])
        with pytest.raises(TimeoutError):
            late.start(timed_out, child_env(), tmp_path / "late.stderr", REPO, [], timeout_s=0.01)
        on_time = late.start(late.reserve(["fc", "--no-such-option"]), child_env(), tmp_path / "on_time.stderr",
                             REPO, [], timeout_s=240.0)
        assert late.wait(on_time, 60.0) == 2  # (its own answer: not the timed-out plant's)
        # The timed-out plant was forked after all (it has a pid), and stopped as soon as it was.
        assert late.wait(timed_out[1], 60.0) is not None and timed_out[1].pid not in (None, on_time.pid)
        deadline = time.monotonic() + 60.0
        while processes_naming(tmp_path / "late.port") and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not processes_naming(tmp_path / "late.port"), "the timed-out start was left running"
    finally:
        late.close()

    plants: list[Managed] = []

    def start(k: int) -> None:
        plants.append(Managed("plant", ["plant_sitl", "run", "--port", "0", "--port-file", str(tmp_path / f"p{k}.port"),
                                        "--quiet", "--no-log"], tmp_path, warm_start=True, start_timeout_s=240.0))

    threads = [threading.Thread(target=start, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=240.0)
    try:
        assert len(plants) == 2
        for k, plant in enumerate(plants):
            plant.ready(tmp_path / f"p{k}.port", 120.0)
        assert parent_pid(plants[0].proc.pid) == parent_pid(plants[1].proc.pid)
        assert " -m ground.starter" in command_line(parent_pid(plants[0].proc.pid))
    finally:
        codes = [plant.stop() for plant in plants]
    assert codes == [143, 143]  # (SIGTERM: each closed and exited as a fresh plant does)


@pytest.mark.timeout(300)
def test_a_starter_is_replaced_once_the_sources_change(monkeypatch):
    # A fresh interpreter reads the files as they are now: a starter that imported an older
    # tree is replaced at the next start, and closed once nothing it started is still starting
    # or running (here: a reservation for a child, held, then given up).
    from ground import warm_start
    from ground.processes import child_env

    first, held = warm_start.reserve_child(child_env(), ["fc"])
    again, spare = warm_start.reserve_child(child_env(), ["fc"])
    assert again is first  # (unchanged tree: kept)
    first.release(spare)
    monkeypatch.setattr(warm_start, "tree_stamp", lambda: "another tree")
    second, spare = warm_start.reserve_child(child_env(), ["fc"])
    second.release(spare)
    assert second is not first and not first.closed  # (replaced, but busy: kept for its child)
    first.release(held)
    third, spare = warm_start.reserve_child(child_env(), ["fc"])
    third.release(spare)
    assert third is second and first.closed  # (idle now: closed)
