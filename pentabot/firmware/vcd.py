"""Value-change-dump (VCD) reader and PWM measurement, for pin traces of the simavr harness.

Times are kept as integers in the file's own unit (`VcdTrace.timescale_s` seconds each), so
edge arithmetic is exact; helpers convert to seconds at the end.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path

from pentabot.errors import UsageError

_UNITS_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "ps": 1e-12, "fs": 1e-15}


@dataclass
class Signal:
    """One traced wire: the times (VCD units) at which it took each value ('0', '1', 'x', 'z')."""

    name: str
    times: list[int] = field(default_factory=list)
    values: list[str] = field(default_factory=list)

    def value_at(self, t: int) -> str:
        """The value in effect at time t (VCD units); 'x' before the first change."""
        i = bisect.bisect_right(self.times, t) - 1
        return self.values[i] if i >= 0 else "x"

    def edges(self, rising: bool, t_start: int = 0, t_end: int | None = None) -> list[int]:
        """Times in [t_start, t_end) where the wire went 0->1 (rising) or 1->0 (falling)."""
        want_prev, want_new = ("0", "1") if rising else ("1", "0")
        out = []
        for i in range(1, len(self.times)):
            t = self.times[i]
            if t < t_start or (t_end is not None and t >= t_end):
                continue
            if self.values[i] == want_new and self.values[i - 1] == want_prev:
                out.append(t)
        return out

    def last_change(self) -> int | None:
        """Time of the last recorded value change, or None if there is none."""
        return self.times[-1] if self.times else None


@dataclass
class VcdTrace:
    """A parsed VCD file: its time unit, its signals by name, and the last time stamp."""

    timescale_s: float
    signals: dict[str, Signal]
    end: int

    def __getitem__(self, name: str) -> Signal:
        try:
            return self.signals[name]
        except KeyError:
            raise UsageError(f"signal {name!r} not in the trace (has: {', '.join(sorted(self.signals))})") from None

    def to_units(self, t_s: float) -> int:
        """Seconds -> this trace's integer time units (rounded)."""
        return round(t_s / self.timescale_s)

    def to_s(self, t: int) -> float:
        """This trace's time units -> seconds."""
        return t * self.timescale_s


def _parse_timescale(text: str) -> float:
    text = text.replace(" ", "")
    digits = "".join(c for c in text if c.isdigit())
    unit = text[len(digits):]
    if not digits or unit not in _UNITS_S:
        raise UsageError(f"unreadable VCD $timescale {text!r}")
    return int(digits) * _UNITS_S[unit]


def parse_vcd(path: str | Path) -> VcdTrace:
    """Read a VCD file (1-bit and vector wires); raise UsageError if it is missing or malformed."""
    path = Path(path)
    try:
        tokens = path.read_text().split()
    except OSError as exc:
        raise UsageError(f"cannot read VCD file {path}: {exc.strerror}") from None
    timescale_s = 1e-9
    by_id: dict[str, Signal] = {}
    signals: dict[str, Signal] = {}
    t = 0
    i = 0
    n = len(tokens)
    in_header = True
    while i < n:
        tok = tokens[i]
        if in_header:
            if tok == "$timescale":
                j = tokens.index("$end", i)
                timescale_s = _parse_timescale("".join(tokens[i + 1 : j]))
                i = j + 1
                continue
            if tok == "$var":
                # $var wire 1 ! name $end
                j = tokens.index("$end", i)
                ident, name = tokens[i + 3], tokens[i + 4]
                sig = Signal(name)
                by_id[ident] = sig
                signals[name] = sig
                i = j + 1
                continue
            if tok == "$enddefinitions":
                in_header = False
                i = tokens.index("$end", i) + 1
                continue
            i += 1
            continue
        if tok in ("$dumpvars", "$end", "$dumpall", "$dumpon", "$dumpoff"):
            i += 1
            continue
        if tok.startswith("#"):
            t = int(tok[1:])
        elif tok[0] in "bBrR":
            ident = tokens[i + 1]
            _record(by_id, ident, t, tok[1:].lower())
            i += 1
        elif tok[0] in "01xXzZ":
            _record(by_id, tok[1:], t, tok[0].lower())
        else:
            raise UsageError(f"{path}: unexpected VCD token {tok!r}")
        i += 1
    return VcdTrace(timescale_s, signals, t)


def _record(by_id: dict[str, Signal], ident: str, t: int, value: str) -> None:
    sig = by_id.get(ident)
    if sig is None:
        return
    if sig.values and sig.values[-1] == value:
        return  # not a change
    if sig.times and sig.times[-1] == t:
        sig.values[-1] = value  # same instant: the last value wins
        if len(sig.values) > 1 and sig.values[-2] == value:
            sig.times.pop()
            sig.values.pop()
        return
    sig.times.append(t)
    sig.values.append(value)


@dataclass(frozen=True)
class PwmMeasurement:
    """A PWM wire's frequency and duty over whole periods (rising edge to rising edge)."""

    frequency_hz: float
    duty: float  # high time / period, 0..1
    period_s: float
    high_s: float
    periods: int


def measure_pwm(trace: VcdTrace, name: str, t_start_s: float, t_end_s: float) -> PwmMeasurement:
    """Mean frequency and duty of signal `name` over the whole periods inside the window.

    Raises UsageError when the window holds fewer than two rising edges (no whole period), which
    is what a constant-low or constant-high wire gives.
    """
    sig = trace[name]
    t0, t1 = trace.to_units(t_start_s), trace.to_units(t_end_s)
    rises = sig.edges(True, t0, t1)
    if len(rises) < 2:
        raise UsageError(f"{name}: fewer than two rising edges between {t_start_s:.6f} s and {t_end_s:.6f} s")
    falls = sig.edges(False, rises[0], rises[-1])
    periods = len(rises) - 1
    if len(falls) != periods:
        raise UsageError(f"{name}: {len(falls)} falling edges in {periods} periods: not a clean PWM wave")
    high = sum(f - r for r, f in zip(rises[:-1], falls, strict=False))
    span = rises[-1] - rises[0]
    period_s = trace.to_s(span) / periods
    return PwmMeasurement(
        frequency_hz=1.0 / period_s,
        duty=high / span,
        period_s=period_s,
        high_s=trace.to_s(high) / periods,
        periods=periods,
    )
