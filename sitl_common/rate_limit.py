"""Rate limits for what hostile or runaway traffic can make a process say or do (docs/security.md).

`NoticeLimiter`: the STATUSTEXTs a process sends (and the notices it logs and prints) are limited
to one per reason per second and, over all reasons together, to `total_per_s` with a burst of
`total_burst`; what is held back is counted per reason and summarised later ("N similar messages
suppressed: …"), so nothing goes unreported and a flood of refused commands cannot come back out
amplified. A reason is the text with its numbers masked (a flood of "got 5", "got -3", "got inf"
is one reason); the total limit bounds texts an attacker can vary freely (parameter names).

`TokenBucket`: a sustained rate with a burst: the datagrams an FC ground link handles
(fc/links/udp_link.py), the strangers' datagrams the plant reads (plant_sitl/app.py).

`LeadingClock`: the limiter's time. A process's own clock (the FC's is the plant's simulated
time) keeps its logs deterministic in lockstep, but it stands still while a scripted session
holds it and runs faster than the wall in a fast lockstep run; the limiter's time is whichever
of the two has run further, so one second has passed when the faster clock says so.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

# Numbers (integers, decimals, exponents, hex), NaN and infinities: masked in a reason.
_NUMBER = re.compile(r"0x[0-9a-fA-F]+|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?\b(?:nan|inf|infinity)\b",
                     re.IGNORECASE)
OVERFLOW_REASON = "\x00other reasons"  # every reason beyond `max_reasons`, counted together
# A period counts as passed this much early: times come in whole microseconds converted to
# seconds, and (t + 1 s) - t in floating point can come out a hair under 1 s.
_EARLY_S = 1e-6


def reason_of(text: str) -> str:
    """The reason a text is rate-limited under: the text with every number replaced by #."""
    return _NUMBER.sub("#", text)


class LeadingClock:
    """Seconds since the first reading by whichever of two clocks has run further (see the
    module docstring): `now(own_s, wall_s)`. The two totals are kept within `band_s` of each
    other (the one behind is pulled up), so after a stretch where one clock led, the other
    takes over within `band_s` once the leader stops; and the result never runs faster than
    the leader (a stall of one clock followed by its catching up is not counted twice)."""

    def __init__(self, band_s: float = 1.0) -> None:
        self.band_s = band_s
        self._own0: float | None = None
        self._wall0 = 0.0
        self.seconds = 0.0

    def now(self, own_s: float, wall_s: float) -> float:
        if self._own0 is None:
            self._own0, self._wall0 = own_s, wall_s
        own, wall = own_s - self._own0, wall_s - self._wall0
        if own - wall > self.band_s:
            self._wall0 = wall_s - (own - self.band_s)
        elif wall - own > self.band_s:
            self._own0 = own_s - (wall - self.band_s)
        self.seconds = max(self.seconds, own, wall)  # (never back: a clock may restart)
        return self.seconds


class TokenBucket:
    """`rate_per_s` tokens per second, at most `burst` saved up; starts full."""

    def __init__(self, rate_per_s: float, burst: float, now_s: float = 0.0) -> None:
        self.rate_per_s = rate_per_s
        self.burst = burst
        self.tokens = burst
        self._time_s = now_s

    def refill(self, now_s: float) -> float:
        """The tokens available at `now_s` (whole or not)."""
        elapsed = now_s - self._time_s
        if elapsed > 0.0:
            self.tokens = min(self.burst, self.tokens + elapsed * self.rate_per_s)
            self._time_s = now_s
        return self.tokens

    def take(self, now_s: float, n: float = 1.0) -> bool:
        if self.refill(now_s) >= n:
            self.tokens -= n
            return True
        return False


@dataclass
class Suppressed:
    """What a reason held back since its last text went out."""

    count: int
    level: str
    text: str  # the newest one


class NoticeLimiter:
    """One text per reason per `period_s`, at most `total_per_s` (burst `total_burst`) over all
    reasons; the rest counted (`suppressed_total`) and summarised by `summaries` (or in the
    next text of the same reason that goes out)."""

    def __init__(self, period_s: float = 1.0, total_per_s: float = 10.0, total_burst: int = 10,
                 max_reasons: int = 256) -> None:
        self.period_s = period_s
        self.max_reasons = max_reasons
        self._total = TokenBucket(total_per_s, total_burst)
        self._next_s: dict[str, float] = {}  # reason → when its next text may go out
        self.pending: dict[str, Suppressed] = {}  # reasons with texts held back (for `summaries`)
        self.suppressed_total = 0

    def admit(self, text: str, level: str, now_s: float, reason: str | None = None) -> str | None:
        """The text to send now (`text`, with the count of those held back of its reason since
        its last one appended), or None: held back and counted, to be summarised. A token of
        the reason and of the total is used when it goes out."""
        key = reason_of(text) if reason is None else reason
        next_s = self._next_s.get(key)
        if next_s is None and len(self._next_s) >= self.max_reasons:
            key = OVERFLOW_REASON
            next_s = self._next_s.get(key)
        if (next_s is None or now_s + _EARLY_S >= next_s) and self._total.take(now_s):
            self._next_s[key] = now_s + self.period_s
            held = self.pending.pop(key, None)
            return text if held is None else f"{text} (+{held.count} similar suppressed)"
        self.suppressed_total += 1
        held = self.pending.get(key)
        if held is None:
            self.pending[key] = Suppressed(1, level, text)
        else:
            held.count += 1
            held.level, held.text = level, text
        if next_s is None:  # (held back by the total only: due as soon as the total allows)
            self._next_s[key] = now_s
        return None

    def summaries(self, now_s: float, everything: bool = False) -> list[tuple[str, str]]:
        """(level, text) of the summaries due: each reason whose period has passed since its
        last text, while the total allows (`everything`: all of them, at the end of a run).
        Also forgets reasons quiet for a period (bounded memory)."""
        out: list[tuple[str, str]] = []
        for key, held in list(self.pending.items()):
            if not everything and (now_s + _EARLY_S < self._next_s.get(key, 0.0) or not self._total.take(now_s)):
                continue
            del self.pending[key]
            self._next_s[key] = now_s + self.period_s
            # (one held back: it goes out now, late; more: how many, and the newest)
            out.append((held.level, held.text if held.count == 1 else
                        f"{held.count} similar messages suppressed: {held.text}"))
        for key in [k for k, t in self._next_s.items() if t < now_s - self.period_s and k not in self.pending]:
            del self._next_s[key]
        return out
