"""The flight controller process: links, estimator, commander, cascade, telemetry, log.

One thread, one `select` loop over three UDP sockets (plant, GCS, API). A plant step is
processed when its HIL_SENSOR arrives (lockstep: the plant waits for our answer); GCS and API
traffic is handled whenever it arrives, so commands get their COMMAND_ACK within milliseconds
of wall time even while a scripted session holds the clock. The FC's clock is the plant's
`time_usec`; every timed behaviour (telemetry rates, failsafes, auto-disarm) uses it, so a
lockstep run is deterministic.

The control loop comes first (docs/security.md): in each iteration the plant's socket is
served before the GCS and API links and again after each of them; each of those reads within
its budget (fc/links/udp_link.py: datagrams and time per iteration, datagrams per second),
and what exceeds the rate is dropped unread and counted. Datagrams on the plant socket from
anyone but the plant are dropped unread and counted; a realtime FC that fell behind answers the
newest sensors (`_drain_plant`). STATUSTEXTs of refusals and warnings are rate-limited
per reason (sitl_common/rate_limit.py); COMMAND_ACKs never are.
"""

from __future__ import annotations

import gc
import json
import math
import selectors
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fc.controllers.guard import GuardedController, self_check
from fc.controllers.interface import ControllerSetup
from fc.controllers.registry import builtin_classes, parameter_table, resolve
from fc.estimation.estimator import Estimator
from fc.links.param_protocol import ParamProtocol
from fc.links.plant_link import PlantLink
from fc.links.routing import RoutedCommand, RoutedCommands
from fc.links.udp_link import Link, LinkConfig, MavlinkPort
from fc import fast_step as fc_fast
from fc.log import OUTPUT_CODES, SIGNALS, FcLog, message_fields
from fc.params.store import ParameterStore
from fc.quadrotor.cascade import DIAGNOSTICS, Cascade
from fc.state import Estimate, Reference
from fc.vehicle.sensor_checks import RawSlots
from fc.vehicle.telemetry import TELEMETRY_COMMANDS
from fc.vehicle.vehicle import Vehicle, commander_config
from sitl_common.airframe import BEBOP2, Airframe
from sitl_common.config_io import to_dict
from sitl_common.mavlink_io import LOOPBACK, mavlink, parse_datagram, statustext_messages
from sitl_common.rate_limit import LeadingClock, NoticeLimiter
from sitl_common.records import Bus
from sitl_common.signing import SigningError, SigningPolicy, SigningStore, is_signing_off, read_key_file, sign_frame
from sitl_common.sim_protocol import (FC_CMD_SCRIPT_HOLD, FC_COMPONENT_ID, HIL_SENSOR, ODOMETRY, PLANT_COMMANDS,
                                     PLANT_COMPONENT_ID, SYSTEM_ID)

WALL_HEARTBEAT_S = 1.0  # heartbeats keep flowing in wall time while the clock is held
# Busy-polling: at most this many steps run back to back before the GCS sockets are served
# (about a millisecond of wall time at full speed).
SPIN_STEPS = 16
# At most this many datagrams read from the plant socket per loop iteration (the plant sends
# one per step; more means someone else floods the socket, and the GCS links get their turn).
PLANT_READS = 256
# Notices of these levels are rate-limited (refusals and warnings are what traffic can trigger
# at will); info (state changes) and critical (failsafes) always go out.
LIMITED_LEVELS = frozenset(("notice", "warning", "error"))
# The plant is reported lost after this much wall time without a datagram from it: a realtime
# plant sends every 2 ms, a lockstep one re-sends an unanswered step every 20 ms (clock.
# resend_after_s), so only a plant that stopped (killed, suspended) or a machine that did not
# run it for that long stays this silent (the latter is reported and forgotten when it sends).
PLANT_SILENCE_S = 0.5
# A retransmitted command (same link, sender, command and parameters) within this wall time of
# the one executed is answered with the same ACK and not executed again (`_repeated_command`).
REPEAT_WINDOW_S = 3.0
MAX_REMEMBERED_COMMANDS = 64
# Commands that only ask (a message, an interval): answered afresh each time they come.
_QUERY_COMMANDS = TELEMETRY_COMMANDS
_HIL_SENSOR_ID = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
_SEVERITY = {"debug": 7, "info": 6, "notice": 5, "warning": 4, "error": 3, "critical": 2}


def _sensors(data: bytes) -> bool:
    """Whether a plant datagram starts with a HIL_SENSOR (a step's sensors; MAVLink 2: magic
    0xFD, message id in bytes 7-9)."""
    return len(data) > 10 and data[0] == 0xFD and data[7] | data[8] << 8 | data[9] << 16 == _HIL_SENSOR_ID


def _sensor_time_us(data: bytes) -> int | None:
    """time_usec of the HIL_SENSOR a plant datagram starts with (the first field on the wire,
    after MAVLink 2's 10-byte header; a payload's trailing zeros may be cut), else None."""
    if not _sensors(data):
        return None
    return int.from_bytes(data[10:18].ljust(8, b"\0"), "little")


def _command_values(msg) -> tuple:
    """A command's fields but its confirmation counter, NaN made comparable."""
    values = (getattr(msg, name) for name in msg.get_fieldnames() if name != "confirmation")
    return tuple("nan" if isinstance(v, float) and v != v else v for v in values)


def warm_up(config: FcConfig) -> None:
    """Load every per-step kernel (numba cache, or compile after a change) before the first
    step, explicitly, once per process: the frame codecs, the estimator, the reference
    generators, both laws and both allocations of the cascade, the baselines, the log records."""
    from fc.controllers import compiled
    from fc.estimation import estimator
    from fc.links import plant_link
    from fc.quadrotor import cascade
    from fc.vehicle import offboard_follow, reference
    from sitl_common import mcap_log

    plant_link.warm_up()
    mcap_log.warm_up()
    estimator.warm_up()
    reference.warm_up()
    offboard_follow.warm_up()
    cascade.warm_up(config.airframe, config.control_period_s)
    compiled.warm_up(config.airframe, config.control_period_s)
    SIGNALS.pack(np.zeros(SIGNALS.slots))


