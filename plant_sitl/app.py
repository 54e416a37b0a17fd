"""The plant process: simulator + MAVLink bridge + log + a UDP port, run by one of the clocks.

One plant, one FC (docs/security.md): the plant locks onto its peer (the first sender of
simulator traffic) and refuses everyone else's actuator and simulation traffic, counted and
reported at most once per `peer.report_period_s`, until the peer has been silent for
`peer.release_s` of wall time. Its warnings and errors are rate-limited like the FC's
(sitl_common/rate_limit.py), so traffic cannot make it repeat itself at the step rate.
"""

from __future__ import annotations

import dataclasses
import json
import math
import selectors
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from plant_sitl.bridge.clock import ClockCounters, run_lockstep, run_realtime
from plant_sitl.bridge.fast_step import FastStep
from plant_sitl.bridge.mavlink_bridge import ActuatorCommand, Incoming, PlantBridge
from plant_sitl.config import PlantConfig, StartConfig
from plant_sitl.log import PlantLog
from plant_sitl.simulator import Simulator
from sitl_common.mavlink_io import UdpEndpoint, mavlink
from sitl_common.rate_limit import LeadingClock, NoticeLimiter, TokenBucket

_SEVERITY = {
    "info": mavlink.MAV_SEVERITY_INFO,
    "warning": mavlink.MAV_SEVERITY_WARNING,
    "error": mavlink.MAV_SEVERITY_ERROR,
    "fatal": mavlink.MAV_SEVERITY_CRITICAL,
}
# Rate-limited levels (what traffic can trigger at will); info and fatal (a crash) always go out.
_LIMITED = frozenset(("warning", "error"))
# At most this many datagrams handled per `drain` (the realtime loop's: it must get back to its
# tick however fast someone sends).
DRAIN_MAX = 512


@dataclass
class StrangerCounters:
    """Datagrams from anyone but the peer (docs/security.md)."""

    datagrams: int = 0  # all of them
    unread: int = 0  # dropped without parsing (over peer.stranger_reads_per_s)
    requests: int = 0  # commands and parameter requests read and refused
    denied: int = 0  # COMMAND_ACK DENIED sent back
    reported: int = 0  # `datagrams` at the last report
    last: tuple[str, int] | None = None  # the newest stranger


def warm_up(config: PlantConfig) -> None:
    """Load every per-step kernel (numba cache, or compile after a change) before the port is
    announced, explicitly, once per process: a throwaway simulator of the same configuration
    steps once in the air and once on the ground, encodes its sensors, applies an answer and
    encodes the log records. Without this the first step would take tens of milliseconds and a
    flight controller's first commands could arrive before any sensor data."""
    from plant_sitl import log
    from sitl_common import mcap_log
    from sitl_common.mavlink_io import make_codec

    answer = mavlink.MAVLink_hil_actuator_controls_message(0, [0.5] * 4 + [0.0] * 12, 128, 1).pack(make_codec(1, 1))
    for start in (StartConfig(in_air=True, position_ned_m=(0.0, 0.0, -2.0)), StartConfig()):
        sim = Simulator(dataclasses.replace(config, start=start))
        bridge = PlantBridge(sim, lambda level, text: None)
        bridge.sensor_datagram()
        bridge.lockstep_answer(answer, sim.time_us)
        sim.step()
    log.warm_up()
    mcap_log.warm_up()
    if config.clock.fast_step:
        from plant_sitl.bridge import fast_step

        fast_step.warm_up(PlantProcess(dataclasses.replace(config, clock=dataclasses.replace(config.clock, fast_step=False)),
                                       "127.0.0.1", 0, None, quiet=True, warm=False))


