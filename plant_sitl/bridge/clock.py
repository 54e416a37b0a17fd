"""The two clock modes of the plant process (docs/protocol.md).

lockstep: for each step k the plant sends the sensors of t_k and waits for the FC's
HIL_ACTUATOR_CONTROLS with time_usec = t_k; only then does it integrate to t_{k+1}. An unanswered
step is re-sent every `resend_after_s`; time never advances unanswered. Runs as fast as both
processes allow and gives identical outputs for identical inputs. While waiting, the plant first
writes its queued log records (`PlantProcess.after_send`), then sleeps in select — or, with
`spin_s` > 0, busy-polls the socket that long first: it saves the scheduler's wake-up latency
(tens to hundreds of µs on a VM) at the price of a busy core, so it is off by default.

realtime: steps are paced to the wall clock × speed_factor. The FC's silence does not stop time;
the last actuator command is held for `command_hold_s`, then the rotors stop (as PX4's simulator
side does).
"""

from __future__ import annotations

import gc
import selectors
import time
from dataclasses import dataclass, field
from typing import Protocol

from plant_sitl.config import ClockConfig


class PeerTimeout(Exception):
    """Lockstep: the FC did not answer within peer_timeout_s."""


# Realtime: sleep until this long before each tick, then busy-poll to it. The scheduler wakes a
# sleeper tens to hundreds of µs late on a VM (more on a loaded one); the spin absorbs that, at
# the price of ~15 % of a core (docs/benchmarks.md, "Long flight").
REALTIME_SPIN_S = 0.0003
# Histogram of the realtime period error |Δt − T| between consecutive sensor sends (`PacingStats`):
# bins of 0.1 ms up to 10 ms, the last bin everything beyond.
PACING_BIN_S = 0.0001
PACING_BINS = 101


@dataclass
class PacingStats:
    """Realtime: how regular the plant's sensor sends are. Each step's send instant is compared
    with the previous one's: error = (interval − period), binned by |error| (PACING_BIN_S), with
    the largest error and the longest interval. A peer sees these intervals plus its own
    wake-up; the plant's log keeps them (metadata "clock")."""

    histogram: list[int] = field(default_factory=lambda: [0] * PACING_BINS)
    intervals: int = 0
    max_error_s: float = 0.0
    max_interval_s: float = 0.0
    sum_error_s: float = 0.0

    def add(self, interval_s: float, period_s: float) -> None:
        error = abs(interval_s - period_s)
        self.histogram[min(int(error / PACING_BIN_S), PACING_BINS - 1)] += 1
        self.intervals += 1
        self.sum_error_s += error
        if error > self.max_error_s:
            self.max_error_s = error
        if interval_s > self.max_interval_s:
            self.max_interval_s = interval_s

    def quantile_s(self, q: float) -> float:
        """The upper edge of the bin holding quantile `q` of |error| (a bound, 0.1 ms resolution)."""
        if not self.intervals:
            return 0.0
        need = q * self.intervals
        seen = 0
        for i, n in enumerate(self.histogram):
            seen += n
            if seen >= need:
                return (i + 1) * PACING_BIN_S
        return PACING_BINS * PACING_BIN_S

    def summary(self) -> dict:
        return {"intervals": self.intervals, "p50_ms": self.quantile_s(0.5) * 1e3, "p99_ms": self.quantile_s(0.99) * 1e3,
                "p999_ms": self.quantile_s(0.999) * 1e3, "max_error_ms": self.max_error_s * 1e3,
                "mean_error_ms": self.sum_error_s / max(1, self.intervals) * 1e3,
                "max_interval_ms": self.max_interval_s * 1e3, "bin_ms": PACING_BIN_S * 1e3,
                "histogram": self.histogram}


@dataclass
class ClockCounters:
    """What the clock counts about the link (the plant process reports them)."""

    resends: int = 0  # lockstep: sensor datagrams sent again after resend_after_s without an answer
    overruns: int = 0  # realtime: ticks more than 0.1 s late (the backlog was dropped)
    pacing: PacingStats = field(default_factory=PacingStats)  # realtime


class SteppedPlant(Protocol):
    """What the clocks need of the plant process: one step at a time, one UDP endpoint, one peer.
    (`plant_sitl.app.PlantProcess` is the implementation; the clock never reaches past this.)"""

    peer: tuple[str, int] | None
    peer_heard_s: float  # when the peer was last heard (time.monotonic()); lockstep sets it per step
    sent_since_heard: int  # datagrams sent to the peer since (send_to_peer counts; lockstep resets per step)

    @property
    def step_index(self) -> int: ...
    @property
    def time_us(self) -> int: ...
    @property
    def period_s(self) -> float: ...
    @property
    def armed(self) -> bool: ...
    def fileno(self) -> int: ...  # the socket to wait on
    def receive(self) -> tuple[bytes, tuple[str, int]] | None: ...  # one datagram, or None
    def wait_for_peer(self, selector: selectors.BaseSelector) -> None: ...
    def sensor_datagram(self) -> bytes: ...
    def send_to_peer(self, data: bytes) -> None: ...
    def after_send(self) -> None: ...
    def take_answer(self, data: bytes, target_us: int, want_next: bool = True) -> bytes | None: ...
    def handle(self, data: bytes, sender: tuple[str, int]) -> list: ...
    def drain(self) -> list: ...
    def apply_actuators(self, command) -> None: ...
    def advance(self) -> None: ...
    def stop_rotors(self) -> None: ...
    def notify(self, level: str, text: str) -> None: ...