@dataclass(frozen=True)
class FcConfig:
    plant_address: tuple[str, int] = (LOOPBACK, 4560)
    # If set, the plant's port is read from this file once it appears (the address's host kept).
    plant_port_file: Path | None = None
    gcs: LinkConfig = field(default_factory=lambda: LinkConfig("gcs", 18570, 14550))
    api: LinkConfig = field(default_factory=lambda: LinkConfig("api", 14580, 14540))
    # A built-in name (intsmc, ntsmc, vhg-ntsmc, indi, pid) or module:Class (fc/controllers/registry.py).
    controller: str = "intsmc"
    airframe: Airframe = BEBOP2
    control_period_s: float = 0.002
    log_path: Path | None = None
    quiet: bool = False
    param_overrides: tuple[tuple[str, float], ...] = ()
    # Start with the clock held before step 0 (a scripted session): the FC reads the plant's
    # first sensors but answers nothing until a ground script moves the horizon.
    hold_at_start: bool = False
    log_profile: str = "default"  # fc.log.PROFILES
    # Busy-poll the plant socket this long after answering a step before blocking in select
    # (saves the scheduler's wake-up latency at the price of a busy core; docs/benchmarks.md).
    spin_s: float = 0.0
    # Take the steady control step in one compiled call (fc/fast_step.py; the same results,
    # tests/test_fast_paths.py); False runs every step through Python.
    fast_step: bool = True
    # MAVLink 2 signing on the ground links (docs/security.md): the key is the SHA-256 of the
    # passphrase in this file; None: off until a SETUP_SIGNING sets a key.
    signing_key_file: Path | None = None
    # Where the signing streams' timestamps (and a key set by SETUP_SIGNING) are kept between
    # runs; default with a key file: next to it (signing_store_path), without one: nowhere.
    signing_store: Path | None = None
    # Stream the log's channels to Foxglove (sitl_common.live: serve at this ws:// URL, or join
    # the process serving it); None: no live view.
    live_url: str | None = None


def signing_store_path(config: FcConfig) -> Path | None:
    """The signing store of a configuration (FcConfig.signing_store)."""
    if config.signing_store is not None:
        return config.signing_store
    if config.signing_key_file is not None:
        return config.signing_key_file.with_name(config.signing_key_file.name + ".signing-state.json")
    return None


def signing_policy(config: FcConfig) -> SigningPolicy:
    """The FC's signing policy: the key file's key (SigningError if it cannot be read: the FC
    never runs unsigned by accident), the stored streams, the store checked writable."""
    key = read_key_file(config.signing_key_file) if config.signing_key_file is not None else None
    store_path = signing_store_path(config)
    policy = SigningPolicy(key, SigningStore(store_path) if store_path is not None else None)
    policy.restore()
    if policy.store is not None and policy.enabled:
        policy.dirty = True
        policy.save()  # (written now: a store that cannot be written stops the FC at start)
    return policy


