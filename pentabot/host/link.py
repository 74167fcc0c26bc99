"""The host's serial link to a Pentabot board (or the emulator / simavr behind a pty).

`BoardLink` opens the port with pyserial, handshakes (identify -> identify_reply, refusing a
firmware built from another protocol spec), sends set_duties, reads duties_acks, telemetry,
acks and NAKs in a background thread, keeps link statistics, and reconnects with exponential
backoff after an unplug. Used as a context manager it always leaves the coils off on exit.

    with BoardLink("/dev/ttyACM0") as link:        # connect() + handshake
        link.set_duties([0.2, -0.2, 0, 0, 0])      # feed the board's watchdog every period
        applied = link.latest_applied()            # the duties the board applied (duties_ack)
        sample = link.wait_telemetry(0.5)          # counters and faults, at the board's period
    # coils off here, whatever happened inside

What comes back (protocol 2): the board answers every accepted set_duties with a duties_ack
(18 bytes: the seq it answers, a clamped-channel mask and the five applied duties), and
refuses one with a nak (in_fault, stale_seq). Full telemetry (faults and counters) comes at
the configured telemetry period and on request, not per command. `set_duties_and_wait`
returns the DutiesAckSample of its own frame; `latest_applied()` is the newest applied-duty
report of either kind; `on_duties_ack(cb)` sees every ack.

Reconnection: a board that comes back under the same name (a USB board's /dev/ttyACM0, or
`pentabot emulate --link PATH`) needs nothing more; for one that comes back elsewhere (a new
pty), pass a callable as `port`: it is asked for the path at every (re)connect. A reconnect
never clears a latched fault: after a real unplug the board either reset (no fault) or its
watchdog latched comm_timeout, which `prepare_to_drive()` clears on purpose.

Threads: the caller's thread writes (set_duties, configure, ...); one reader thread owns the
reads, and while the link is down it also runs the reconnection (open + handshake), so there
is never more than one reader of the port.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import select
import stat
import termios
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import serial
import serial.tools.list_ports

from pentabot import protocol as proto
from pentabot.host.duty_check import DutyCrossCheck
from pentabot.host.link_errors import (
    BoardFaultError,
    CommandRefusedError,
    DutyMismatchError,
    LinkError,
    LinkLostError,
    NoAnswerError,
    NotASerialPortError,
    PortBusyError,
    PortNotFoundError,
    ProtocolMismatchError,
    VersionMismatchError,
)
from pentabot.host.link_stats import LinkStats, LinkStatsSnapshot
import contextlib

log = logging.getLogger(__name__)

PortSpec = str | Callable[[], str]

DEFAULT_BAUD = 115200
# An Arduino Mega resets when the port opens (DTR) and its bootloader waits ~1 s first.
DEFAULT_HANDSHAKE_TIMEOUT_S = 3.0
IDENTIFY_RETRY_S = 0.25
READ_TIMEOUT_S = 0.05  # the reader wakes this often to notice close()
WRITE_TIMEOUT_S = 0.5  # a port that cannot take 64 bytes in this long is treated as lost


# (bit value, name) of every spec.yaml fault flag, and their union: built once (iterating an
# IntFlag is slow, and the control loop asks about every telemetry it gets)
_FAULT_BITS = tuple((int(f.value), str(f.name).lower()) for f in proto.FaultFlags)
_KNOWN_FAULTS = sum(v for v, _ in _FAULT_BITS)


def fault_names(flags: int) -> list[str]:
    """The names (spec.yaml fault_flags) of the bits set in `flags`; unknown bits as bit<N>."""
    if not flags:
        return []
    names = [name for value, name in _FAULT_BITS if flags & value]
    names += [f"bit{b}" for b in range(16) if flags & ~_KNOWN_FAULTS & (1 << b)]
    return names


def reset_cause_names(flags: int) -> list[str]:
    """The names (spec.yaml reset_cause) of the bits set in `flags`."""
    return [str(f.name).lower() for f in proto.ResetCause if flags & f.value]


def nak_name(code: int) -> str:
    """The spec.yaml nak_code name of `code`, or `code<N>` for one this host does not know."""
    try:
        return proto.NakCode(code).name.lower()
    except ValueError:
        return f"code{code}"


def duties_to_counts(duties: Sequence[float], channels: int, pwm_top: int) -> tuple[tuple[int, ...], int]:
    """Signed duties in [-1, 1] (up to `channels` of them; missing channels are 0) -> PWM counts.

    Returns (counts, n_clamped): values outside [-1, 1] are clipped and counted; NaN or inf
    raises ValueError, since no sane duty can be made of it.
    """
    # plain floats, one pass: for five values, numpy's per-call overhead is most of the cost (every cycle)
    d = duties.ravel().tolist() if isinstance(duties, np.ndarray) else [float(x) for x in np.ravel(duties)]
    if not d or len(d) > channels:
        raise ValueError(f"expected 1..{channels} duties (one per channel), got {len(d)}")
    out: list[int] = []
    n_clamped = 0
    for x in d:
        if not -1.0 <= x <= 1.0:   # NaN fails this too
            if not math.isfinite(x):
                raise ValueError(f"duties must be finite numbers in [-1, 1], got {d}")
            n_clamped += 1
            x = 1.0 if x > 0 else -1.0
        out.append(round(x * pwm_top))   # round() rounds halves to even, as np.rint does
    if len(d) < channels:
        out += [0] * (channels - len(d))
    return tuple(out), n_clamped


class _AppliedDuties:
    """What both board reports of the applied duties offer (their `msg.applied` in counts)."""

    msg: Any
    pwm_top: int

    @property
    def applied_duty(self) -> np.ndarray:
        """Applied duty per channel in [-1, 1] (sign = direction)."""
        return np.asarray(self.msg.applied, dtype=float) / self.pwm_top

    @property
    def coils_off(self) -> bool:
        return not any(self.msg.applied)


@dataclass(frozen=True)
class TelemetrySample(_AppliedDuties):
    """One telemetry frame and when the host received it (time.perf_counter() seconds)."""

    msg: proto.Telemetry
    t_host_s: float
    pwm_top: int = proto.PWM_TOP

    @property
    def faults(self) -> int:
        return self.msg.faults

    def fault_names(self) -> list[str]:
        return fault_names(self.msg.faults)

    def line(self) -> str:
        """One human-readable line (for `pentabot board watch`)."""
        m = self.msg
        duty = " ".join(f"{d:+.3f}" for d in self.applied_duty)
        faults = ",".join(self.fault_names()) or "-"
        return (
            f"t={m.uptime_ms / 1e3:9.3f}s duty[{duty}] faults={faults} good={m.good_frames} "
            f"crc={m.crc_errors} framing={m.framing_errors} unknown={m.unknown_messages} "
            f"overruns={m.overruns} clamped={m.clamped} txdrop={m.tx_dropped} "
            f"seq={m.last_seq} loop_max={m.worst_loop_us}us"
        )


@dataclass(frozen=True)
class DutiesAckSample(_AppliedDuties):
    """One duties_ack (the board applied a set_duties) and when the host received it.

    An ack is only sent for an accepted command, so no fault was latched when it was applied:
    `faults` is 0 (faults that latch later come with telemetry and NAKs).
    """

    msg: proto.DutiesAck
    t_host_s: float
    pwm_top: int = proto.PWM_TOP

    @property
    def seq(self) -> int:
        """seq of the set_duties frame this answers."""
        return self.msg.acked_seq

    @property
    def faults(self) -> int:
        return 0

    def fault_names(self) -> list[str]:
        return []

    @property
    def clamped_channels(self) -> list[int]:
        """Channels the board clamped to its duty limit in this command."""
        return [ch for ch in range(len(self.msg.applied)) if self.msg.clamped_mask & (1 << ch)]


AppliedSample = DutiesAckSample | TelemetrySample


class _Waiter:
    """One outstanding request: set by the reader when its answer (or a NAK) arrives."""

    def __init__(self, kind: str, seq: int):
        self.kind = kind
        self.seq = seq
        self.event = threading.Event()
        self.reply: proto.Message | None = None

    def resolve(self, reply: proto.Message) -> None:
        self.reply = reply
        self.event.set()


class BoardLink:
    """A serial link to one Pentabot board; see the module docstring for the threading model.

    port: a device path, or a callable returning one (called at every (re)connect, so an
        emulator restarted on a new pty can be found again).
    baud: serial baud rate (ignored by ptys).
    handshake_timeout_s: how long connect() waits for identify_reply (covers the Arduino's
        reset-on-open bootloader delay).
    auto_reconnect: after a serial error, reopen + handshake in the background with backoff
        (backoff_initial_s doubling up to backoff_max_s) for at most reconnect_timeout_s.
    host_version / host_spec_hash: the protocol this host speaks (defaults: the generated
        module's); only a test of the refusal passes others.
    """

    def __init__(
        self,
        port: PortSpec,
        baud: int = DEFAULT_BAUD,
        *,
        handshake_timeout_s: float = DEFAULT_HANDSHAKE_TIMEOUT_S,
        auto_reconnect: bool = True,
        reconnect_timeout_s: float = 10.0,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 1.0,
        host_version: tuple[int, int] | None = None,
        host_spec_hash: int | None = None,
    ):
        self._port_spec = port
        self.port = port if isinstance(port, str) else "<port from callback>"
        self.baud = int(baud)
        self.handshake_timeout_s = float(handshake_timeout_s)
        self.auto_reconnect = auto_reconnect
        self.reconnect_timeout_s = float(reconnect_timeout_s)
        self.backoff_initial_s = float(backoff_initial_s)
        self.backoff_max_s = float(backoff_max_s)
        major, minor = host_version if host_version else proto.PROTOCOL_VERSION
        self.host_version: tuple[int, int] = (int(major), int(minor))
        self.host_spec_hash = proto.SPEC_HASH if host_spec_hash is None else int(host_spec_hash)

        self.stats = LinkStats()
        self.identity: proto.IdentifyReply | None = None
        self._ser: serial.Serial | None = None
        self._decoder = proto.FrameDecoder()
        self._seq = 0
        self._write_lock = threading.RLock()  # _request holds it across _send
        self._cv = threading.Condition()  # guards the fields below and signals changes
        self._state = "closed"  # closed | up | down (reconnecting) | lost
        self._lost_reason = ""
        self._closing = False
        self._io_failed = False
        self._latest: TelemetrySample | None = None
        self._latest_ack: DutiesAckSample | None = None
        self._telemetry_count = 0
        self._last_nak: proto.Nak | None = None
        self._board_faults = 0
        self._waiters: list[_Waiter] = []
        self._rtt_pending: dict[int, float] = {}
        self._reader: threading.Thread | None = None
        self._on_telemetry: list[Callable[[TelemetrySample], None]] = []
        self._on_duties_ack: list[Callable[[DutiesAckSample], None]] = []
        # what the board reports applied vs what this host sent (another writer, a replay, a reset)
        self._duty_check = DutyCrossCheck(proto.CHANNELS, proto.PWM_TOP)

    # ---- lifecycle --------------------------------------------------------------------
    def connect(self) -> proto.IdentifyReply:
        """Open the port and handshake; returns the board's identify_reply.

        Raises PortNotFoundError, PortBusyError, NoAnswerError or VersionMismatchError.
        """
        if self._state == "up":
            assert self.identity is not None
            return self.identity
        if self._reader is not None and self._reader.is_alive():
            return self.reconnect()  # the reader is already reconnecting: never open twice
        with self._cv:
            self._closing = False
        self._open_and_handshake(time.monotonic() + self.handshake_timeout_s)
        self._start_reader()
        assert self.identity is not None
        return self.identity

    def close(self) -> None:
        """Stop the reader and close the port (does not touch the coils: see stop())."""
        with self._cv:
            self._closing = True
            self._state = "closed"
            for w in self._waiters:
                w.event.set()
            self._cv.notify_all()
        ser = self._ser
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.cancel_read()
        reader = self._reader
        if reader is not None and reader is not threading.current_thread():
            reader.join(timeout=2.0)
        self._reader = None
        self._close_port()

    def __enter__(self) -> BoardLink:
        self.connect()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if self._state == "up":
                try:
                    if exc_type is not None and exc_type is not KeyboardInterrupt:
                        # an error inside the block: latch a fault so nothing re-applies duties
                        # until someone clears it on purpose
                        self.emergency_stop()
                    else:
                        self.stop()
                except LinkError as err:
                    log.warning("could not switch the coils off on exit (%s); the board's "
                                "watchdog switches them off", err)
        finally:
            self.close()

    @property
    def connected(self) -> bool:
        return self._state == "up"

    @property
    def state(self) -> str:
        """closed, up, down (reconnecting) or lost (gave up reconnecting)."""
        return self._state

    @property
    def pwm_top(self) -> int:
        return self.identity.pwm_top if self.identity and self.identity.pwm_top else proto.PWM_TOP

    @property
    def channels(self) -> int:
        return self.identity.channels if self.identity and self.identity.channels else proto.CHANNELS

    # ---- commands ---------------------------------------------------------------------
    def set_duties(self, duties: Sequence[float]) -> int:
        """Command every channel: signed duty in [-1, 1] per channel (fewer than 5: rest 0).

        Non-blocking (one frame written); the board answers with a duties_ack (see
        latest_applied()), or a NAK in_fault while a fault is latched (see
        latest_telemetry().fault_names()). Feeds the board's communication watchdog, so call
        it at least every watchdog timeout. Returns the frame's sequence number. Raises
        LinkLostError while the link is down.
        """
        counts, n_clamped = duties_to_counts(duties, self.channels, self.pwm_top)
        if n_clamped:
            self.stats.add(duties_clamped=n_clamped)
        return self._send(proto.SetDuties(duties=counts), rtt=True)

    def set_duties_and_wait(self, duties: Sequence[float], timeout_s: float = 0.5) -> DutiesAckSample:
        """set_duties, then block until the duties_ack answering that very frame arrives.

        The synchronous round trip (what `pentabot bench link` times). Raises
        CommandRefusedError if the board NAKs it (in_fault, stale_seq), NoAnswerError on timeout.
        """
        counts, n_clamped = duties_to_counts(duties, self.channels, self.pwm_top)
        if n_clamped:
            self.stats.add(duties_clamped=n_clamped)
        return self._set_and_wait(counts, timeout_s)

    def set_counts(self, counts: Sequence[int]) -> int:
        """Like set_duties, in raw PWM counts (the board clamps them to its duty limit)."""
        c = [int(x) for x in counts] + [0] * (self.channels - len(counts))
        return self._send(proto.SetDuties(duties=tuple(c)), rtt=True)

    def _set_and_wait(self, counts: tuple[int, ...], timeout_s: float) -> DutiesAckSample:
        reply = self._request(proto.SetDuties(duties=counts), "duties_ack", timeout_s, rtt=True)
        assert isinstance(reply, proto.DutiesAck)
        latest = self._latest_ack
        if latest is not None and latest.msg is reply:
            return latest
        return DutiesAckSample(reply, time.perf_counter(), self.pwm_top)

    def identify(self, timeout_s: float = 1.0) -> proto.IdentifyReply:
        """Ask the board who it is again (the handshake already did once: see `identity`)."""
        reply = self._request(proto.Identify(), "identify", timeout_s)
        assert isinstance(reply, proto.IdentifyReply)
        return reply

    def configure(
        self,
        watchdog_timeout_ms: int | None = None,
        telemetry_period_ms: int | None = None,
        duty_limit: float | None = None,
        timeout_s: float = 1.0,
    ) -> proto.ConfigureAck:
        """Change the board's settings; None keeps the value in effect (from identify).

        duty_limit is a fraction of full drive in [0, 1]. Returns the settings in effect.
        Raises CommandRefusedError (NAK bad_value) if a value is out of range: nothing changed.
        """
        cur = self.identity or proto.IdentifyReply(
            watchdog_timeout_ms=proto.DEFAULT_WATCHDOG_TIMEOUT_MS,
            telemetry_period_ms=proto.DEFAULT_TELEMETRY_PERIOD_MS,
            duty_limit=proto.PWM_TOP,
        )
        limit = cur.duty_limit if duty_limit is None else int(round(float(duty_limit) * self.pwm_top))
        msg = proto.Configure(
            watchdog_timeout_ms=cur.watchdog_timeout_ms if watchdog_timeout_ms is None else int(watchdog_timeout_ms),
            telemetry_period_ms=cur.telemetry_period_ms if telemetry_period_ms is None else int(telemetry_period_ms),
            duty_limit=limit,
        )
        for f in msg.FIELDS:  # say what is wrong here instead of a bare NAK from the board
            value = getattr(msg, f.name)
            if f.range and not f.range[0] <= value <= f.range[1]:
                raise ValueError(f"configure: {f.name}={value} {f.unit} is outside {f.range[0]}..{f.range[1]}")
        reply = self._request(msg, "configure", timeout_s)
        assert isinstance(reply, proto.ConfigureAck)
        if self.identity is not None:
            self.identity = replace(
                self.identity,
                watchdog_timeout_ms=reply.watchdog_timeout_ms,
                telemetry_period_ms=reply.telemetry_period_ms,
                duty_limit=reply.duty_limit,
            )
        return reply

    def emergency_stop(self, timeout_s: float = 0.5) -> proto.Ack:
        """Every coil off at once and latch the emergency_stop fault (clear_fault to resume)."""
        reply = self._request(proto.EmergencyStop(), "ack", timeout_s)
        assert isinstance(reply, proto.Ack)
        return reply

    def clear_fault(self, timeout_s: float = 0.5) -> proto.Ack:
        """Clear the latched faults; coils stay off until the next set_duties."""
        reply = self._request(proto.ClearFault(), "ack", timeout_s)
        assert isinstance(reply, proto.Ack)
        return reply

    def request_telemetry(self) -> int:
        """Ask for one telemetry frame now (does not feed the watchdog); returns its seq."""
        return self._send(proto.RequestTelemetry())

    def write_raw(self, data: bytes) -> None:
        """Write bytes as they are (bring-up and tests: garbage injection, hand-made frames)."""
        if self._state != "up" or self._ser is None:
            raise LinkLostError(self.port, self._lost_reason or f"link is {self._state}")
        with self._write_lock:
            try:
                self._ser.write(bytes(data))
            except (serial.SerialException, OSError) as exc:
                raise LinkLostError(self.port, f"write failed: {exc}") from None
        self.stats.add(bytes_sent=len(data))

    def stop(self, timeout_s: float = 0.5) -> bool:
        """Coils off: zero duties, and confirm from telemetry that every applied duty is 0.

        Returns True once the board confirmed; False if no confirmation came (then the
        board's watchdog switches them off within its timeout). Latches no fault; a board
        already in fault refuses the command, and its coils are off anyway (confirmed too).
        """
        try:
            return self.set_duties_and_wait([0.0] * self.channels, timeout_s).coils_off
        except CommandRefusedError:
            pass
        except NoAnswerError:
            return False
        try:
            return self.wait_telemetry(timeout_s, request=True).coils_off
        except LinkError:
            return False

    def prepare_to_drive(self, clear_any: bool = False, timeout_s: float = 1.0) -> list[str]:
        """Make the board ready for set_duties; returns the names of the faults it cleared.

        A lone comm_timeout is what every earlier session leaves behind (its host went quiet,
        the watchdog tripped), so it is cleared. Any other latched fault (emergency_stop,
        loop_overrun, internal) raises BoardFaultError unless clear_any is set: someone
        should look at it first.
        """
        flags = self.wait_telemetry(timeout_s, request=True).faults
        if not flags:
            return []
        if flags != proto.FaultFlags.COMM_TIMEOUT and not clear_any:
            raise BoardFaultError(flags, fault_names(flags), "not driving")
        ack = self.clear_fault(timeout_s)
        if ack.faults:
            raise BoardFaultError(ack.faults, fault_names(ack.faults), "clear_fault left")
        return fault_names(flags)

    @property
    def duty_mismatch(self) -> str | None:
        """Why the board's reported applied duties do not fit what this host sent, or None.

        Set by the reader on the first report that no frame of this host explains (another
        writer on the port, a replayed frame, a board that reset); kept until the next
        handshake. The control loop stops on it (coils off, stop reason duty_mismatch).
        """
        return self._duty_check.mismatch

    @property
    def unconfirmed_s(self) -> float:
        """How long ago the oldest frame the board has not confirmed yet (by a duties_ack or a
        telemetry naming it or a later one) was sent, s; 0 when all are. About a round trip on a
        healthy link; a board that stopped answering, or fell behind (a simulator slower than
        the wall clock), lets it grow: the control loop stops on it (link_stall)."""
        return self._duty_check.oldest_unconfirmed_s()

    def check_applied(self) -> None:
        """Raise DutyMismatchError if the board reported duties this host did not command."""
        detail = self._duty_check.mismatch
        if detail:
            raise DutyMismatchError(self.port, detail)

    @property
    def faults(self) -> int:
        """The board's latched fault bits as last reported (telemetry or ack), 0 if none."""
        return self._board_faults

    def check_fault(self, context: str = "") -> None:
        """Raise BoardFaultError if the board last reported a latched fault."""
        flags = self._board_faults
        if flags:
            raise BoardFaultError(flags, fault_names(flags), context)

    # ---- telemetry and statistics -----------------------------------------------------
    def latest_telemetry(self) -> TelemetrySample | None:
        """The last telemetry received (None before the first); never blocks."""
        return self._latest

    def latest_duties_ack(self) -> DutiesAckSample | None:
        """The last duties_ack received (None before the first); never blocks."""
        return self._latest_ack

    def latest_applied(self) -> AppliedSample | None:
        """The newest report of the duties the board applies: a duties_ack or a telemetry
        frame, whichever came last (both have applied_duty); None before the first."""
        ack, tele = self._latest_ack, self._latest
        if ack is None or (tele is not None and tele.t_host_s > ack.t_host_s):
            return tele
        return ack

    def wait_telemetry(self, timeout_s: float = 1.0, request: bool = False) -> TelemetrySample:
        """Block until a telemetry frame newer than the call arrives (optionally asking for
        one first); raises LinkLostError if none comes within timeout_s."""
        with self._cv:
            n0 = self._telemetry_count
        if request:
            self.request_telemetry()
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while self._telemetry_count == n0:
                left = deadline - time.monotonic()
                if left <= 0 or self._state in ("closed", "lost"):
                    break
                self._cv.wait(left)
            if self._telemetry_count == n0:
                raise LinkLostError(self.port, self._lost_reason or f"no telemetry within {timeout_s:.2f} s")
            assert self._latest is not None
            return self._latest

    def on_telemetry(self, callback: Callable[[TelemetrySample], None]) -> None:
        """Call `callback(sample)` from the reader thread for every telemetry frame."""
        self._on_telemetry.append(callback)

    def on_duties_ack(self, callback: Callable[[DutiesAckSample], None]) -> None:
        """Call `callback(sample)` from the reader thread for every duties_ack."""
        self._on_duties_ack.append(callback)

    @property
    def last_nak(self) -> proto.Nak | None:
        return self._last_nak

    def link_stats(self) -> LinkStatsSnapshot:
        """Host-side counters and round-trip percentiles (see LinkStatsSnapshot)."""
        return self.stats.snapshot()

    # ---- reconnection -----------------------------------------------------------------
    def reconnect(self, timeout_s: float | None = None) -> proto.IdentifyReply:
        """Make sure the link is up again, waiting for (or running) the reconnection.

        Raises LinkLostError if it is not back within timeout_s (default reconnect_timeout_s).
        """
        timeout_s = self.reconnect_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while self._state == "down" and self._reader is not None and self._reader.is_alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LinkLostError(self.port, f"not reconnected within {timeout_s:.1f} s")
                self._cv.wait(left)
            if self._state == "up":
                assert self.identity is not None
                return self.identity
            if self._closing:
                raise LinkLostError(self.port, "the link was closed")
        # nobody is reconnecting (auto_reconnect off, or it gave up): do it here
        self._join_reader()
        self._reconnect_with_backoff(deadline)
        if self._state != "up":
            raise LinkLostError(self.port, self._lost_reason)
        self.stats.add(reconnects=1)
        self._start_reader()
        assert self.identity is not None
        return self.identity

    # ---- internals: port, handshake ---------------------------------------------------
    def _resolve_port(self) -> str:
        port = self._port_spec() if callable(self._port_spec) else self._port_spec
        self.port = str(port)
        return self.port

    def _open(self) -> serial.Serial:
        port = self._resolve_port()
        _check_port_path(port)
        if not 50 <= self.baud <= 4_000_000:
            raise PortBusyError(port, f"baud rate {self.baud} is not one a serial port can be set to (50..4000000)")
        try:
            ser = serial.Serial(
                port, self.baud, timeout=READ_TIMEOUT_S, write_timeout=WRITE_TIMEOUT_S, exclusive=True
            )
        except serial.SerialException as exc:
            if getattr(exc, "errno", None) in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
                raise PortNotFoundError(port, list_serial_ports()) from None
            if getattr(exc, "errno", None) == errno.ENOTTY or "Inappropriate ioctl" in str(exc):
                raise NotASerialPortError(port, "a device that is not a terminal") from None
            raise PortBusyError(port, str(exc)) from None
        except termios.error:
            raise NotASerialPortError(port, "a device that is not a terminal") from None
        except ValueError as exc:
            raise PortBusyError(port, f"bad settings: {exc}") from None
        except OSError as exc:
            if exc.errno == errno.ENOTTY:
                raise NotASerialPortError(port, "a device that is not a terminal") from None
            raise PortBusyError(port, str(exc)) from None
        return ser

    def _close_port(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.close()

    def _open_and_handshake(self, deadline: float) -> None:
        """Open the port and run identify -> identify_reply in this thread (no reader runs)."""
        self._close_port()
        ser = self._open()
        self._ser = ser
        self._decoder.reset()
        self._decoder.last_error = ""
        self._duty_check.reset(proto.PWM_TOP, proto.CHANNELS)
        with self._cv:
            self._io_failed = False
            self._rtt_pending.clear()
        try:
            with contextlib.suppress(Exception):
                ser.reset_input_buffer()
            reply = self._handshake(ser, deadline)
            self._check_version(reply)
        except BaseException:
            self._close_port()
            raise
        self.identity = reply
        self._duty_check.set_board(reply.channels or proto.CHANNELS, reply.duty_limit or proto.PWM_TOP)
        self._duty_check.arm()
        with self._cv:
            if self._closing:  # close() was called while this thread was handshaking
                self._close_port()
                raise LinkLostError(self.port, "the link was closed")
            self._state = "up"
            self._lost_reason = ""
            self._cv.notify_all()

    def _handshake(self, ser: serial.Serial, deadline: float) -> proto.IdentifyReply:
        got: list[proto.IdentifyReply] = []
        next_ask = 0.0
        t_start = time.monotonic()
        while True:
            now = time.monotonic()
            if self._closing:
                raise LinkLostError(self.port, "the link was closed")
            if now >= deadline:
                mismatch = self._protocol_mismatch()
                if mismatch:
                    raise ProtocolMismatchError(self.port, mismatch)
                raise NoAnswerError(self.port, now - t_start, self.baud, self._silence_detail())
            if now >= next_ask:
                # a leading 0x00 ends any half-received frame on the board side
                self._write_frame(ser, proto.Identify(), prefix=b"\x00")
                next_ask = now + IDENTIFY_RETRY_S
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise NoAnswerError(self.port, time.monotonic() - t_start, self.baud, f"read failed: {exc}") from None
            if data:
                for _seq, msg in self._feed(data):
                    if isinstance(msg, proto.IdentifyReply):
                        got.append(msg)
                    else:
                        self._dispatch(msg)
                if got:
                    return got[-1]

    def _protocol_mismatch(self) -> str:
        """What shows that the board speaks another spec (well-formed frames this host cannot
        accept: an identify_reply of another length, consistently wrong CRCs), or ''."""
        c = self._decoder.counters
        last = self._decoder.last_error
        if c.length_errors or c.unknown_messages:
            return f"its answer was {last}" if last else "its answer has another layout"
        if c.crc_errors >= 2 and c.framing_errors == 0 and c.good_frames == 0:
            return (f"{c.crc_errors} well-formed frames came back, every one with a CRC this host does not "
                    f"compute ({last})")
        return ""

    def _silence_detail(self) -> str:
        s = self.stats.snapshot()
        if s.bytes_received == 0:
            return "not one byte came back"
        return (f"{s.bytes_received} bytes came back but no valid identify_reply "
                f"({s.crc_errors} CRC errors, {s.framing_errors} framing errors: wrong baud rate?)")

    def _check_version(self, reply: proto.IdentifyReply) -> None:
        board_v = (reply.protocol_major, reply.protocol_minor)
        host_v = self.host_version
        if board_v[0] != host_v[0]:
            reason = "the major versions differ (incompatible message layouts)"
        elif reply.spec_hash != self.host_spec_hash:
            if board_v == host_v:
                reason = "same version number but the spec content differs (one side was built from an edited spec)"
            else:
                reason = "the minor versions differ and this host only drives firmware built from its own spec"
        else:
            return
        raise VersionMismatchError(board_v, reply.spec_hash, host_v, self.host_spec_hash, reason)

    # ---- internals: reader thread, reconnection ---------------------------------------
    def _start_reader(self) -> None:
        self._reader = threading.Thread(target=self._reader_main, name=f"BoardLink-reader({self.port})", daemon=True)
        self._reader.start()

    def _join_reader(self) -> None:
        reader = self._reader
        if reader is not None and reader is not threading.current_thread():
            reader.join(timeout=2.0)
        self._reader = None

    def _reader_main(self) -> None:
        while not self._closing:
            ser = self._ser
            try:
                if ser is None or self._io_failed:
                    raise serial.SerialException("port closed after a write error")
                data = _read_available(ser)
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                # TypeError/AttributeError: pyserial racing a close() on its fd
                if self._closing:
                    break
                self._link_down(f"serial error: {exc}")
                if not self.auto_reconnect:
                    with self._cv:
                        self._state = "lost"
                        self._cv.notify_all()
                    return
                self._reconnect_with_backoff(time.monotonic() + self.reconnect_timeout_s)
                if self._state != "up":
                    return
                self.stats.add(reconnects=1)
                continue
            if data:
                for _seq, msg in self._feed(data):
                    self._dispatch(msg)

    def _link_down(self, reason: str) -> None:
        log.warning("link to %s down: %s", self.port, reason)
        with self._cv:
            if self._state == "up":
                self._state = "down"
            self._lost_reason = reason
            for w in self._waiters:
                w.event.set()  # their requests will not be answered now
            self._cv.notify_all()
        self._close_port()

    def _reconnect_with_backoff(self, deadline: float) -> None:
        """Reopen + handshake until it works, the deadline passes, or close() is called.

        The coils are off meanwhile: the board's watchdog tripped when the host went quiet.
        """
        with self._cv:
            if self._state != "up":
                self._state = "down"
                self._cv.notify_all()
        delay = self.backoff_initial_s
        last = self._lost_reason
        while not self._closing:
            try:
                self._open_and_handshake(min(deadline, time.monotonic() + self.handshake_timeout_s))
                log.info("link to %s back up", self.port)
                return
            except VersionMismatchError as exc:  # someone flashed other firmware: retrying cannot help
                last = str(exc)
                break
            except LinkError as exc:
                last = str(exc)
            left = deadline - time.monotonic()
            if left <= 0:
                break
            time.sleep(min(delay, left))
            delay = min(delay * 2.0, self.backoff_max_s)
        with self._cv:
            self._state = "closed" if self._closing else "lost"
            self._lost_reason = f"gave up reconnecting ({last})"
            self._cv.notify_all()

    # ---- internals: frames ------------------------------------------------------------
    def _feed(self, data: bytes) -> list[tuple[int, proto.Message]]:
        frames = self._decoder.feed(data)
        c = self._decoder.counters
        self.stats.add_received(len(data), len(frames), c.crc_errors, c.framing_errors + c.length_errors,
                                c.unknown_messages)
        return frames

    def _dispatch(self, msg: proto.Message) -> None:
        now = time.perf_counter()
        if isinstance(msg, proto.DutiesAck):
            self._on_ack(msg, now)
            return
        if isinstance(msg, proto.Telemetry):
            sample = TelemetrySample(msg, now, self.pwm_top)
            with self._cv:
                self._latest = sample
                self._board_faults = msg.faults
                self._telemetry_count += 1
                self._cv.notify_all()
            self._duty_check.report(msg.last_seq, msg.applied, msg.faults, msg.uptime_ms)
            self._resolve(lambda w: w.kind == "telemetry" and w.seq == msg.last_seq, msg)
            self._call(self._on_telemetry, sample)
            return
        if isinstance(msg, proto.Nak):
            self.stats.add_nak(nak_name(msg.code))
            self._last_nak = msg
            self._resolve(lambda w: w.seq == msg.refers_seq, msg)
        elif isinstance(msg, proto.Ack):
            self._board_faults = msg.faults
            self._resolve(lambda w: w.kind == "ack" and w.seq == msg.acked_seq, msg)
        elif isinstance(msg, proto.ConfigureAck):
            self._resolve(lambda w: w.kind == "configure", msg)
        elif isinstance(msg, proto.IdentifyReply):
            self._resolve(lambda w: w.kind == "identify", msg)
        else:
            log.debug("ignoring unexpected %s from the board", msg.NAME)

    def _on_ack(self, msg: proto.DutiesAck, now: float) -> None:
        sample = DutiesAckSample(msg, now, self.pwm_top)
        with self._cv:
            t_sent = self._rtt_pending.pop(msg.acked_seq, None)
            self._latest_ack = sample
            self._board_faults = 0  # it applied the command: nothing was latched
            self._cv.notify_all()
        self.stats.add_ack(None if t_sent is None else now - t_sent)
        self._duty_check.report(msg.acked_seq, msg.applied)
        self._resolve(lambda w: w.kind == "duties_ack" and w.seq == msg.acked_seq, msg)
        self._call(self._on_duties_ack, sample)

    @staticmethod
    def _call(callbacks: list[Callable[[Any], None]], sample: Any) -> None:
        for cb in callbacks:
            try:
                cb(sample)
            except Exception:  # a bad callback must not kill the reader
                log.exception("link callback failed")

    def _resolve(self, match: Callable[[_Waiter], bool], msg: proto.Message) -> None:
        if not self._waiters:
            # nobody waits (every reply of the control loop's set_duties): no lock to take. A
            # request adds its waiter before its frame goes out, so its answer finds it here.
            return
        with self._cv:
            for w in self._waiters:
                if not w.event.is_set() and match(w):
                    w.resolve(msg)
                    break

    def _send(self, msg: proto.Message, rtt: bool = False) -> int:
        if self._state != "up" or self._ser is None:
            self.stats.add(sends_dropped=1)
            raise LinkLostError(self.port, self._lost_reason or f"link is {self._state}")
        return self._write_frame(self._ser, msg, rtt=rtt)

    def _write_frame(self, ser: serial.Serial, msg: proto.Message, rtt: bool = False, prefix: bytes = b"") -> int:
        with self._write_lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFF
            frame = prefix + proto.encode(msg, seq)
            self._record_sent(msg, seq)
            if rtt:
                with self._cv:
                    self._rtt_pending[seq] = time.perf_counter()
            else:
                with self._cv:
                    self._rtt_pending.pop(seq, None)  # an old set_duties with this seq is stale now
            try:
                _write_all(ser, frame)
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                with self._cv:
                    self._io_failed = True
                with contextlib.suppress(Exception):
                    ser.cancel_read()  # wake the reader, which handles the reconnection
                raise LinkLostError(self.port, f"write failed: {exc}") from None
        self.stats.add_sent(len(frame), isinstance(msg, proto.SetDuties))
        return seq

    def _record_sent(self, msg: proto.Message, seq: int) -> None:
        """Tell the cross-check what this frame leaves applied on the board."""
        if isinstance(msg, proto.SetDuties):
            self._duty_check.sent(seq, msg.duties)
        elif isinstance(msg, (proto.EmergencyStop, proto.ClearFault)):
            self._duty_check.sent(seq, zeroes=True)
        elif isinstance(msg, proto.Configure):
            self._duty_check.sent(seq, duty_limit=msg.duty_limit)
        else:
            self._duty_check.sent(seq)

    def _request(self, msg: proto.Message, kind: str, timeout_s: float, rtt: bool = False) -> proto.Message:
        """Send `msg` and wait for its answer of `kind` (or a NAK naming its seq)."""
        with self._write_lock:  # reserve the seq the frame will carry
            seq = self._seq
            waiter = _Waiter(kind, seq)
            with self._cv:
                self._waiters.append(waiter)
            try:
                self._send(msg, rtt=rtt)
            except BaseException:
                with self._cv:
                    self._waiters.remove(waiter)
                raise
        try:
            if not waiter.event.wait(timeout_s):
                raise NoAnswerError(self.port, timeout_s, self.baud, f"no answer to {msg.NAME}")
        finally:
            with self._cv:
                if waiter in self._waiters:
                    self._waiters.remove(waiter)
        reply = waiter.reply
        if reply is None:
            raise LinkLostError(self.port, self._lost_reason or "link closed while waiting for an answer")
        if isinstance(reply, proto.Nak):
            raise CommandRefusedError(msg.NAME, reply.code, nak_name(reply.code), self._refusal_detail(reply.code))
        return reply

    def _refusal_detail(self, code: int) -> str:
        """What to tell the user beside a NAK: for in_fault, which faults the board last reported."""
        if nak_name(code) != "in_fault":
            return ""
        flags = self._board_faults
        what = ", ".join(fault_names(flags)) if flags else "not yet reported"
        return f"latched: {what}; clear it with `pentabot board clear --port PORT` or BoardLink.clear_fault()"


def _read_available(ser: serial.Serial, timeout_s: float = READ_TIMEOUT_S) -> bytes:
    """What the port has, waiting up to `timeout_s` for the first byte; b"" when nothing came
    (or cancel_read() woke it). Not pyserial's read(in_waiting): that is an ioctl, a Timeout
    object, a select, a read and two copies per call, for what is one small reply per control
    cycle, read by the reader thread on the control loop's CPU (~18 % of it at 1 kHz on a slow
    machine). Ports without pyserial's POSIX abort pipe (URLs) go through pyserial's read.
    Raises serial.SerialException (OSError, PortNotOpenError) as pyserial's read does."""
    abort = getattr(ser, "pipe_abort_read_r", None)
    if abort is None:   # a URL's port, or a closed one (pyserial's read raises PortNotOpenError)
        return ser.read(max(1, ser.in_waiting)) if ser.is_open else ser.read(1)
    fd = ser.fileno()
    ready = select.select((fd, abort), (), (), timeout_s)[0]
    if not ready:
        return b""
    if abort in ready:   # cancel_read(): a writer saw the port fail
        os.read(abort, 1000)
        return b""
    try:
        data = os.read(fd, 4096)
    except BlockingIOError:
        return b""
    except OSError as exc:
        raise serial.SerialException(f"read failed: {exc}") from None
    if not data:   # as pyserial: readable but empty is a port that went away
        raise serial.SerialException("device reports readiness to read but returned no data "
                                     "(device disconnected or multiple access on port?)")
    return data


def _write_all(ser: serial.Serial, data: bytes, timeout_s: float = WRITE_TIMEOUT_S) -> None:
    """Write all of `data` to the port (pyserial keeps its fd non-blocking), waiting in select()
    only while the port's buffer is full. Not pyserial's write: after every os.write it waits
    for the port to be writable again, which on a busy machine stalls a pty write for
    milliseconds, and with a zero write timeout it spins on a full buffer.
    Raises serial.SerialTimeoutException after timeout_s, OSError on a dead port."""
    fd = ser.fileno()
    try:   # the common case: the port takes the frame at once, in one write
        n = os.write(fd, data)
    except BlockingIOError:
        n = 0
    if n == len(data):
        return
    deadline = time.monotonic() + timeout_s
    view = memoryview(data)[n:]
    while True:
        with contextlib.suppress(BlockingIOError):   # full: wait below
            view = view[os.write(fd, view):]
        if not view:
            return
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([], [fd], [], left)[1]:
            raise serial.SerialTimeoutException(f"write timeout: {len(view)} of {len(data)} bytes not taken")


def _check_port_path(port: str) -> None:
    """Refuse, before pyserial touches it, a path that cannot be a serial port."""
    if "://" in port:
        return  # a pyserial URL (socket://, rfc2217://, loop://)
    try:
        st = os.stat(port)
    except FileNotFoundError:
        raise PortNotFoundError(port, list_serial_ports()) from None
    except OSError as exc:
        raise PortBusyError(port, exc.strerror or str(exc)) from None
    if stat.S_ISDIR(st.st_mode):
        raise NotASerialPortError(port, "a directory")
    if stat.S_ISREG(st.st_mode):
        raise NotASerialPortError(port, "a regular file")
    if not stat.S_ISCHR(st.st_mode):
        raise NotASerialPortError(port, "not a character device")
    if os.major(st.st_rdev) == 1:  # the memory devices: /dev/null, /dev/zero, /dev/(u)random, /dev/full
        raise NotASerialPortError(port, "a memory device such as /dev/null, /dev/zero or /dev/urandom")


def list_serial_ports() -> list[str]:
    """Device paths of the serial ports pyserial finds on this machine (for error messages)."""
    try:
        return sorted(p.device for p in serial.tools.list_ports.comports())
    except Exception:
        return []


def connect(port: PortSpec, baud: int = DEFAULT_BAUD, **kw: Any) -> BoardLink:
    """Open and handshake a BoardLink in one call (the caller closes it, or uses `with`)."""
    link = BoardLink(port, baud, **kw)
    link.connect()
    return link

