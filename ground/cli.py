"""`ground` (console script, `python -m ground`): fly trajectories, inject faults, run the paper's
scenarios over MAVLink and turn their logs into tables and figures."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
import time
from pathlib import Path

from sitl_common.live import DEFAULT_URL as DEFAULT_LIVE_URL

# (scenario, the run of another scenario it is compared with in the figures)
SCENARIOS_DEMO = (
    ("scenario1", None), ("scenario2", None), ("scenario3", None), ("scenario3_axis_priority", None),
    ("section4_4", ("scenario3", "intsmc")), ("section4_4_axis_priority", ("scenario3_axis_priority", "intsmc")),
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ground", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    fly = sub.add_parser("fly", help="fly a trajectory through a running flight controller (like a ground station)")
    _link_args(fly)
    fly.add_argument("--trajectory", default="spiral", help="spiral | hover | circle | figure8 | waypoints | csv (default %(default)s)")
    fly.add_argument("--waypoints", help='for waypoints: "t,n,e,d,yaw_deg; t,n,e,d,yaw_deg; ..." (first t = 0)')
    fly.add_argument("--csv", type=Path, help="for csv: file with t_s,north_m,east_m,down_m[,yaw_deg]")
    fly.add_argument("--duration", type=float, help="seconds of FC time (default: the trajectory's)")
    fly.add_argument("--rate", type=float, default=50.0, help="setpoints per second of FC time (default %(default)s)")
    fly.add_argument("--takeoff-alt", type=float, default=2.0, help="takeoff height above home if on the ground (m)")
    fly.add_argument("--land", action="store_true", help="land at the end (default: hold)")

    mis = sub.add_parser("mission", help="check a QGroundControl .plan file, upload it (mission, geofence, rally "
                                         "points) to a running flight controller and fly it")
    _link_args(mis)
    mis.add_argument("plan", type=Path, help="the .plan file")
    mis.add_argument("--upload-only", action="store_true", help="upload and stop (do not arm or start)")
    mis.add_argument("--max-home-offset", type=float, default=100.0, metavar="M",
                     help="refuse a plan whose planned home is farther than this from the vehicle's (m; 0: no check; "
                          "default %(default)s)")
    mis.add_argument("--flight-timeout", type=float, default=600.0, metavar="S",
                     help="wall seconds to wait for the mission to end (default %(default)s)")

    fault = sub.add_parser("fault", help="set a rotor's effectiveness μ (0 = lost, 1 = healthy) through the FC")
    _link_args(fault)
    fault.add_argument("--rotor", type=int, required=True, help="rotor 1..4 (paper numbering), 0 = all")
    fault.add_argument("--effectiveness", type=float, help="μ in [0, 1] (default 0: rotor off)")
    fault.add_argument("--clear", action="store_true", help="μ = 1 (healthy)")
    fault.add_argument("--at", type=float, help="simulated time (s) at which it takes effect (default: now)")

    sc = sub.add_parser("scenario", help="run a scenario with the real plant and FC processes in lockstep")
    sc.add_argument("scenario", help="scenario1 | scenario2 | scenario3 | section4_4 | path/to/file.toml")
    sc.add_argument("--controller", default="all",
                    help="intsmc | ntsmc | vhg-ntsmc | indi | pid | module:Class (a user controller, "
                         "docs/controllers.md) | all (the scenario's controllers; default)")
    sc.add_argument("--baselines", action="store_true",
                    help="with --controller all, also fly the scenario's baselines (INDI, PX4 cascade; "
                         "docs/controllers.md), as `ground demo --baselines` does")
    sc.add_argument("--duration", type=float, help="shorten the run (simulated s)")
    sc.add_argument("--log-dir", type=Path, default=Path("logs"), help="parent of the run directories (default %(default)s)")
    sc.add_argument("--run-name", help="run directory name (default <scenario>-<UTC time>)")
    sc.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="extra FC parameter for this run")
    sc.add_argument("--search-gains", action="store_true",
                    help="§4.4: search the lowest inner-loop multipliers c1, c2 keeping NTSMC alive (many runs)")
    sc.add_argument("--c2", default="1,2,5,10,20,40", help="with --search-gains: the K2 multipliers to try (default %(default)s)")
    sc.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sc.add_argument("--live", nargs="?", const=DEFAULT_LIVE_URL, metavar="URL",
                    help="watch the run in Foxglove: serve every process's channels at URL (default "
                         f"{DEFAULT_LIVE_URL}; port 0: any free port, printed); the flights then fly one at a time "
                         "(docs/foxglove.md)")
    _stack_args(sc)
    _batch_args(sc)

    rep = sub.add_parser("report", help="recompute results.json and figures of a run from its MCAP logs alone")
    rep.add_argument("run", type=Path, help="a run directory (with plant.mcap, fc.mcap, ground.mcap) or a parent of several")
    rep.add_argument("--no-figures", action="store_true")

    sw = sub.add_parser("sweep", help="fly a scenario over axes of variation (grid, Latin hypercube, bisection); "
                                      "results.csv (docs/sweeps.md)")
    sw.add_argument("spec", type=Path, help="the sweep file (TOML: base, [axes], [sample], [ranges], [bisect])")
    sw.add_argument("--out", type=Path, required=True, help="the sweep's directory (re-running it skips finished points)")
    sw.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="where the points fly (default %(default)s: a pool of stacks on this machine)")
    sw.add_argument("--address", help="with --backend ray: the cluster to join (\"auto\", \"ray://HOST:10001\", "
                                      "HOST:6379; default: start Ray on this machine)")
    sw.add_argument("--workers", type=int, metavar="N",
                    help="stacks side by side (default: one per core; with ray, one per CPU of the cluster)")
    sw.add_argument("--results-only", action="store_true", help="keep only each point's results.json, not its logs")
    sw.add_argument("--dry-run", action="store_true", help="check the spec and list the points, fly nothing")
    sw.add_argument("--quiet", action="store_true", help="no line per point")
    sw.add_argument("--no-figures", action="store_true", help="skip the maps (ground.figures.sweep_figures)")
    _stack_args(sw)

    st = sub.add_parser("sweep-table", help="write a sweep file's [table] columns of a results.csv into its page's "
                                            "block (docs/sweeps.md)")
    st.add_argument("spec", type=Path, help="the sweep file, with a [table] (page, block, columns, labels)")
    st.add_argument("results", type=Path, help="the sweep's results.csv, or the copy a study keeps in docs/")

    sub.add_parser("warm-up", help="compile every kernel of the plant, the FC and the ground once (numba's cache), "
                                   "so that the first flights do not (make setup runs it)")

    cmp_ = sub.add_parser("compare", help="do two sets of runs give the same results? (crashes, crash times, metrics)")
    cmp_.add_argument("before", type=Path, help="a run directory or a parent of several (a demo, a sweep)")
    cmp_.add_argument("after", type=Path, help="the runs at the same paths to compare with")
    cmp_.add_argument("--rel", type=float, default=0.01, help="relative tolerance of continuous metrics (default %(default)s)")
    cmp_.add_argument("--step", type=float, default=0.002,
                      help="crash-time tolerance in s: one control step (default %(default)s)")
    cmp_.add_argument("--verbose", action="store_true", help="also list the metrics that differ within the tolerance")

    demo = sub.add_parser("demo", help="the paper's Scenarios 1-3 and §4.4 with every controller; table and figures")
    demo.add_argument("--log-dir", type=Path, default=Path("logs"))
    demo.add_argument("--duration", type=float, help="shorten every run (simulated s; default: the paper's 30 s)")
    demo.add_argument("--baselines", action="store_true",
                      help="also fly each scenario's baselines (INDI, PX4 cascade; docs/controllers.md)")
    _stack_args(demo)
    _batch_args(demo)
    return p


def _stack_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log-profile", default="default", choices=("default", "full"),
                   help="what the logs hold at which rate (docs/logs.md; default %(default)s)")
    p.add_argument("--spin", type=float, metavar="SECONDS",
                   help="plant and FC busy-poll this long for each other before sleeping (0: they sleep). "
                        "Default: 0.002 when every stack's plant and FC can have a core each, else 0 "
                        "(docs/benchmarks.md)")
    p.add_argument("--no-fast-steps", action="store_true",
                   help="run every step through the library paths instead of the compiled steady steps "
                        "(the same results, slower)")
    p.add_argument("--fresh-processes", action="store_true",
                   help="start every plant and FC as a fresh interpreter, instead of forking it from a starter "
                        "that has loaded them once (the default when a stack flies more than one flight: "
                        "ground/warm_start.py; the same results)")


def _batch_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--jobs", type=int, metavar="N",
                   help="fly N runs side by side, each its own plant and FC (default: one per core, at most one "
                        "per run; docs/benchmarks.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or lines")


def _link_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen-port", type=int, help="UDP port the FC sends to (its GCS link; default 14550, or any "
                                                   "free port with --fc)")
    p.add_argument("--fc", metavar="HOST:PORT",
                   help="the FC's GCS port, spoken to first (as QGC's manual UDP link does); default: wait until the "
                        "FC sends to --listen-port")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the FC (default %(default)s)")
    p.add_argument("--signing-key-file", type=Path, metavar="FILE",
                   help="sign with the key of the passphrase in FILE (an FC started with the same "
                        "--signing-key-file; docs/security.md)")


class CliError(Exception):
    pass


def _interrupt_on_sigterm() -> None:
    """SIGTERM (a job scheduler, `kill`) stops the ground like Ctrl-C: the flights in the air are
    cancelled and their plant and FC processes stopped, so none is left running."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    _interrupt_on_sigterm()
    try:
        return {"fly": _fly, "fault": _fault, "mission": _mission, "scenario": _scenario, "report": _report, "compare": _compare, "sweep": _sweep,
                "sweep-table": _sweep_table, "warm-up": _warm_up,
                "demo": _demo}[args.command](args)
    except CliError as exc:
        print(f"ground: {exc}", file=sys.stderr)
        return 2
    except TimeoutError as exc:  # (an OSError: caught first) the FC or a run did not answer
        print(f"ground: {exc}", file=sys.stderr)
        return 1
    except (ValueError, OSError) as exc:
        print(f"ground: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


# ---------------------------------------------------------------------------- fly / fault
def _connect(args):
    from ground.link import GroundLink, LinkTimeout
    from sitl_common.mavlink_io import parse_hostport
    from sitl_common.signing import SigningError, read_key_file

    try:
        key = read_key_file(args.signing_key_file) if args.signing_key_file is not None else None
        fc_address = parse_hostport(args.fc) if args.fc else None
    except SigningError as exc:
        raise CliError(str(exc))
    except ValueError as exc:
        raise CliError(f"--fc: {exc}")
    try:
        listen_port = args.listen_port if args.listen_port is not None else (0 if fc_address else 14550)
        link = GroundLink(listen_port=listen_port, fc_address=fc_address, signing_key=key)
    except OSError as exc:
        raise CliError(f"cannot listen on UDP {listen_port}: {exc.strerror} (is a ground station already using it?)")
    try:
        link.connect(args.timeout)
    except LinkTimeout:
        port = link.port  # (the one bound: --listen-port 0 lets the OS choose)
        link.close()
        raise TimeoutError(f"no flight controller heard on UDP {port} within {args.timeout:g} s "
                           "(start one: python -m fc --plant 127.0.0.1:4560)")
    return link


def _mission(args) -> int:
    """Check the plan (before anything is sent), connect, check it against the vehicle, upload
    fence, rally points and mission, then arm and fly it in Mission mode until it has ended
    (landed and disarmed, or holding after its last item)."""
    from ground.plan import PlanError, check_against_vehicle, load_plan, upload
    from fc.vehicle import mission_items as mi
    from sitl_common.mavlink_io import mavlink

    try:
        plan = load_plan(args.plan)
    except PlanError as exc:
        raise CliError(f"plan refused, nothing uploaded: {exc}") from None
    print(f"{args.plan}: {len(plan.mission)} mission items, {len(plan.fence)} fence items, "
          f"{len(plan.rally)} rally points")
    link = _connect(args)
    try:
        home = link.wait_for("HOME_POSITION", args.timeout, keep=True,
                             what="HOME_POSITION (the vehicle needs a global position)")
        limits = [float(link.param_read(name).param_value) for name in ("GF_MAX_HOR_DIST", "GF_MAX_VER_DIST")]
        try:
            check_against_vehicle(plan, (home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3), *limits,
                                  max_home_offset_m=args.max_home_offset)
        except PlanError as exc:
            raise CliError(f"plan refused, nothing uploaded: {exc}") from None
        for mission_type, items in ((mi.FENCE, plan.fence), (mi.RALLY, plan.rally), (mi.MISSION, plan.mission)):
            upload(link, items, mission_type)
        print("uploaded")
        if args.upload_only or not plan.mission:
            return 0
        state = link.wait_for("EXTENDED_SYS_STATE", args.timeout, keep=True)
        on_ground = state.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        cursor = link.mark()
        _check(link.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 4), "Mission mode")
        if on_ground:
            _check(link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), "arming")
        print("flying the mission")
        return _follow_mission(link, cursor, len(plan.mission), args.flight_timeout)
    except PlanError as exc:
        raise CliError(str(exc)) from None
    finally:
        link.close()


