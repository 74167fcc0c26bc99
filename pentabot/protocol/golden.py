"""Golden frames: protocol/golden.json holds, for every message, field values and the exact frame bytes.

    python -m pentabot.protocol.golden --write   # regenerate after a deliberate layout change

The Python tests and the native C++ tests both decode and re-encode these bytes, so the two
codecs are checked against the same file. Values exercise signs, extremes and zero bytes
(which COBS must escape).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pentabot.protocol import generated as g
from pentabot.protocol.codec import encode

GOLDEN_PATH = Path(__file__).resolve().parents[2] / "protocol" / "golden.json"  # shared with the C++ tests

# (message, seq): a list so one message can appear more than once with other values.
CASES: list[tuple[g.Message, int]] = [
    (g.Identify(), 0),
    (g.SetDuties(duties=(2000, -2000, 0, 1, -1)), 1),
    (g.SetDuties(duties=(0, 0, 0, 0, 0)), 255),
    (g.SetDuties(duties=(32767, -32768, 2001, -2001, 256)), 7),  # out of range: board clamps
    (g.RequestTelemetry(), 42),
    (g.Configure(watchdog_timeout_ms=100, telemetry_period_ms=20, duty_limit=2000), 3),
    (g.EmergencyStop(), 4),
    (g.ClearFault(), 5),
    (
        g.IdentifyReply(
            protocol_major=g.PROTOCOL_VERSION[0], protocol_minor=g.PROTOCOL_VERSION[1], spec_hash=0xDEADBEEF,
            firmware_major=0, firmware_minor=1, firmware_patch=0, build_id=0x01020304, channels=5,
            pwm_frequency_hz=1000, pwm_top=2000, watchdog_timeout_ms=100, telemetry_period_ms=20,
            duty_limit=2000, reset_cause=int(g.ResetCause.WATCHDOG | g.ResetCause.EXTERNAL),
        ),
        0,
    ),
    (
        g.Telemetry(
            applied=(2000, -2000, 0, 100, -100), faults=int(g.FaultFlags.COMM_TIMEOUT), good_frames=123456,
            crc_errors=2, framing_errors=3, unknown_messages=4, overruns=5, clamped=6, tx_dropped=7,
            last_seq=200, uptime_ms=0xFFFFFFFF, worst_loop_us=250, stale_commands=0x00010203,
        ),
        9,
    ),
    (g.DutiesAck(acked_seq=255, clamped_mask=0b10001, applied=(2000, -2000, 0, 256, -1)), 13),
    (g.ConfigureAck(watchdog_timeout_ms=250, telemetry_period_ms=0, duty_limit=1000), 10),
    (g.Ack(acked_id=g.EmergencyStop.MSG_ID, acked_seq=4, faults=int(g.FaultFlags.EMERGENCY_STOP)), 11),
    (g.Nak(code=int(g.NakCode.IN_FAULT), refers_id=g.SetDuties.MSG_ID, refers_seq=12), 12),
    (g.Nak(code=int(g.NakCode.STALE_SEQ), refers_id=g.SetDuties.MSG_ID, refers_seq=254), 14),
]


def golden_entries() -> list[dict[str, Any]]:
    """The JSON-ready entries: message name, id, seq, fields (in wire order), frame hex."""
    entries = []
    for msg, seq in CASES:
        values = {f.name: (list(getattr(msg, f.name)) if f.count > 1 else getattr(msg, f.name)) for f in msg.FIELDS}
        entries.append(
            {"message": msg.NAME, "id": msg.MSG_ID, "seq": seq, "fields": values, "hex": encode(msg, seq).hex()}
        )
    return entries


def render() -> str:
    """golden.json's text."""
    doc = {
        "doc": "Golden frames of the Maglev-Pentabot protocol; checked by tests/test_protocol_golden.py and "
        "firmware/tests.",
        "protocol_version": list(g.PROTOCOL_VERSION),
        "frames": golden_entries(),
    }
    return json.dumps(doc, indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write golden.json (--write) or report whether it is current."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help="overwrite golden.json with the current codec's bytes")
    args = ap.parse_args(argv)
    text = render()
    if args.write:
        GOLDEN_PATH.write_text(text, encoding="utf-8")
        print(f"wrote {GOLDEN_PATH}")
        return 0
    current = GOLDEN_PATH.read_text(encoding="utf-8") if GOLDEN_PATH.exists() else ""
    print("golden.json is current" if current == text else "golden.json differs from the codec's output")
    return 0 if current == text else 1


if __name__ == "__main__":
    sys.exit(main())