class FlightController:
    def __init__(self, config: FcConfig) -> None:
        self.config = config
        warm_up(config)
        # The controller: a built-in one or the user's (ValueError if `controller` names none);
        # every controller's parameters are in the table from the start (param_index is fixed).
        self.choice = resolve(config.controller)
        self.params = ParameterStore(parameter_table(None if self.choice.builtin else self.choice.cls,
                                                     self._controller_switch_refusal))
        self.params.apply_preset(self.choice.preset or "intsmc")
        if self.choice.code != int(self.params.get("FC_CONTROLLER")):
            self.params.set("FC_CONTROLLER", self.choice.code)
        for name, value in config.param_overrides:
            result = self.params.set(name, value)
            if not result.accepted:
                raise ValueError(f"--param {name}={value}: {result.reason}")
        live = None
        if config.live_url is not None:  # the log's channels, live (sitl_common.live; needs the log)
            from sitl_common.live import LiveTap, open_live

            live = LiveTap(open_live(config.live_url, "fc"))
        self.log = FcLog(config.log_path, config.log_profile, live, config.control_period_s) \
            if config.log_path is not None else None
        try:
            self.ports: dict[str, MavlinkPort] = {}
            for link_config in (config.gcs, config.api):
                self.ports[link_config.name] = MavlinkPort(Link(link_config), SYSTEM_ID, FC_COMPONENT_ID)
            self.param_protocols = {name: ParamProtocol(self.params, port.codec) for name, port in self.ports.items()}
            self.guard: GuardedController | None = None
            self.compiled_law = None  # the compiled law that flies when no guard does (`_build_cascade`)
            self._controller_channel: tuple[int, object] | None = None
            # One key and one set of streams for all ground links (a frame replayed from one link
            # onto another is refused too); link ids 0, 1 in the signatures we send.
            self.signing = signing_policy(config)
            for link_id, port in enumerate(self.ports.values()):
                self.signing.attach(port.codec, link_id)
            self.params.on_change.append(self._on_param_change)
            self.vehicle: Vehicle | None = None
            self._start_session()
            self.plant = PlantLink(config.plant_address, self.estimator, SYSTEM_ID, FC_COMPONENT_ID)
            self._attach_sensor_slots()
            self.selector = selectors.DefaultSelector()
            self.selector.register(self.plant.endpoint.sock, selectors.EVENT_READ, "plant")
            for name, port in self.ports.items():
                self.selector.register(port.link.endpoint.sock, selectors.EVENT_READ, name)
            self._plant_port_known = config.plant_port_file is None
            self._last_wall_heartbeat = 0.0
            self._sensors_seen = False
            # The plant's liveness (wall clock): when a datagram of it was last read, whether it is
            # reported lost (docs/security.md, "Killed processes"), and the simulator sessions seen.
            self._plant_heard_s = time.monotonic()
            self._plant_lost = False
            self.sessions = 1
            # The last command executed per (link, sender, command): its parameters and ACK, so that
            # a retransmission is answered without being executed twice (`_repeated_command`).
            self._last_commands: dict[tuple[str, tuple[str, int], int], tuple[tuple, int, list, float]] = {}
            # The compiled control step (fc/fast_step.py); None: every step through Python.
            self._fast: fc_fast.FastStep | None = fc_fast.FastStep(self) if config.fast_step else None
            self._statustext_id = 0
            # Rate limit of notices (one per reason per second, ten per second in all), on FC time
            # or wall time, whichever has run further (sitl_common/rate_limit.py).
            self._notices = NoticeLimiter()
            self._notice_clock = LeadingClock()
            self.steps = 0
            if self._fast is not None:
                fc_fast.warm_up(self)
            if self.guard is not None:
                reason = self._controller_check()
                if reason is not None:
                    self.notify("warning", f"controller {self.guard.name} fails its self-check, arming refused: {reason}")
            if self.log is not None:
                self.log.metadata("fc_config", {"json": json.dumps(to_dict(config), default=str)})
                self.log.metadata("parameters", {k: repr(v) for k, v in self.params.snapshot().items()})
                self.log.metadata("controller", {"spec": config.controller, "class": f"{self.choice.cls.__module__}."
                                                 f"{self.choice.cls.__qualname__}"})
        except BaseException:
            # (a link that cannot bind, a bad key: the log opened above is closed, not left
            # half-written, and the error goes on to the caller)
            if self.log is not None:
                self.log.close()
            raise

    def _start_session(self) -> None:
        """The flight state of one simulator session: the signal bus, estimator, cascade (and
        guarded controller) and vehicle (commander, setpoints, home) as at start-up; what
        outlives a session (parameters, links, telemetry rates the ground stations asked for, the
        mission, the log) is kept. At start, and when a restarted plant's clock begins again
        (`_new_session`)."""
        config = self.config
        # One signal vector for the estimate, the reference, the cascade's diagnostics and the
        # status slots (fc.log.SIGNALS): each owner gets its slice; the log encodes it as it is.
        self.signals = SIGNALS.bus()
        values = self.signals.values
        n_est, n_ref = Estimate.RECORD.slots, Reference.RECORD.slots
        self._diagnostics = values[n_est + n_ref:n_est + n_ref + DIAGNOSTICS.slots]
        self._status_slots = values[SIGNALS.span("status")]
        self.estimator = Estimator(Estimate(values[:n_est]))
        self.guard = None  # (a controller that failed in the last session gets a fresh start)
        self.cascade = self._build_cascade()
        self._cascade_dirty = False
        previous = self.vehicle
        self.vehicle = Vehicle(self.params, self.estimator, math.sqrt(self.cascade.model.hover_rotor_speed_sq_rad2_s2),
                               tuple(self.ports), Reference(values[n_est:n_est + n_ref]))
        self.vehicle.arm_check = self._controller_arm_check
        self.vehicle.attitude_setpoint_refusal = self._attitude_setpoint_refusal
        if getattr(self, "plant", None) is not None:
            self._attach_sensor_slots()
        if previous is not None:
            self.params.on_change.remove(previous._on_param_change)
            self.vehicle.mission = previous.mission
            self.vehicle.schedulers = previous.schedulers
            self.vehicle.restart_telemetry_clock()
        if config.hold_at_start:
            self.vehicle.session_horizon_us = -1
            self.vehicle.commander.reconfigure(
                commander_config(self.params, self.vehicle.hover_rotor_speed_rad_s, scripted=True))
        self.pending_step_us: int | None = None
        self.time_us = 0
        self._telemetry_due_us = 0  # no telemetry is due before this FC time (reset by GCS traffic)
        # Commands forwarded to the plant, awaiting its ACK: those the old plant will never
        # answer are answered FAILED now, not after their timeout.
        if getattr(self, "routed", None) is not None:
            self._answer_routed(self.routed.expired(math.inf), "the plant restarted")
        self.routed = RoutedCommands()

    # ------------------------------------------------------------------ setup
    def _build_cascade(self) -> Cascade:
        """The paper's cascade the parameters describe, and the controller that flies
        (`self.compiled_law`, or `self.guard`): the cascade itself for FC_CONTROLLER 0/1, a baseline's
        compiled step for 2/3 (both run by the compiled steady step, fc/controllers/compiled.py),
        else the user's controller inside its guard, with this cascade (then INTSMC) as its
        fallback (fc/controllers/guard.py)."""
        cascade = Cascade(self.params.to_cascade_config(), self.config.airframe, self.config.control_period_s,
                          diagnostics=self._diagnostics)
        code = int(self.params.get("FC_CONTROLLER"))
        previous = self.guard
        self.compiled_law = cascade
        self._flying_class = None  # (the paper's cascade)
        if code < 2:
            self.guard = None
            return cascade
        cls = self.choice.cls if code == self.choice.code and not self.choice.builtin else builtin_classes()[code]
        self._flying_class = cls
        setup = self._controller_setup(cascade)
        if cls.compiled:  # a built-in baseline: trusted as the paper's laws are (no guard)
            self.guard = None
            self.compiled_law = cls.compiled_step(setup)
            return cascade

        def fallback() -> Cascade:
            cascade.reset()
            return cascade

        guard = GuardedController.build(cls, setup, fallback, self.notify, self._controller_budget_s(),
                                        int(self.params.get("CTRL_OVERRUNS")), self._log_controller)
        if previous is not None and previous.failed and self.vehicle.commander.armed:
            guard.fail_over(previous.failure)  # replaced for the rest of the flight, whatever changed
        self.guard = guard
        return cascade

    def _controller_setup(self, cascade: Cascade) -> ControllerSetup:
        return ControllerSetup(self.config.airframe, self.config.control_period_s, cascade.model,
                               self.params.snapshot(), Bus(DIAGNOSTICS, self._diagnostics))

    def _controller_budget_s(self) -> float:
        return float(self.params.get("CTRL_BUDGET")) * 1e-3

    @property
    def active_controller(self):
        """What the vehicle's control step calls: the compiled law or the guarded controller."""
        return self.compiled_law if self.guard is None else self.guard

    def _controller_switch_refusal(self, value) -> str | None:
        """FC_CONTROLLER's validator: no switch while armed; 4 only with a user controller."""
        vehicle = getattr(self, "vehicle", None)
        if vehicle is not None and vehicle.commander.armed and value != self.params.get("FC_CONTROLLER"):
            return "switching controller while armed is refused"
        return None

    def _controller_check(self) -> str | None:
        """The guarded controller's start-up self-check (None: passed, or a compiled law)."""
        guard = self.guard
        if guard is None:
            return None
        if guard.construction_error is not None:
            return guard.construction_error
        return self_check(type(guard.controller), guard.controller.setup, self.estimator.estimate,
                          self._controller_budget_s())

    def _attach_sensor_slots(self) -> None:
        """Show the vehicle's sensor checks where the plant link's decoder keeps the magnetometer
        and the odometry as received (fc/vehicle/sensor_checks.py)."""
        d = self.plant._decoder
        sensor, odometry = d.bases[0], d.bases[1]  # (plant_link._KINDS: HIL_SENSOR, ODOMETRY first)
        self.vehicle.sensor_checks.raw = RawSlots(
            d.values, sensor + HIL_SENSOR.slot("xmag"), odometry + ODOMETRY.slot("x"), odometry + ODOMETRY.slot("q"),
            odometry + ODOMETRY.slot("vx"), odometry + ODOMETRY.slot("rollspeed"))

    def _controller_arm_check(self) -> str | None:
        """Before arming: a failed controller is given its next flight if it passes the check."""
        if self._cascade_dirty:
            self.cascade = self._build_cascade()
            self._cascade_dirty = False
        guard = self.guard
        if guard is None or self.vehicle.commander.armed:
            return None
        reason = self._controller_check()
        if reason is not None:
            return f"Arming denied: controller {guard.name} fails its self-check: {reason}"
        guard.rearm()
        return None

    def _attitude_setpoint_refusal(self) -> str | None:
        """Why the controller flying cannot take an attitude setpoint (None: it can). The paper's
        cascade takes them (Reference.attitude_mode); another controller says so with
        `attitude_setpoints = True`; a failed one has been replaced by the cascade."""
        cls = self._flying_class
        if cls is None or (self.guard is not None and self.guard.failed) or getattr(cls, "attitude_setpoints", False):
            return None
        return f"controller {cls.name or cls.__name__} takes position setpoints only"

    def _log_controller(self, time_us: int, values: np.ndarray) -> None:
        """A guarded controller's declared diagnostics, on /fc/controller each step it flies."""
        log, guard = self.log, self.guard
        if log is None or guard is None or not values.size:
            return
        record = guard.record
        if self._controller_channel is None or self._controller_channel[1] is not record:
            self._controller_channel = (log.mcap.record_channel("/fc/controller", record), record)
        log.mcap.write_bytes(self._controller_channel[0], time_us * 1000, record.pack(values))

    def _on_param_change(self, name: str, value) -> None:
        if self.log is not None:
            self.log.write(self.log.params, self.time_us, {"name": name, "value": value})
        # Rebuilt at the next step boundary, never in the middle of one.
        self._cascade_dirty = True

    # ------------------------------------------------------------------ reporting
    def notify(self, level: str, text: str, reason: str | None = None) -> None:
        """STATUSTEXT on every GCS link, the FC log, and stderr for warnings. Notices, warnings
        and errors are rate-limited by `reason` (default: the text with its numbers masked):
        one per second, the rest counted and summarised (`_flush_notices`)."""
        if level in LIMITED_LEVELS:
            admitted = self._notices.admit(text, level, self._notice_time(), reason)
            if admitted is None:
                return
            text = admitted
        self._say(level, text)

    def _notice_time(self) -> float:
        """The rate limit's clock [s] (sitl_common.rate_limit.LeadingClock)."""
        return self._notice_clock.now(self.time_us * 1e-6, time.monotonic())

    def _flush_notices(self, everything: bool = False) -> None:
        """The summaries of rate-limited notices that are due ("N similar messages suppressed");
        `everything`: all that are pending (at the end of the run)."""
        for level, text in self._notices.summaries(self._notice_time(), everything):
            self._say(level, text)

    def _limit_texts(self, replies: list) -> list:
        """`replies` without the STATUSTEXTs the rate limit holds back (the parameter protocol's
        refusals: one per reason per second, like `notify`); every other reply is kept."""
        if not any(m.get_type() == "STATUSTEXT" for m in replies):
            return replies
        now = self._notice_time()
        decided: dict[int, bool] = {}  # STATUSTEXT id (chunks of one text share it) → send
        out = []
        for m in replies:
            if m.get_type() != "STATUSTEXT":
                out.append(m)
                continue
            if m.id == 0 or m.id not in decided:
                text = m.text.decode("utf-8", "replace") if isinstance(m.text, bytes) else m.text
                decided[m.id] = self._notices.admit(text, "warning", now) is not None
            if decided[m.id]:
                out.append(m)
        return out

    def _say(self, level: str, text: str) -> None:
        severity = _SEVERITY.get(level, 6)
        if level != "debug":
            self._statustext_id += 1
            for port in self.ports.values():
                port.send(statustext_messages(severity, text, self._statustext_id))
        if self.log is not None:
            self.log.notice(self.time_us, "fatal" if level == "critical" else ("warning" if level == "notice" else level), text)
        if not self.config.quiet or level in ("error", "critical"):
            print(f"[fc {self.time_us / 1e6:9.3f} s] {level}: {text}", file=sys.stderr, flush=True)

    # ------------------------------------------------------------------ main loop
    def run(self, duration_s: float | None = None) -> None:
        # Everything allocated so far (modules, kernels, tables) is permanent: keep the garbage
        # collector's full passes off it, or one every few seconds stalls a step by milliseconds.
        gc.freeze()
        if self._plant_port_known:
            self.plant.hello()
        end_us = None if duration_s is None else round(duration_s * 1e6)
        last_hello = time.monotonic()
        select = self.selector.select
        spin_s = self.config.spin_s
        while end_us is None or self.time_us < end_us:
            if self._waiting_for_port_file():
                time.sleep(0.005)
                continue
            stepped = False
            if spin_s > 0.0 and self.plant.answered_us >= 0 and self.pending_step_us is None:
                # Lockstep: the next plant datagram is due right after our answer.
                stepped = self._spin_for_plant(spin_s)
            ready = select(timeout=0.0 if stepped else 0.02)
            # The plant first, whatever order the selector reports; then each ground link within
            # its budget, the pending step taken before it and the plant served again after it.
            for key, _ in ready:
                if key.data == "plant":
                    self._drain_plant()
                    break
            for key, _ in ready:
                if key.data != "plant":
                    self._try_step()
                    self._drain_gcs(key.data)
                    self._drain_plant()
            now = time.monotonic()
            if self._sensors_seen and not self._plant_lost and now - self._plant_heard_s > PLANT_SILENCE_S:
                self._plant_went_silent(now)
            if (self.plant.answered_us < 0 or self._plant_lost) and now - last_hello > 0.5:
                # The plant may have started after us, or been restarted (on the address the
                # port file now names, if there is one): it waits for a first datagram.
                if self._plant_lost and (port := self._plant_port_from_file()) is not None:
                    self.plant.address = (self.plant.address[0], port)
                self.plant.hello()
                last_hello = now
            self._try_step()
            self._pace_parameters()
            if self.routed:
                self._answer_routed(self.routed.expired(now), "the plant did not answer")
            self._poll_mission_protocol()
            if now - self._last_wall_heartbeat >= WALL_HEARTBEAT_S:
                self._send_all(self.vehicle.heartbeat_messages())
                self._last_wall_heartbeat = now
                self._report_traffic()
                if self._notices.pending:
                    self._flush_notices()
                if self._plant_lost and self.log is not None:
                    # FC time stands still, so the log's flush by log time would wait for the
                    # plant: what was logged meanwhile (notices, commands) goes to the file now.
                    self.log.mcap.flush()

    def _plant_went_silent(self, now: float) -> None:
        """No datagram from the plant for PLANT_SILENCE_S of wall time (it was killed, or is
        stopped): said at once (a warning STATUSTEXT, a heartbeat in MAV_STATE_EMERGENCY armed or CRITICAL),
        the log flushed; the FC keeps serving its ground links and waits for the plant."""
        self._plant_lost = True
        self.vehicle.simulator_lost = True
        # (a warning, not critical: a plant that ended its run before the FC is stopped is the
        # same silence, and the vehicle's own failsafes are what critical texts are for)
        self.notify("warning", f"simulator lost: no data from the plant for {now - self._plant_heard_s:.1f} s "
                               f"(at t = {self.time_us / 1e6:.3f} s); waiting for it", reason="simulator lost")
        self._send_all(self.vehicle.heartbeat_messages())
        if self.log is not None:
            self.log.mcap.flush()

    def _plant_back(self, data: bytes) -> None:
        """The first plant datagram after `_plant_went_silent`: the same session resumed (its
        clock went on), or a new one (a restarted plant, its clock begun again: `_new_session`)."""
        t = _sensor_time_us(data)
        if t is None:
            return  # (an ACK or a text: wait for sensors to tell which)
        self._plant_lost = False
        self.vehicle.simulator_lost = False
        silent_s = time.monotonic() - self._plant_heard_s
        if t < self.plant.answered_us:
            self._new_session(t)
        else:
            self.notify("info", f"simulator back after {silent_s:.1f} s (t = {t / 1e6:.3f} s)")

    def _new_session(self, t_us: int) -> None:
        """A restarted plant: its clock begins again at `t_us`, earlier than the last step we
        answered, so its data is a new session, not stale data. The flight state starts afresh
        (`_start_session`: disarmed, the estimate, home and setpoints empty); parameters, links,
        stream rates, the mission and the log go on. The log's records of the new session carry
        the new plant's times (so they start again near 0): the notice and the `session` record
        in /fc/status mark where."""
        ended_us = self.plant.answered_us
        if self.log is not None:
            self.log.mcap.flush()  # the old session's records in their own chunks
        self._start_session()
        self.plant.estimator = self.estimator
        self.plant.answered_us = -1  # (and so no answer of the old session is re-sent: none matches)
        if self._fast is not None:
            self._fast = fc_fast.FastStep(self)
        self.sessions += 1
        self.time_us = t_us
        if self.log is not None:
            self.log.write(self.log.status, t_us, {"session": self.sessions, "previous_session_ended_us": ended_us})
        self.notify("warning", f"new simulator session {self.sessions}: the plant's clock began again at "
                               f"t = {t_us / 1e6:.3f} s (the last session ended at {ended_us / 1e6:.3f} s); "
                               "vehicle state reset, disarmed", reason="new simulator session")
        self._send_all(self.vehicle.heartbeat_messages())

    def _report_traffic(self) -> None:
        """Once per wall second: what the links dropped and what came from strangers on the
        plant socket since the last report (a notice, rate-limited like every other; the drops
        also in /fc/mavlink/in, whose records are then missing those frames)."""
        for name, port in self.ports.items():
            c = port.link.counters
            new = c.dropped - c.dropped_reported
            if new:
                c.dropped_reported = c.dropped
                self.notify("warning", f"{name} link saturated: {new} datagrams dropped unread (total {c.dropped})",
                            reason=f"{name} link saturated")
                if self.log is not None:
                    self.log.write(self.log.mavlink_in, self.time_us,
                                   {"link": name, "type": "DROPPED", "count": new, "total": c.dropped})
        c = self.signing.counters
        if c.total != c.reported:
            new, c.reported = c.total - c.reported, c.total
            self.notify("warning", f"signing: {new} frames refused (total: {c.unsigned} unsigned, {c.bad_signature} "
                                   f"badly signed, {c.replayed} replayed, {c.stale_stream} from a stale stream)",
                        reason="signing refused")
        plant = self.plant
        new = plant.strangers - plant.strangers_reported
        if new:
            plant.strangers_reported = plant.strangers
            self.notify("warning", f"plant link: {new} datagrams from {plant.last_stranger[0]}:{plant.last_stranger[1]} "
                                   f"and others ignored (only the plant at {plant.address[0]}:{plant.address[1]} is heard)",
                        reason="plant link stranger")

    def _waiting_for_port_file(self) -> bool:
        """True while the plant's port file (FcConfig.plant_port_file) has not appeared."""
        if self._plant_port_known:
            return False
        port = self._plant_port_from_file()
        if port is None:
            return True
        self.plant.address = (self.plant.address[0], port)
        self._plant_port_known = True
        self.plant.hello()
        return False

    def _plant_port_from_file(self) -> int | None:
        """The port FcConfig.plant_port_file names, None while it is absent, empty or unreadable."""
        path = self.config.plant_port_file
        if path is None:
            return None
        try:
            return int(path.read_text().strip())
        except (OSError, ValueError):
            return None

    def _spin_for_plant(self, spin_s: float) -> bool:
        """Poll the plant socket without sleeping (see FcConfig.spin_s): each datagram is handled
        and its step run at once, until none came for spin_s, the clock stops at the session
        horizon, or SPIN_STEPS steps ran (then the caller serves the other sockets). True if a
        plant datagram came."""
        plant = self.plant
        receive = plant.endpoint.receive_raw
        address = plant.address
        clock = time.perf_counter
        deadline = clock() + spin_s
        got = False
        for _ in range(SPIN_STEPS):
            while (received := receive()) is None:
                if clock() >= deadline:
                    return got
            if received[1] != address:
                plant.note_stranger(received[1])
                continue
            got = True
            self.handle_plant_datagram(received[0])
            if self.pending_step_us is not None:  # held (session horizon): wait in select
                return got
            deadline = clock() + spin_s
        return got

    def handle_plant_datagram(self, data: bytes) -> None:
        """One datagram from the plant, and the control step it completes if the clock allows
        (answer, telemetry and log included): what the loop does for each. Benchmarks and
        in-process tests drive the FC through this and `handle_gcs_datagram`."""
        self._plant_datagram(data)
        self._try_step()

    def _drain_plant(self) -> None:
        """The plant's pending datagrams (at most PLANT_READS), anyone else's dropped unread and
        counted. A sensor datagram with a newer one queued behind it is skipped: a realtime FC
        that fell behind (the machine was busy) answers the newest sensors at once instead of
        working through stale steps, whose answers would only reach the plant late (lockstep
        never queues two steps: the plant waits for each answer)."""
        plant = self.plant
        receive = plant.endpoint.receive_raw
        address = plant.address
        received = receive()
        for _ in range(PLANT_READS):
            if received is None:
                return
            following = receive()  # (the read that ends the loop in the usual case)
            data, sender = received
            if sender != address:
                plant.note_stranger(sender)
            elif (following is not None and following[1] == address and _sensors(data) and _sensors(following[0])
                  and plant.answered_us >= 0):  # (from the first step answered on: the count is exact)
                plant.stale_skipped += 1
            else:
                self._plant_datagram(data)
                if self.pending_step_us is not None:
                    self._try_step()  # (the library path's step, before the next datagram can replace it)
            received = following
        if received is not None:
            if received[1] == address:
                self._plant_datagram(received[0])
            else:
                plant.note_stranger(received[1])

    def _plant_datagram(self, data: bytes) -> None:
        self._plant_heard_s = time.monotonic()
        if self._plant_lost:
            self._plant_back(data)
        fast = self._fast
        if fast is not None and self.plant.plain_codec:
            code, n, t, known, carried = fast.step(data, self._steady_now())
            if code == fc_fast.DONE:
                self._fast_step_done(data, n, t, known, carried)
                return
            traffic = self.plant.after_decode(data)  # (the kernel decoded and ingested it)
        else:
            traffic = self.plant.handle(data)
        if traffic.new_step_us is not None:
            self.pending_step_us = traffic.new_step_us
            # Commands are judged at the newest sensor time (a held step's data included).
            self.time_us = traffic.new_step_us
            if not self._sensors_seen:
                # Out of MAV_STATE_BOOT: say so at once (a ground script waits for it to arm).
                self._sensors_seen = True
                self._send_all(self.vehicle.heartbeat_messages())
        for msg in traffic.other:
            self._from_plant(msg)

    def _steady_now(self) -> bool:
        """Nothing for Python in the next step if it is a plain one: the commander in its steady
        state, no configuration change pending, origin and home known (fc/fast_step.py)."""
        v = self.vehicle
        c = v.commander
        return (c._steady and not v._commander_dirty and not self._cascade_dirty and v._origin is not None
                and v._home_version == c.home_version and self.guard is None)

    def _fast_step_done(self, data: bytes, n: int, t: int, known: int, carried: int) -> None:
        """The Python side of a step `fc_step` ran: the same state as the library path leaves
        (PlantLink.after_decode, FlightController._step), then the answer and telemetry sent."""
        plant, vehicle = self.plant, self.vehicle
        codec = plant.codec
        codec.total_packets_received += known
        codec.total_bytes_received += len(data)
        est = self.estimator.estimate
        est.time_us = t
        self.estimator.note_fields(t, int(plant._result[5]))  # (_R_FIELDS: which HIL_SENSOR parts were new)
        if carried & 1:
            est.last_odometry_us = t
        if carried & 2:
            est.last_rpm_us = t
        if carried & 4:
            plant.ingest_gps(t)
        self.time_us = t
        answer = self._fast.answer(n)
        plant.answered(t, answer)
        vehicle.steady_step_done(t)
        self.steps += 1
        self._fast.used += 1
        if t >= self._telemetry_due_us:
            self._send_telemetry(t)
        if self.log is not None:
            self.log._steps += 1
            self.log.after_step(t, self.signals.values)

    def _from_plant(self, msg) -> None:
        """Plant answers go back to whoever asked (ACKs) or to every link (values, texts)."""
        raw = msg.get_msgbuf()
        if msg.get_type() == "STATUSTEXT" and "CRASH" in msg.text:
            self.vehicle.crashed = True
            if self.log is not None:
                self.log.notice(self.time_us, "fatal", f"plant: {msg.text}")
        if msg.get_type() == "COMMAND_ACK":
            request = self.routed.answered(msg)
            if request is None:
                return  # answers nothing pending (a duplicate, or given up): dropped, counted
            port = self.ports[request.link]
            if request.to_autopilot:  # answered as the autopilot (fc/links/routing.py)
                port.send([request.ack(msg.result, msg.progress, msg.result_param2)], request.address)
            else:  # addressed to the plant's component: its own answer
                port.link.send(self._signed_for(port, raw), request.address)
            if self.log is not None:
                self.log.write(self.log.commands, self.time_us, {"ack_from_plant": message_fields(msg)})
            return
        for port in self.ports.values():
            port.link.send(self._signed_for(port, raw))

    def _signed_for(self, port: MavlinkPort, frame: bytes) -> bytes:
        """A frame routed from the plant as it goes out on a ground link: signed there when
        signing is on (its header kept: the plant's component is still the sender)."""
        key = self.signing.key
        if key is None or frame[:1] != b"\xfd" or frame[2] & mavlink.MAVLINK_IFLAG_SIGNED:
            return frame
        return sign_frame(frame, key, port.codec.signing.link_id, self.signing.next_timestamp(port.codec))

    def _try_step(self) -> None:
        t = self.pending_step_us
        if t is None or not self.vehicle.may_step(t):
            return
        self.pending_step_us = None
        self._step(t)

    def _step(self, t_us: int) -> None:
        self.time_us = t_us
        if self._cascade_dirty:
            self.cascade = self._build_cascade()
            self._cascade_dirty = False
        vehicle = self.vehicle
        command = vehicle.step(t_us, self.active_controller)
        self.plant.answer(t_us, command.controls, command.armed)
        self.steps += 1
        steady = vehicle.steady  # nothing but the reference and the cascade changed this step
        if not steady or t_us >= self._telemetry_due_us:
            self._send_telemetry(t_us)
        if self.log is not None:
            if not steady:
                c = vehicle.commander
                status = self._status_slots
                landed = int(c.landed_state)
                status[0], status[1], status[2], status[3] = c.armed, landed, OUTPUT_CODES[command.mode], c.mode.px4.main
                self.log.status_step(t_us, (c.mode.name, c.armed, landed, command.mode),
                                     {"scripted": vehicle.scripted, "horizon_us": vehicle.session_horizon_us})
            self.log.step(t_us, self.signals.values)
            self.log.after_step(t_us, self.signals.values)

    def _send_telemetry(self, t_us: int) -> None:
        vehicle = self.vehicle
        due = 1 << 62
        for name, port in self.ports.items():
            if port.link.has_destinations():
                frames = vehicle.telemetry_frames(t_us, name, port.codec)
                if frames:
                    port.link.send(frames)
                due = min(due, vehicle.schedulers[name].earliest_us)
        self._telemetry_due_us = due
        if vehicle.commander.mission_events:
            self._send_mission_messages()
        if vehicle.has_events():
            for event in vehicle.drain_events():
                self.notify(event.level, event.text)
        if self._notices.pending:
            self._flush_notices()

    def _send_all(self, messages) -> None:
        for port in self.ports.values():
            port.send(messages)

    def _poll_mission_protocol(self) -> None:
        """The mission protocol's retries and timeouts (wall clock, as PX4's), to the partner."""
        out = self.vehicle.poll_mission_protocol()
        if out is not None and out.messages:
            link_name, address = out.route
            self.ports[link_name].send(self._limit_texts(out.messages), address)

    def _send_mission_messages(self) -> None:
        messages = self.vehicle.mission_messages()
        if messages:
            self._send_all(messages)

    def _pace_parameters(self) -> None:
        for name, protocol in self.param_protocols.items():
            if protocol.pending:
                self.ports[name].send(protocol.next_burst(10))

    # ------------------------------------------------------------------ GCS / API traffic
    def _drain_gcs(self, link_name: str) -> None:
        """The datagrams of a ground link within its budget (fc/links/udp_link.py): up to
        max_datagrams or max_seconds this iteration, as far as its rate allows; with the rate
        used up, up to max_discards are dropped unread (counted; `_report_traffic`)."""
        link = self.ports[link_name].link
        config = link.config
        bucket = link.bucket
        allowed = min(config.max_datagrams, int(bucket.refill(time.monotonic())))
        receive = link.endpoint.receive_raw
        clock = time.perf_counter
        stop = clock() + config.max_seconds
        handled = 0
        while handled < allowed and (received := receive()) is not None:
            handled += 1
            self.handle_gcs_datagram(link_name, received[0], received[1])
            if clock() >= stop:
                break
        if handled:
            bucket.tokens -= handled
            link.counters.handled += handled
            self._telemetry_due_us = 0  # a new destination, or a command that changes the streams
        if bucket.tokens < 1.0:
            link.discard(config.max_discards)
        if self.signing.dirty:
            self._save_signing()

    def _save_signing(self) -> None:
        """The signing streams to their store (after each batch of datagrams that advanced
        one, so that a frame accepted before a restart is refused after it)."""
        try:
            self.signing.save()
        except SigningError as exc:
            self.notify("error", f"signing store not written: {exc}", reason="signing store not written")

    def handle_gcs_datagram(self, link_name: str, data: bytes, sender: tuple[str, int]) -> None:
        """One datagram from a ground link (`link_name`: "gcs" or "api") sent from `sender`."""
        port = self.ports[link_name]
        rows = port.setpoint_rows(data)
        if rows is not None:
            port.link.add_peer(sender)
            # A datagram of nothing but setpoints for us (a ground script's stream): decoded
            # in one compiled call, with the same meaning as one by one below.
            self.vehicle.setpoints(rows, self.time_us)
            if self.vehicle.has_events():
                for event in self.vehicle.drain_events():
                    self.notify(event.level, event.text)
            self._try_step()
            return
        try:
            messages = parse_datagram(port.codec, data)
        except Exception as exc:  # robust parsing makes this rare; never die of input
            self.notify("warning", f"unparseable datagram on {link_name}: {exc}", reason=f"unparseable on {link_name}")
            return
        # A sender becomes a destination of the link's telemetry once it has sent one valid
        # frame (garbage earns no stream), and only while the link has room (Link.add_peer).
        if any(msg.get_type() != "BAD_DATA" for msg in messages):
            port.link.add_peer(sender)
        for msg in messages:
            try:
                self._handle_gcs_message(link_name, sender, msg)
            except Exception as exc:  # noqa: BLE001 - one bad message must not bring the vehicle down
                self.notify("error", f"{msg.get_type()} on {link_name} not handled: {type(exc).__name__}: {exc}",
                            reason=f"{msg.get_type()} not handled: {type(exc).__name__}")

    def _handle_gcs_message(self, link_name: str, sender: tuple[str, int], msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if kind == "SETUP_SIGNING":
            self._setup_signing(link_name, sender, msg)  # (never logged as it came: it holds the key)
            return
        if self.log is not None and kind not in ("HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED"):
            # (setpoints are in ground.mcap and, once applied, in /fc/control's reference)
            self.log.write(self.log.mavlink_in, self.time_us, {"link": link_name, **message_fields(msg)})
        port = self.ports[link_name]
        target_component = getattr(msg, "target_component", None)
        target_system = getattr(msg, "target_system", None)
        if target_system not in (None, 0, SYSTEM_ID):
            return
        # Routing (the FC is the router, as PX4 and mavlink-router are): the plant's component
        # and plant-bound simulation commands go to the plant unchanged.
        if target_component == PLANT_COMPONENT_ID or (
            kind in ("COMMAND_LONG", "COMMAND_INT") and msg.command in PLANT_COMMANDS
        ):
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                refusal = self.vehicle.plant_command_refusal(msg)
                if refusal is not None:
                    port.send([self.vehicle.ack(msg, mavlink.MAV_RESULT_DENIED)], sender)
                    self.notify("warning", refusal)
                    return
                self._answer_routed(self.routed.forwarded(link_name, sender, msg, time.monotonic()),
                                    "too many commands awaiting the plant")
            self.plant.forward(msg.get_msgbuf())
            if self.log is not None:
                self.log.write(self.log.commands, self.time_us, {"forwarded_to_plant": message_fields(msg), "link": link_name})
            if target_component != 0 or kind in ("COMMAND_LONG", "COMMAND_INT"):
                return  # (a broadcast command for the plant is the plant's alone to answer)
        if kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            replies = self.param_protocols[link_name].handle(msg)
            if kind == "PARAM_SET" and self.log is not None:
                self.log.write(self.log.params, self.time_us, {"set_request": message_fields(msg), "link": link_name})
            port.send(self._limit_texts(replies), sender)
            return
        once = kind in ("COMMAND_LONG", "COMMAND_INT") and msg.command not in _QUERY_COMMANDS
        if once and (repeated := self._repeated_command(link_name, sender, msg)) is not None:
            port.send(self._limit_texts(repeated), sender)  # a retransmission: the same answer, nothing done again
            return
        replies = self.vehicle.handle(msg, self.time_us, link_name, sender)
        if replies:
            port.send(self._limit_texts(replies), sender)  # (the mission protocol's refusals are texts too)
        if once:
            self._remember_command(link_name, sender, msg, replies)
        # Script-hold commands pace the clock; they arrive at wall-clock-dependent FC times, so
        # they stay in /fc/mavlink/in only and /fc/commands stays deterministic.
        if self.log is not None and kind in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE") and getattr(msg, "command", None) != FC_CMD_SCRIPT_HOLD:
            results = [message_fields(r) for r in replies if r.get_type() == "COMMAND_ACK"]
            self.log.write(self.log.commands, self.time_us, {"link": link_name, "command": message_fields(msg), "results": results})
        for event in self.vehicle.drain_events():
            self.notify(event.level, event.text)
        self._send_mission_messages()
        # A held session may just have been extended.
        self._try_step()

    def _setup_signing(self, link_name: str, sender: tuple[str, int], msg) -> None:
        """SETUP_SIGNING (docs/security.md): a new key for every ground link, or signing off
        (all-zero key, timestamp 0). Refused while armed, and when the key comes from a key
        file. With a key set, only a frame signed with it gets here (unsigned ones are refused
        by the links); with none yet, the first key is trusted as it comes, disarmed: the weak
        moment of signing. No ACK exists for it; the answer is a STATUSTEXT."""
        if msg.target_system not in (0, SYSTEM_ID) or msg.target_component not in (0, FC_COMPONENT_ID):
            return
        off = is_signing_off(msg.secret_key, msg.initial_timestamp)
        refusal = None
        if self.config.signing_key_file is not None:
            refusal = f"the key comes from {self.config.signing_key_file} (--signing-key-file)"
        elif self.vehicle.commander.armed:
            refusal = "not while armed"
        if self.log is not None:
            self.log.write(self.log.commands, self.time_us, {
                "link": link_name, "setup_signing": {"from": f"{sender[0]}:{sender[1]}", "off": off,
                                                     "initial_timestamp": int(msg.initial_timestamp)},
                "refused": refusal or ""})
        if refusal is not None:
            self.notify("warning", f"SETUP_SIGNING refused: {refusal}")
            return
        first = not self.signing.enabled
        self.signing.set_key(None if off else bytes(msg.secret_key), int(msg.initial_timestamp), "link")
        self._save_signing()
        where = "" if self.signing.store is not None else " (for this run only: no --signing-store)"
        if off:
            self.notify("info", f"MAVLink signing off (SETUP_SIGNING on {link_name}){where}")
        else:
            self.notify("info", f"MAVLink signing {'on' if first else 'key changed'} (SETUP_SIGNING on {link_name}"
                                f"{', unsigned: the first key is trusted as it comes' if first else ''}){where}")

    def _answer_routed(self, requests: list[RoutedCommand], why: str) -> None:
        """MAV_RESULT_FAILED, from the FC, for routed commands the plant will not answer."""
        for request in requests:
            self.ports[request.link].send([request.ack(mavlink.MAV_RESULT_FAILED)], request.address)
            self.notify("warning", f"command {request.command} failed: {why}", reason=f"routed: {why}")
            if self.log is not None:
                self.log.write(self.log.commands, self.time_us, {"routed_failed": request.command, "why": why})

    def _repeated_command(self, link_name: str, sender: tuple[str, int], msg) -> list | None:
        """The replies to send again if `msg` retransmits the command executed last from this
        sender on this link (MAVLink's rule: a re-sent COMMAND_LONG carries confirmation > 0; a
        datagram the network duplicated has the same sequence number), with the same parameters,
        within REPEAT_WINDOW_S; else None (execute it). A GCS re-sends a command whose ACK it
        did not get: on a lossy link "arm" or "takeoff" must not happen twice."""
        last = self._last_commands.get((link_name, sender, msg.command))
        if last is None:
            return None
        values, seq, replies, when = last
        if time.monotonic() - when > REPEAT_WINDOW_S or values != _command_values(msg):
            return None
        if getattr(msg, "confirmation", 0) > 0 or msg.get_seq() == seq:
            return replies
        return None

    def _remember_command(self, link_name: str, sender: tuple[str, int], msg, replies: list) -> None:
        commands = self._last_commands
        if len(commands) >= MAX_REMEMBERED_COMMANDS:
            commands.pop(next(iter(commands)))  # the oldest (a flood from many ports stays bounded)
        commands[(link_name, sender, msg.command)] = (_command_values(msg), msg.get_seq(), replies, time.monotonic())

    def traffic_counters(self) -> dict[str, dict[str, int]]:
        """What the links read, dropped and ignored (docs/security.md), for the log and tests."""
        out = {name: {"handled": p.link.counters.handled, "dropped": p.link.counters.dropped,
                      "peers_refused": p.link.counters.peers_refused} for name, p in self.ports.items()}
        out["plant"] = {"strangers": self.plant.strangers, "stale_steps_skipped": self.plant.stale_skipped,
                        "unmatched_acks": self.routed.unmatched}
        out["notices"] = {"suppressed": self._notices.suppressed_total}
        c = self.signing.counters
        out["signing"] = {"enabled": int(self.signing.enabled), "unsigned": c.unsigned, "bad_signature": c.bad_signature,
                          "replayed": c.replayed, "stale_stream": c.stale_stream}
        return out

    def close(self) -> None:
        self._report_traffic()
        if self.signing.dirty:
            self._save_signing()
        self._flush_notices(everything=True)
        if self.log is not None:
            self.log.metadata("traffic", {k: json.dumps(v) for k, v in self.traffic_counters().items()})
            self.log.close()
        self.plant.close()
        for port in self.ports.values():
            port.link.close()
        self.selector.close()