def _follow_mission(link, cursor: int, total: int, timeout_s: float) -> int:
    """Print MISSION_ITEM_REACHED as it comes; done when the vehicle disarmed after the mission,
    or holds after its last item."""
    from sitl_common.mavlink_io import mavlink

    deadline = time.monotonic() + timeout_s
    reached: set[int] = set()
    while time.monotonic() < deadline:
        for msg in link.messages("MISSION_ITEM_REACHED", since=cursor):
            if msg.seq not in reached:
                reached.add(msg.seq)
                print(f"item {msg.seq + 1}/{total} reached (t = {link.fc_time_ms / 1000:.1f} s)", flush=True)
        beat = link.latest("HEARTBEAT")
        current = link.latest("MISSION_CURRENT")
        complete = current is not None and current.mission_state == mavlink.MISSION_STATE_COMPLETE
        if complete and beat is not None and not beat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            print("mission complete: landed and disarmed")
            return 0
        if complete and beat is not None and beat.custom_mode == (4 << 16 | 3 << 24):
            print("mission complete: holding after the last item")
            return 0
        link.poll(0.1)
    raise TimeoutError(f"the mission did not end within {timeout_s:g} s ({len(reached)} of {total} items reached)")


def _fault(args) -> int:
    from sitl_common.mavlink_io import mavlink
    from sitl_common.sim_protocol import SIM_CMD_ROTOR_EFFECTIVENESS

    if not 0 <= args.rotor <= 4:
        raise CliError(f"rotor must be 1..4 (0 = all), got {args.rotor}")
    mu = 1.0 if args.clear else (0.0 if args.effectiveness is None else args.effectiveness)
    if not (math.isfinite(mu) and 0.0 <= mu <= 1.0):
        raise CliError(f"effectiveness must be in [0, 1], got {mu:g}")
    if args.at is not None and not (math.isfinite(args.at) and args.at >= 0):
        raise CliError("--at must be a simulated time ≥ 0 s")
    link = _connect(args)
    try:
        ack = _command(link, SIM_CMD_ROTOR_EFFECTIVENESS, args.rotor, mu, args.at or 0.0)
    finally:
        link.close()
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise CliError(f"refused (MAV_RESULT {ack.result})")
    which = "all rotors" if args.rotor == 0 else f"rotor {args.rotor}"
    print(f"{which}: effectiveness {mu:g} from t = {ack.result_param2 / 1000:.3f} s")
    return 0