class PlantProcess:
    def __init__(self, config: PlantConfig, host: str, port: int, log_path: Path | None, quiet: bool = False,
                 warm: bool = True, live_url: str | None = None) -> None:
        if warm:
            warm_up(config)
        self.sim = Simulator(config)
        self.endpoint = UdpEndpoint(host, port)
        live = None
        if live_url is not None:  # the log's channels, live (sitl_common.live; needs the log)
            from sitl_common.live import LiveTap, open_live

            live = LiveTap(open_live(live_url, "plant"))
        self.log = PlantLog(log_path, self.sim, config.log, live) if log_path is not None else None
        self.quiet = quiet
        self.bridge = PlantBridge(self.sim, self.notify)
        self.peer: tuple[str, int] | None = None
        # When the peer was last heard (monotonic s) and how many datagrams it was sent since:
        # `handle` stamps and resets them, and so does the lockstep clock at each step it takes
        # (the answer it waited for came from the peer). The lock is released only when both say
        # the peer is gone (`_peer_gone`): wall time alone would also count the time this
        # process itself was not running, and a stall of ours is not the peer's silence.
        self.peer_heard_s = 0.0
        self.sent_since_heard = 0
        self._peer_config = config.peer
        # One datagram per resend period of the release time, at least: as many as a lockstep
        # plant re-sends in that time (a realtime one sends ten times more).
        self._release_sends = max(1, math.ceil(config.peer.release_s / config.clock.resend_after_s))
        self.strangers = StrangerCounters()
        self._stranger_reads = TokenBucket(config.peer.stranger_reads_per_s, config.peer.stranger_burst, time.monotonic())
        self._next_stranger_report_s = 0.0
        self._notices = NoticeLimiter()
        self._notice_clock = LeadingClock()
        self.counters = ClockCounters()
        # One datagram or None (the clock's receive: the endpoint's own method, no extra call per poll).
        self.receive = self.endpoint.receive_raw
        self.sim.on_event = self._on_event
        # The lockstep loop's compiled step (bridge/fast_step.py); None: every step in Python.
        self.fast_step: FastStep | None = FastStep(self) if config.clock.fast_step else None
        if self.log is not None:
            self.log.step()

    # ------------------------------------------------------------------ reporting
    def notify(self, level: str, text: str) -> None:
        if level in _LIMITED:
            admitted = self._notices.admit(text, level, self._notice_clock.now(self.sim.time_s, time.monotonic()))
            if admitted is None:
                return
            text = admitted
        if self._notices.pending:
            self._flush_notices()
        self._say(level, text)

    def _flush_notices(self, everything: bool = False) -> None:
        """The summaries of rate-limited notices that are due ("N similar messages suppressed");
        `everything`: all that are pending (at the end of the run)."""
        now = self._notice_clock.now(self.sim.time_s, time.monotonic())
        for level, text in self._notices.summaries(now, everything):
            self._say(level, text)

    def _say(self, level: str, text: str) -> None:
        if self.log is not None:
            self.log.notice(level, text)
        if not self.quiet or level in ("error", "fatal"):
            print(f"[plant {self.sim.time_s:9.3f} s] {level}: {text}", file=sys.stderr, flush=True)
        if self.peer is not None and level != "debug":
            self.endpoint.send(self.bridge.status_text(_SEVERITY.get(level, 6), text), self.peer)

    def _on_event(self, applied) -> None:
        if self.log is not None:
            self.log.event(applied)
        self.notify("info", f"t = {applied.time_s:.3f} s: {applied.event.describe()}")

    # ------------------------------------------------------------------ what the clock sees (bridge/clock.py)
    @property
    def step_index(self) -> int:
        return self.sim.step_index

    @property
    def time_us(self) -> int:
        return self.sim.time_us

    @property
    def period_s(self) -> float:
        return self.sim.period_s

    @property
    def armed(self) -> bool:
        return self.sim.armed

    def fileno(self) -> int:
        return self.endpoint.sock.fileno()

    def stop_rotors(self) -> None:
        self.sim.stop_rotors()

    # ------------------------------------------------------------------ I/O
    def send_to_peer(self, data: bytes) -> None:
        if self.peer is not None:
            self.endpoint.send(data, self.peer)
            self.sent_since_heard += 1

    def sensor_datagram(self) -> bytes:
        data = self.bridge.sensor_datagram()
        if self.log is not None:
            self.log.sensors(self.bridge.source, self.bridge.included)
        return data

    def after_send(self) -> None:
        """Work that may wait until the sensors are on their way: the log's queued encoding
        (it then overlaps the flight controller's turn)."""
        if self.log is not None:
            self.log.flush_pending()

    def drain(self) -> list[ActuatorCommand]:
        """Handle every pending datagram; return the actuator commands among them."""
        commands: list[ActuatorCommand] = []
        receive = self.endpoint.receive_raw
        for _ in range(DRAIN_MAX):
            if (received := receive()) is None:
                break
            commands.extend(self.handle(received[0], received[1]))
        if self._notices.pending:
            self._flush_notices()
        return commands

    def handle(self, data: bytes, sender: tuple[str, int]) -> list[ActuatorCommand]:
        """One datagram: replies go back to the sender; returns its actuator commands (only
        the peer's: see the module docstring)."""
        if sender == self.peer:
            self.peer_heard_s = time.monotonic()
            self.sent_since_heard = 0
        else:
            now = time.monotonic()
            if self.peer is not None and not self._peer_gone(now):
                return self._stranger(data, sender, now)
            # No peer, or the peer has gone silent: the sender becomes the peer with its first
            # simulator traffic; anything else from it is a stranger's. (Read within the
            # strangers' budget: a flood before any FC has spoken must not take the processor; a
            # flight controller's hello dropped unread is repeated.)
            if not self._stranger_reads.take(now):
                return self._stranger(data, sender, now, unread=True)
            probe = self.bridge.stranger_datagram(data)
            if not probe.is_peer_traffic:
                return self._stranger(data, sender, now, probe)
            if self.peer is not None:
                self.notify("warning", f"simulator peer changed from {self.peer[0]}:{self.peer[1]} to "
                                       f"{sender[0]}:{sender[1]} (silent for {now - self.peer_heard_s:.1f} s)")
            self.peer = sender
            self.peer_heard_s = now
            self.sent_since_heard = 0
        incoming = self.bridge.handle_datagram(data)
        for reply in incoming.replies:
            self.endpoint.send(reply, sender)
        if self.log is not None:
            for msg in self.bridge.last_requests:
                self.log.command(msg, sender)
        return incoming.actuators

    def _peer_gone(self, now: float) -> bool:
        """The lock is released: the peer has not been heard for peer.release_s of wall time,
        while it was sent at least `_release_sends` datagrams it could have answered."""
        return now - self.peer_heard_s >= self._peer_config.release_s and self.sent_since_heard >= self._release_sends

    def _stranger(self, data: bytes, sender: tuple[str, int], now: float, incoming: Incoming | None = None,
                  unread: bool = False) -> list[ActuatorCommand]:
        """A datagram from someone not the peer: nothing applied. Read within the stranger
        budget (its commands answered DENIED, its requests logged), otherwise dropped unread;
        counted either way, reported at most once per report period. `incoming`: read already;
        `unread`: over the budget already."""
        s = self.strangers
        s.datagrams += 1
        s.last = sender
        if unread:
            s.unread += 1
        elif incoming is None:
            if self._stranger_reads.take(now):
                incoming = self.bridge.stranger_datagram(data)
            else:
                s.unread += 1
        if incoming is not None:
            for reply in incoming.replies:
                self.endpoint.send(reply, sender)
            s.denied += len(incoming.replies)
            s.requests += len(self.bridge.last_requests)
            if self.log is not None:
                for msg in self.bridge.last_requests:
                    self.log.command(msg, sender, refused="not the simulator peer")
        if now >= self._next_stranger_report_s:
            self._report_strangers(now)
        return []

    def _report_strangers(self, now: float) -> None:
        s = self.strangers
        new = s.datagrams - s.reported
        if not new:
            return
        s.reported = s.datagrams
        self._next_stranger_report_s = now + self._peer_config.report_period_s
        peer = "none yet" if self.peer is None else f"{self.peer[0]}:{self.peer[1]}"
        self.notify("warning", f"{new} datagrams from {s.last[0]}:{s.last[1]} and others ignored (not the simulator "
                               f"peer, {peer}); totals: {s.requests} requests refused, {s.denied} commands denied, "
                               f"{s.unread} dropped unread")

    def answer_applied(self) -> None:
        """The lockstep fast path applied the current step's answer (`PlantBridge.lockstep_answer`):
        log it as `apply_actuators` would."""
        if self.log is not None:
            b = self.bridge
            self.log.answer(b.answer_values, b.controls_slot, b.mode_slot, b.flags_slot)

    def take_answer(self, data: bytes, target_us: int, want_next: bool = True):
        """A datagram from the peer while step `target_us` waits for its answer: if it is that
        answer (the plain lockstep one), apply it, advance the step and return the next sensor
        datagram (b"" when `want_next` is False: the run ends); else None, nothing changed (hand
        it to `handle`). The compiled step (bridge/fast_step.py) takes it when it can."""
        fast = self.fast_step
        if fast is not None:
            result = fast.step(data, target_us, want_next)
            if result is not None:
                if result is ...:
                    return self.sensor_datagram() if want_next else b""
                return result
        if not self.bridge.lockstep_answer(data, target_us):
            return None
        self.answer_applied()
        self.advance()
        return self.sensor_datagram() if want_next else b""

    def wait_for_peer(self, selector: selectors.BaseSelector) -> None:
        while self.peer is None:
            selector.select(timeout=0.5)
            self.drain()

    # ------------------------------------------------------------------ stepping
    def apply_actuators(self, command: ActuatorCommand) -> None:
        """The command for the current step. Only applied commands are logged: duplicates (a
        re-sent step answered twice) depend on timing, and the log must not."""
        self.sim.set_actuators(command.controls, command.armed)
        if self.log is not None:
            self.log.actuators(command.time_usec, command.controls, command.armed, command.lockstep_flag)

    def advance(self) -> None:
        self.sim.step()
        self.finish_advance()

    def finish_advance(self) -> None:
        """`advance` once the simulator has stepped: the crash check and the step's log."""
        crash = self.sim.new_crash()
        if crash is not None:
            self.notify("fatal", f"CRASH at t = {self.sim.time_s:.3f} s: {crash}")
        if self.log is not None:
            self.log.step()

    def run(self, duration_s: float | None) -> None:
        end_step = None if duration_s is None or not math.isfinite(duration_s) else round(duration_s / self.sim.period_s)
        clock = self.sim.config.clock
        run = run_lockstep if clock.mode == "lockstep" else run_realtime
        run(self, clock, end_step, self.counters)

    def close(self) -> None:
        self._report_strangers(time.monotonic())
        self._flush_notices(everything=True)
        if self.log is not None:
            s = self.strangers
            self.log.mcap.metadata("strangers", {"datagrams": s.datagrams, "unread": s.unread, "requests": s.requests,
                                                  "denied": s.denied, "notices_suppressed": self._notices.suppressed_total})
            c = self.counters
            self.log.mcap.metadata("clock", {"resends": str(c.resends), "overruns": str(c.overruns),
                                             "pacing": json.dumps(c.pacing.summary())})
            self.log.close()
        self.endpoint.close()