def run_lockstep(proc: SteppedPlant, clock: ClockConfig, end_step: int | None, counters: ClockCounters) -> None:
    selector = selectors.DefaultSelector()
    selector.register(proc.fileno(), selectors.EVENT_READ)
    proc.wait_for_peer(selector)
    spin_s = clock.spin_s
    resend_after_s = clock.resend_after_s
    peer_timeout_s = clock.peer_timeout_s
    receive = proc.receive
    perf_counter = time.perf_counter
    datagram = proc.sensor_datagram()
    # Everything allocated so far is permanent: keep the garbage collector's full passes off it
    # (one every few seconds would stall a step by milliseconds).
    gc.freeze()
    while end_step is None or proc.step_index < end_step:
        proc.send_to_peer(datagram)
        proc.after_send()  # the log's encoding, while the flight controller computes
        target = proc.time_us
        want_next = end_step is None or proc.step_index + 1 < end_step
        # (the peer answered the previous step just now: its lock holds, docs/security.md)
        proc.peer_heard_s = silent_since = time.monotonic()
        proc.sent_since_heard = 0
        last_send = silent_since
        spin_until = perf_counter() + spin_s if spin_s > 0.0 else 0.0
        while True:
            received = receive()
            if received is not None:
                data, sender = received
                if sender == proc.peer:
                    next_datagram = proc.take_answer(data, target, want_next)  # the usual case
                    if next_datagram is not None:
                        break
                match = None
                for command in proc.handle(data, sender):
                    if command.time_usec == target:
                        match = command  # (several for this step in one datagram: the last)
                    elif command.time_usec > target:
                        proc.notify("warning", f"actuator time {command.time_usec} µs is ahead of the step {target} µs; ignored")
                if match is not None:
                    proc.apply_actuators(match)
                    proc.advance()
                    next_datagram = proc.sensor_datagram() if want_next else b""
                    break
                continue
            if spin_until and perf_counter() < spin_until:
                continue  # busy-poll: no sleep, so no scheduler wake-up latency when the answer comes
            if not selector.select(timeout=resend_after_s):
                now = time.monotonic()
                if peer_timeout_s and now - silent_since > peer_timeout_s:
                    raise PeerTimeout(f"no answer to step at t = {target} µs for {peer_timeout_s} s")
                if now - last_send >= resend_after_s:
                    counters.resends += 1
                    proc.send_to_peer(datagram)
                    last_send = now
        datagram = next_datagram


def run_realtime(proc: SteppedPlant, clock: ClockConfig, end_step: int | None, counters: ClockCounters) -> None:
    # select(2) takes a timeout in microseconds; epoll's and poll's (the default selectors) are
    # whole milliseconds, rounded up, which made a tick up to 1 ms late (measured: |period
    # error| p50 0.51 ms). It sleeps until `realtime_spin_s` before the tick, then the loop
    # busy-polls to it: the scheduler's wake-up latency is absorbed by the spin.
    selector = selectors.SelectSelector()
    selector.register(proc.fileno(), selectors.EVENT_READ)
    wall_period = proc.period_s / clock.speed_factor
    spin_s = REALTIME_SPIN_S
    pacing = counters.pacing
    monotonic = time.monotonic
    next_tick = monotonic()
    last_sent = None
    last_command_step = None
    last_command_us = -1  # time_usec of the newest command applied
    hold_steps = max(1, round(clock.command_hold_s / proc.period_s))
    gc.freeze()  # (as in lockstep: the collector's full passes stay off what start-up allocated)
    while end_step is None or proc.step_index < end_step:
        if proc.peer is not None:
            proc.send_to_peer(proc.sensor_datagram())
            sent = monotonic()
            if last_sent is not None:
                pacing.add(sent - last_sent, wall_period)
            last_sent = sent
        proc.after_send()
        next_tick += wall_period
        latest = None
        while True:
            remaining = next_tick - monotonic()
            for command in proc.drain():
                # The newest answer wins; one older than the one applied last (a datagram the
                # network reordered) is stale and dropped.
                if command.time_usec >= last_command_us and (latest is None or command.time_usec >= latest.time_usec):
                    latest = command
            if remaining <= 0:
                break
            if remaining > spin_s:
                selector.select(timeout=remaining - spin_s)
        now = monotonic()
        if now - next_tick > 0.1:
            counters.overruns += 1
            next_tick = now  # fell behind: do not burst to catch up
            last_sent = None  # (the stall is an overrun, counted as such, not a period)
        if latest is not None:
            proc.apply_actuators(latest)
            last_command_step = proc.step_index
            last_command_us = latest.time_usec
        elif last_command_step is not None and proc.step_index - last_command_step > hold_steps and proc.armed:
            proc.stop_rotors()
            proc.notify("warning", f"no actuator command for {clock.command_hold_s} s: rotors stopped")
        proc.advance()