def _trajectory_from_args(args):
    from ground.trajectories import make_trajectory

    if args.trajectory == "waypoints":
        if not args.waypoints:
            raise CliError('--trajectory waypoints needs --waypoints "t,n,e,d,yaw; ..."')
        try:
            points = [[float(x) for x in p.split(",")] for p in args.waypoints.split(";") if p.strip()]
        except ValueError:
            raise CliError(f"cannot read --waypoints {args.waypoints!r}") from None
        return make_trajectory("waypoints", points=points)
    if args.trajectory == "csv":
        if not args.csv:
            raise CliError("--trajectory csv needs --csv FILE")
        return make_trajectory("csv", path=args.csv)
    return make_trajectory(args.trajectory)


# Commands are re-sent every half second, ten times (MAVSDK re-sends after 0.5 s too): on a link
# that loses 30 % of the datagrams each way a try fails with probability 1 − 0.7² ≈ 0.51, ten
# in a row with 0.1 %. A re-send is marked as one (confirmation > 0), so the FC does not execute
# a command twice whose ACK was lost (docs/security.md, "Lossy links").
COMMAND_TIMEOUT_S = 5.0
COMMAND_TRIES = 10
# Setpoints streamed before Offboard is asked for (PX4 refuses Offboard without a stream).
OFFBOARD_PRESTREAM_S = 0.5


