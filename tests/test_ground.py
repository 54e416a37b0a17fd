"""The ground script end to end: real plant and FC processes in lockstep, driven over MAVLink."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from sitl_common.mcap_log import LogFile, read_messages, read_topic
from tests.support.logs import deterministic_messages, library_messages
from tests.support.processes import REPO, processes_naming

SHORT_S3 = str(REPO / "tests" / "scenarios" / "short_s3.toml")


def ground(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ground", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory):
    """The short Scenario 3, flown twice with the same files and code (the first with the
    processes sleeping, the second busy-polling), and once more through the library paths only
    (no compiled steps). The spin is explicit: the suite runs two tests at a time on 2 cores,
    where the single-stack default (busy-polling) would fight the other test for the cores."""
    base = tmp_path_factory.mktemp("ground")
    out = []
    for name, extra in (("a", ("--spin", "0")), ("b", ("--spin", "0.001")),
                        ("slow", ("--spin", "0", "--no-fast-steps", "--no-figures"))):
        result = ground("scenario", SHORT_S3, "--log-dir", str(base), "--run-name", name, "--quiet", *extra)
        assert result.returncode == 0, result.stderr + result.stdout
        out.append(base / name / "intsmc")
    return out


def test_short_scenario_flies_and_writes_everything(short_runs):
    run = short_runs[0]
    for name in ("plant.mcap", "fc.mcap", "ground.mcap", "results.json", "run.json", "fig_trajectory_3d.png",
                 "fig_position_errors.png", "fig_attitude_thrust.png", "fig_rotor_speeds.png", "fig_gusts.png"):
        assert (run / name).exists(), name
    results = json.loads((run / "results.json").read_text())
    assert results["crashed"] is False
    assert results["steps"] == 1501  # 0 … 3 s at 500 Hz, from the logs
    # The vehicle converges from its 0.87 m initial error despite the 3 m/s gust and the rotor
    # fault at 1.5 s: over the last 0.5 s the position error stays below a sixth of where it
    # started (the surface of Eq. (3) reached, e decays on it; the paper's full Scenario 3 holds
    # ‖e_p‖ ≤ 0.059 m after its transient).
    import numpy as np

    from ground.metrics import load_run

    d = load_run(run)
    e_norm = np.linalg.norm(d.position - d.ref_p, axis=1)
    assert e_norm[0] == pytest.approx(np.linalg.norm([0.5, 0.5, 0.5]), abs=0.01)
    assert e_norm[d.t >= 2.5].max() < e_norm[0] / 6
    assert results["max_wind_m_s"] == pytest.approx(3.0, abs=1e-3)
    # The setpoint stream keeps arriving to the last step (the FC judges offboard loss by arrivals).
    texts = [m["message"] for _, m in read_topic(run / "fc.mcap", "/fc/log")]
    assert "Mode: Offboard" in texts and not any("Offboard lost" in text for text in texts)


def test_scenario_runs_are_deterministic(short_runs):
    a, b = (json.loads((r / "results.json").read_text()) for r in short_runs[:2])
    assert a == b
    for log in ("plant.mcap", "fc.mcap"):
        assert deterministic_messages(short_runs[0] / log) == deterministic_messages(short_runs[1] / log), log


def test_the_compiled_steps_give_the_library_paths_flight(short_runs):
    # Both processes' compiled steady steps (plant_sitl/bridge/fast_step.py, fc/fast_step.py)
    # against every step through Python: the same logs, message for message.
    fast, slow = short_runs[0], short_runs[2]
    assert json.loads((fast / "results.json").read_text()) == json.loads((slow / "results.json").read_text())
    for log in ("plant.mcap", "fc.mcap"):
        assert deterministic_messages(fast / log) == deterministic_messages(slow / log), log


def test_a_late_ground_makes_the_run_slower_not_different(short_runs, tmp_path, monkeypatch):
    # A busy machine can hold the ground back (the figures of other runs, a loaded CI box):
    # here it stalls a full second before every third chunk of setpoints. The FC, whose
    # offboard-loss check judges the stream by arrivals, must wait at its hold horizon rather
    # than see the stream lost (ground/session.py: arrivals ≤ CHUNK + TRIGGER < COM_OF_LOSS_T
    # apart in FC time), and the run must be the prompt one, message for message.
    import itertools
    import time

    from ground.metrics import write_results
    from ground.runner import run_scenario
    from ground.scenario import load_scenario
    from ground.session import ScriptedSession

    send = ScriptedSession._send_setpoints_until
    calls = itertools.count()

    def late_send(self, t_end_s):
        if next(calls) % 3 == 2:
            time.sleep(1.0)
        send(self, t_end_s)

    monkeypatch.setattr(ScriptedSession, "_send_setpoints_until", late_send)
    scenario = load_scenario(SHORT_S3)
    late = tmp_path / "late"
    run_scenario(scenario, "intsmc", late)
    assert next(calls) >= 6  # (3 s of flight is 6 chunks: two of them were late)
    assert write_results(late, scenario.paper) == json.loads((short_runs[0] / "results.json").read_text())
    texts = [m["message"] for _, m in read_topic(late / "fc.mcap", "/fc/log")]
    assert not any("Offboard lost" in text for text in texts)
    for log in ("plant.mcap", "fc.mcap"):
        assert deterministic_messages(late / log) == deterministic_messages(short_runs[0] / log), log


def test_logs_read_the_same_with_the_mcap_library_and_its_ros1_decoder(short_runs):
    # What Foxglove-like tools see (mcap's reader, mcap-ros1-support's decoder) is what
    # `ground report` reads, message for message, on every channel of the three files.
    for log in ("plant.mcap", "fc.mcap", "ground.mcap"):
        path = short_runs[0] / log
        ours = list(read_messages(path))
        theirs = library_messages(path, log_time_order=False)
        assert len(ours) == len(theirs) > 1500, log
        assert ours == theirs, log


def test_every_channel_and_field_a_run_logs_is_in_docs_logs(short_runs):
    # docs/logs.md is the reader's map of the files: a channel or field added without it fails.
    from sitl_common.log_reference import undocumented

    missing = undocumented(short_runs[0], (REPO / "docs" / "logs.md").read_text())
    assert missing == [], ("docs/logs.md is stale: run python -m sitl_common.log_reference RUN --write "
                           "docs/logs.md\n" + "\n".join(missing))


def test_fault_reaches_the_plant_at_the_stated_time(short_runs):
    events = read_topic(short_runs[0] / "plant.mcap", "/plant/events")
    assert [(round(m["t_s"], 6), m["event"]["rotor"], m["event"]["effectiveness"]) for _, m in events] == [(1.5, 1, 0.5)]
    states = LogFile(short_runs[0] / "plant.mcap").table("/plant/state")
    effectiveness = dict(zip(states.t_ns.tolist(), states["effectiveness"][:, 0].tolist()))
    assert effectiveness[1_498_000_000] == 1.0 and effectiveness[1_500_000_000] == 0.5


def test_report_reproduces_results_from_the_logs(short_runs, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(short_runs[0], copy)
    original = (copy / "results.json").read_text()
    (copy / "results.json").unlink()
    for png in copy.glob("*.png"):
        png.unlink()
    result = ground("report", str(copy))
    assert result.returncode == 0, result.stderr
    assert (copy / "results.json").read_text() == original
    assert (copy / "fig_trajectory_3d.png").exists()
    assert "short_s3" in result.stdout


@pytest.mark.parametrize("args, message", [
    (("scenario", "no_such_scenario"), "unknown scenario"),
    (("scenario", "scenario1", "--controller", "lqr"), "unknown controller"),
    (("fault", "--rotor", "5", "--effectiveness", "0.5"), "rotor must be 1..4"),
    (("fault", "--rotor", "1", "--effectiveness", "1.7"), "effectiveness must be in [0, 1]"),
    (("fly", "--trajectory", "zigzag", "--timeout", "1"), "unknown trajectory"),
    (("report", "/nonexistent/run"), "no such run directory"),
])
def test_bad_input_gets_one_line_and_nonzero_exit(args, message):
    result = ground(*args, timeout=60)
    assert result.returncode != 0
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_unreachable_fc_is_a_clear_error():
    # Port 0: the ground listens on a port its OS picks, where no FC can be sending.
    result = ground("fault", "--rotor", "1", "--listen-port", "0", "--timeout", "1", timeout=60)
    assert result.returncode == 1
    assert "no flight controller heard" in result.stderr and "Traceback" not in result.stderr


def test_a_terminated_ground_leaves_no_process_behind(tmp_path):
    # SIGTERM (a scheduler, `kill`) mid-flight: the ground stops its plant and FC like Ctrl-C
    # does, and no process of the run is left.
    import signal
    import time

    run = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "ground", "scenario", SHORT_S3, "--log-dir", str(tmp_path),
                             "--run-name", "killed", "--quiet", "--no-figures", "--spin", "0"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120.0
    while not (run / "intsmc" / "fc.ports").exists() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.05)
    assert (run / "intsmc" / "fc.ports").exists(), "the stack never came up"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60.0) == 130

    while processes_naming(run) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_naming(run) == {}