def _command(link, command: int, *params: float, while_waiting=None):
    return link.command(command, *params, timeout_s=COMMAND_TIMEOUT_S, retries=COMMAND_TRIES,
                        while_waiting=while_waiting)


def _fly(args) -> int:
    from ground.session import setpoint_message
    from sitl_common.mavlink_io import mavlink

    trajectory = _trajectory_from_args(args)
    duration = args.duration or trajectory.duration_s
    if not (math.isfinite(args.rate) and 1.0 <= args.rate <= 500.0):
        raise CliError("--rate must be between 1 and 500 setpoints per second")
    link = _connect(args)
    try:
        _command(link, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / args.rate)
        state = link.wait_for("EXTENDED_SYS_STATE", 5.0, keep=True)
        if state.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            print(f"taking off to {args.takeoff_alt:g} m")
            _check(_command(link, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan), "takeoff")
            _check(_command(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), "arming")
            _wait_height(link, args.takeoff_alt * 0.8, 60.0)
        else:
            _check(_command(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196), "arming")
        # The setpoint stream, from tau = 0 (the trajectory's start) until Offboard is on: PX4
        # needs setpoints streaming before Offboard is accepted, and they must not pause while
        # the mode command is re-sent.
        period = 1.0 / args.rate
        started = {"t0": None, "next": 0.0}

        def stream() -> None:
            now = time.monotonic()
            if now >= started["next"]:
                started["next"] = now + period
                tau = 0.0 if started["t0"] is None else max(0.0, link.fc_time_us / 1e6 - started["t0"])
                link.send(setpoint_message(link.fc_time_us / 1e6, trajectory.sample(tau)))

        prestream_end = time.monotonic() + OFFBOARD_PRESTREAM_S
        while time.monotonic() < prestream_end:
            stream()
            link.poll(0.01)
        _check(_command(link, mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, while_waiting=stream), "offboard")
        t0 = started["t0"] = link.fc_time_us / 1e6
        print(f"offboard: flying {args.trajectory} for {duration:g} s")
        last_print = -1.0
        while True:
            link.poll(0.01)
            tau = link.fc_time_us / 1e6 - t0
            if tau >= duration:
                break
            stream()
            if tau - last_print >= 1.0:
                last_print = tau
                pos = link.latest("LOCAL_POSITION_NED")
                if pos is not None:
                    err = math.dist((pos.x, pos.y, pos.z), trajectory.sample(tau).position_ned_m)
                    print(f"t = {link.fc_time_us / 1e6:7.2f} s  |e_p| = {err:6.3f} m", flush=True)
        mode = (mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) if args.land else (
            mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        # (streamed until the FC has taken the new mode: a pause first would be an offboard loss)
        _check(_command(link, *mode, while_waiting=stream), "land" if args.land else "hold")
        if args.land:
            print("landing")
            _wait_disarmed(link, 120.0)
            print("done: landed and disarmed")
        else:
            print("done: holding")
        return 0
    finally:
        link.close()


def _wait_disarmed(link, timeout_s: float) -> None:
    """Until a heartbeat says disarmed (the FC's auto-disarm after landing, COM_DISARM_LAND)."""
    from sitl_common.mavlink_io import mavlink
    from sitl_common.sim_protocol import FC_COMPONENT_ID

    link.wait_for("HEARTBEAT", timeout_s, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                  since=link.mark(), component=FC_COMPONENT_ID, what="a disarmed heartbeat after landing")


def _check(ack, what: str) -> None:
    from sitl_common.mavlink_io import mavlink

    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise CliError(f"the FC refused {what} (MAV_RESULT {ack.result})")


def _wait_height(link, height_m: float, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        pos = link.wait_for("LOCAL_POSITION_NED", timeout_s)
        if -pos.z >= height_m:
            return
    raise TimeoutError("takeoff did not reach its height")


# ---------------------------------------------------------------------------- scenarios
def _controllers(scenario, choice: str, baselines: bool = False) -> list[str]:
    """`all`: the scenario's controllers (and its baselines with `baselines`, as `ground demo
    --baselines`: a plain `ground scenario` flies what the paper flew); else one controller (a
    built-in name or module:Class)."""
    from ground.scenario import check_controller

    if choice == "all":
        return list(dict.fromkeys((*scenario.controllers, *(scenario.baselines if baselines else ()))))
    try:
        return [check_controller(choice)]
    except ValueError as exc:
        raise CliError(f"{exc}, or all") from None


def _params(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise CliError(f"--param expects NAME=VALUE, got {item!r}") from None
        if not sep:
            raise CliError(f"--param expects NAME=VALUE, got {item!r}")
    return out


def _fly_batch(flights, args, figures: bool, comparisons=(), quiet: bool | None = None,
               live_url: str | None = None) -> list:
    """Fly a batch (ground.batch) with the command's stack options, a progress board unless
    quiet; raises CliError naming the failed runs after the others have finished. With
    `live_url` (a live view served there) the flights fly one at a time."""
    import dataclasses
    import time

    from ground.batch import fly_batch
    from ground.progress import ProgressBoard

    quiet = args.quiet if quiet is None else quiet
    board = None if quiet else ProgressBoard()
    wall0 = time.monotonic()
    jobs = 1 if live_url is not None else _jobs(args, len(flights))
    options = dataclasses.replace(_options(args, jobs, len(flights)), live_url=live_url)
    outcomes = fly_batch(flights, jobs=jobs, figures=figures, comparisons=tuple(comparisons),
                         options=options, board=board)
    wall = time.monotonic() - wall0
    if not quiet and len(flights) > 1:
        print(f"{len(flights)} flights in {wall:.1f} s with {jobs} at a time "
              f"({60.0 * len(flights) / wall:.1f} flights per minute)", flush=True)
    failed = [o for o in outcomes if o.error is not None]
    if failed:
        raise CliError("; ".join(f"{o.flight.label} failed ({o.error}); see {o.flight.run_dir}" for o in failed))
    return outcomes


def _scenario(args) -> int:
    from ground.batch import Comparison, Flight
    from ground.report import table
    from ground.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.duration is not None and not (math.isfinite(args.duration) and 0 < args.duration <= scenario.duration_s):
        raise CliError(f"--duration must be in (0, {scenario.duration_s:g}] s")
    params = _params(args.param)
    _options(args), _jobs(args)  # (bad options are refused before anything starts)
    if args.search_gains:
        return _search_gains(scenario, args, params)
    base = args.log_dir / (args.run_name or f"{scenario.name}-{_stamp()}")
    from fc.controllers.registry import run_name

    flights = [Flight(scenario, controller, base / run_name(controller), args.duration, params)
               for controller in _controllers(scenario, args.controller, args.baselines)]
    comparisons = [Comparison(tuple(f.run_dir for f in flights), base)] if len(flights) > 1 else []
    hub = None
    if args.live is not None:
        from sitl_common.live import LiveHub, parse_live_url

        if args.jobs is not None and args.jobs > 1:
            raise CliError("--live flies one flight at a time: drop --jobs")
        host, port = parse_live_url(args.live)
        hub = LiveHub(host, port)  # OSError (port in use) → exit code 2 with the reason
        print(f"live view: open {hub.url} in Foxglove (docs/foxglove.md)", flush=True)
    try:
        outcomes = _fly_batch(flights, args, not args.no_figures, comparisons,
                              live_url=hub.url if hub is not None else None)
    finally:
        if hub is not None:
            hub.close()
    print()
    print(table([o.results for o in outcomes], markdown=False))
    return 0


def _options(args, jobs: int = 1, flights: int = 1):
    """The stack options of `jobs` stacks side by side flying `flights` (the busy-poll default
    depends on the first; a warm start pays when a stack flies more than one flight)."""
    from ground.batch import default_spin_s
    from ground.processes import StackOptions

    spin = default_spin_s(jobs) if args.spin is None else args.spin
    if not (math.isfinite(spin) and 0.0 <= spin < 0.02):
        raise CliError("--spin must be in [0, 0.02) s")
    return StackOptions(log_profile=args.log_profile, spin_s=spin, fast_steps=not args.no_fast_steps,
                        warm_start=flights > jobs and not args.fresh_processes)


def _jobs(args, flights: int = 1) -> int:
    from ground.batch import default_jobs

    jobs = default_jobs(flights) if args.jobs is None else args.jobs
    if jobs < 1:
        raise CliError("--jobs must be ≥ 1")
    return jobs


def _search_gains(scenario, args, params) -> int:
    """§4.4: the lowest c1 (inner K1 multiplier) keeping NTSMC alive for each c2 of a grid: a
    bisection sweep (ground.sweep) on a log scale, c1 ∈ [1, 32] to a ratio of 1.15."""
    from ground.sweep import Bisection, SweepProgress, SweepSpec, plan_points, run_sweep

    base = args.log_dir / (args.run_name or f"{scenario.name}-gain-search-{_stamp()}")
    try:
        grid = [float(x) for x in args.c2.split(",") if x.strip()]
    except ValueError:
        raise CliError(f"--c2 expects numbers separated by commas, got {args.c2!r}") from None
    if not grid or not all(math.isfinite(c) and c > 0 for c in grid):
        raise CliError("--c2 values must be positive")
    spec = SweepSpec(base=scenario.source, duration_s=args.duration,
                     axes={"controller": ("ntsmc",), **{f"param.{k}": (v,) for k, v in params.items()},
                           "param.RO_K2_MULT": tuple(grid)},
                     bisect=Bisection("param.RO_K1_MULT", 1.0, 32.0, 0.15, scale="log"))
    points = plan_points(spec)
    workers = _jobs(args, len(grid))
    progress = None if args.quiet else SweepProgress(len(points), out=lambda line: print(line, flush=True))
    result = run_sweep(spec, base, workers=workers, options=_options(args, workers, len(points)),
                       report=progress, planned=None if progress is None else progress.add)
    found = []
    for line in result.boundaries:
        c2 = line["param.RO_K2_MULT"]
        c1 = line["last_survived"] if line["note"] != "crashes at both ends" else None
        if line["note"] == "survives at both ends":
            c1 = 1.0
        found.append({"c2": c2, "c1_min": c1, "dies_at_c1": line["first_crashed"], "note": line["note"]})
        shown = "no c1 ≤ 32 survives" if c1 is None else f"lowest surviving c1 ≈ {c1:.2f}"
        print(f"  c2 = {c2:g}: {shown}" + (f" (dies at {line['first_crashed']:.2f})" if line["first_crashed"] else ""))
    (base / "gain_search.json").write_text(json.dumps({"scenario": scenario.name, "paper": {"c1": 12, "c2": 20},
                                                        "results": found}, indent=2))
    print(f"written {base / 'gain_search.json'} (every run: {base / 'results.csv'})")
    return 0


def _warm_up(args) -> int:
    """One 0.1 s flight of Scenario 1 and its metrics, in a scratch directory: every kernel the
    processes use is compiled into numba's cache (__pycache__), one process at a time; then the
    baselines' Python classes (fc/controllers/compiled.py)."""
    import tempfile

    from ground.metrics import write_results
    from ground.processes import StackOptions
    from ground.runner import run_scenario
    from ground.scenario import load_scenario

    wall0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="ground-warm-up-") as tmp:
        scenario = load_scenario("scenario1")
        # Compiling is progress, not a hang (a process that fails is reported at once): on a
        # loaded machine it takes longer than a flight's usual wait for the processes.
        run_scenario(scenario, "intsmc", Path(tmp) / "run", duration_s=0.1,
                     options=StackOptions(ready_timeout_s=3600.0))
        write_results(Path(tmp) / "run", scenario.paper)
    from fc.controllers import compiled
    from sitl_common.airframe import BEBOP2

    compiled.warm_up(BEBOP2, 0.002, library=True)  # (the baselines' Python classes, for in-process use)
    print(f"kernels compiled and cached in {time.monotonic() - wall0:.1f} s")
    return 0


def _sweep(args) -> int:
    import dataclasses

    from ground.batch import default_jobs
    from ground.sweep import SweepProgress, load_spec, plan_points, run_sweep

    if args.backend == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise CliError("--backend ray needs Ray: pip install '.[cluster]'")
    elif args.address is not None:
        raise CliError("--address is for --backend ray")
    if not args.spec.exists():
        raise CliError(f"no sweep file {args.spec}")
    spec = load_spec(args.spec)
    if args.results_only:
        spec = dataclasses.replace(spec, keep_logs=False)
    points = plan_points(spec)  # every point checked before anything flies
    if args.workers is not None and args.workers < 1:
        raise CliError("--workers must be ≥ 1")
    if args.dry_run:
        for p in points:
            print(f"{p.key}  " + ", ".join(f"{a} = {v!r}" for a, v in p.values) + f"  ({p.controller})")
        extra = " (a bisection adds rounds after these)" if spec.bisect is not None else ""
        print(f"{len(points)} points{extra}")
        return 0
    backend = None
    if args.backend == "ray":
        from ground.ray_backend import RayBackend

        backend = RayBackend(args.address, num_cpus=args.workers)
        workers = backend.slots if args.workers is None else args.workers
        if args.address is not None and args.spin is None:
            args.spin = 0.0  # (this machine's cores say nothing of the nodes': sleep unless told)
        options = _options(args, workers, len(points))
    else:
        workers = default_jobs(len(points)) if args.workers is None else args.workers
        options = _options(args, workers, len(points))
    progress = None if args.quiet else SweepProgress(len(points), out=lambda line: print(line, flush=True))
    try:
        result = run_sweep(spec, args.out, workers=workers, options=options, report=progress,
                           planned=None if progress is None else progress.add,
                           **({} if backend is None else {"backend": backend}))
    finally:
        if backend is not None:
            backend.close()
    failed = sum(r.status != "ok" for r in result.rows)
    if not args.no_figures:
        from ground.figures import sweep_figures

        for path in sweep_figures(args.out):
            print(f"figure: {path}")
    print(f"{len(result.rows)} points, {failed} failed: {args.out / 'results.csv'}"
          + (f", {args.out / 'boundary.csv'}" if result.boundaries else ""))
    return 1 if failed else 0


def _sweep_table(args) -> int:
    from ground.report import sweep_table

    for path in (args.spec, args.results):
        if not path.is_file():
            raise CliError(f"no such file: {path}")
    print(f"wrote {sweep_table(args.spec, args.results)}")
    return 0


def _compare(args) -> int:
    from ground.compare import compare_dirs

    for path in (args.before, args.after):
        if not path.is_dir():
            raise CliError(f"{path} is not a directory")
    if not (math.isfinite(args.rel) and args.rel >= 0 and math.isfinite(args.step) and args.step >= 0):
        raise CliError("--rel and --step must be finite and ≥ 0")
    return 1 if compare_dirs(args.before, args.after, args.step, args.rel, args.verbose) else 0


def _report(args) -> int:
    from ground.metrics import write_results
    from ground.report import table
    from ground.scenario import load_scenario

    if not args.run.exists():
        raise CliError(f"no such run directory: {args.run}")
    dirs = [args.run] if (args.run / "run.json").exists() else sorted(p.parent for p in args.run.rglob("run.json"))
    if not dirs:
        raise CliError(f"{args.run}: no run.json found (not a run directory)")
    results = []
    for run_dir in dirs:
        info = json.loads((run_dir / "run.json").read_text())
        paper = {}
        try:
            paper = load_scenario(info.get("source") or info["scenario"]).paper
        except Exception:
            pass
        results.append(write_results(run_dir, paper))
        if not args.no_figures:
            from ground.figures import figure_set

            figure_set(run_dir)
    print(table(results, markdown=False))
    return 0


def _demo(args) -> int:
    from ground.batch import Comparison, Flight
    from ground.report import table
    from ground.scenario import load_scenario

    _options(args), _jobs(args)
    base = args.log_dir / f"demo-{_stamp()}"
    flights, comparisons = [], []
    for name, partner in SCENARIOS_DEMO:
        scenario = load_scenario(name)
        if args.duration is not None and not (math.isfinite(args.duration) and 0 < args.duration <= scenario.duration_s):
            raise CliError(f"--duration must be in (0, {scenario.duration_s:g}] s")
        dirs = []
        for controller in (*scenario.controllers, *(scenario.baselines if args.baselines else ())):
            if base / name / controller in dirs:
                continue
            flights.append(Flight(scenario, controller, base / name / controller, args.duration))
            dirs.append(flights[-1].run_dir)
        if partner is not None:
            dirs.append(base / partner[0] / partner[1])
        if len(dirs) > 1:
            comparisons.append(Comparison(tuple(dirs), base / name))
    outcomes = _fly_batch(flights, args, True, comparisons)
    results = [o.results for o in outcomes]
    text = table(results, markdown=False)
    (base / "results.md").write_text(table(results, markdown=True) + "\n")
    print()
    print(text)
    print(f"\nlogs, results.json and figures: {base}")
    return 0


def _stamp() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")


if __name__ == "__main__":
    sys.exit(main())
