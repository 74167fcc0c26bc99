"""The run log as MCAP: typed JSON channels that Foxglove and PlotJuggler open directly.

Each control cycle (one row of the CSV telemetry log, pentabot.host.telemetry_log) is split
into channels by column; a message's keys are the CSV's column names, so the two formats
convert into each other without loss (`pentabot log convert`):

  /pentabot/state     cycle, t_s, pos_*_m, vel_*_m_s, true_pos_*_m, valid
  /pentabot/target    cycle, t_s, target_*_m
  /pentabot/action    cycle, t_s, obs_*, action_*
  /pentabot/duties    cycle, t_s, duty_*
  /pentabot/firmware  cycle, t_s, fw_* (board telemetry, one value per key)
  /pentabot/timing    cycle, t_s, t_capture, t_detect, t_estimate, t_infer, t_send
  /pentabot/events    t_s, event, detail (start, faults, stop reason)
  /pentabot/other     columns none of the above claims
  /camera/image       foxglove.CompressedImage (JPEG), optional

Log time is the run's start (unix time) plus the loop time since its first row.

Crash safety: the CSV is the crash-safe record (one write per row). This file is written
in small chunks and flushed after each; after `kill -9` it lacks its summary and its last
open chunk, and `read_mcap` still reads every complete chunk (the mcap CLI's `recover`
repairs it for other tools; `pentabot log convert` rebuilds it whole from the CSV).
"""

from __future__ import annotations

import base64
import functools
import json
import math
import time
from pathlib import Path
from typing import Any
from collections.abc import Sequence

from pentabot.errors import UsageError

PROFILE = "pentabot"
META_NAME = "pentabot_run"
CHUNK_BYTES = 32 * 1024  # small chunks: little is lost at kill -9, little overhead per chunk
EVENTS = "/pentabot/events"
OTHER = "/pentabot/other"
CAMERA = "/camera/image"
INT_COLUMNS = ("cycle", "valid")

# topic -> (schema name, predicate on a column name); first match wins
CHANNELS: tuple[tuple[str, str], ...] = (
    ("/pentabot/state", "pentabot.StateEstimate"),
    ("/pentabot/target", "pentabot.Target"),
    ("/pentabot/action", "pentabot.Action"),
    ("/pentabot/duties", "pentabot.Duties"),
    ("/pentabot/firmware", "pentabot.FirmwareTelemetry"),
    ("/pentabot/timing", "pentabot.Timing"),
    (EVENTS, "pentabot.Event"),
    (OTHER, "pentabot.Other"),
)

COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}


def topic_of(column: str) -> str | None:
    """The channel a CSV column belongs to (None for the keys every channel carries)."""
    if column in ("cycle", "t_s"):
        return None
    if column in ("event", "detail"):
        return EVENTS
    if column == "valid" or column.startswith(("pos_", "vel_", "true_pos_")):
        return "/pentabot/state"
    if column.startswith("target_"):
        return "/pentabot/target"
    if column.startswith(("obs_", "action_")):
        return "/pentabot/action"
    if column.startswith("duty_"):
        return "/pentabot/duties"
    if column.startswith("fw_"):
        return "/pentabot/firmware"
    if column.startswith("t_"):
        return "/pentabot/timing"
    return OTHER


def _type_of(column: str) -> dict[str, Any]:
    if column in ("event", "detail"):
        return {"type": "string"}
    if column in INT_COLUMNS or column.startswith("fw_"):
        return {"type": "integer"}
    return {"type": ["number", "null"]}  # null: NaN (no JSON number for it)


def channel_columns(columns: Sequence[str]) -> dict[str, list[str]]:
    """topic -> the columns its messages hold (cycle and t_s first), for the given log columns."""
    out: dict[str, list[str]] = {}
    for col in columns:
        topic = topic_of(col)
        if topic is not None:
            out.setdefault(topic, ["cycle", "t_s"]).append(col)
    return out


class McapLog:
    """Writes the rows of one run as MCAP messages (see the module docstring)."""

    def __init__(self, path: str | Path, columns: Sequence[str], meta: dict[str, Any] | None = None,
                 camera_frame_id: str = "camera") -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        if self.path.suffix != ".mcap":
            self.path = self.path.with_suffix(".mcap")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self.meta = dict(meta or {})
        self._start_ns = int(float(self.meta.get("started_unix_s", time.time())) * 1e9)
        self._t0: float | None = None
        self._last_t_s = 0.0
        self._camera_frame_id = camera_frame_id
        self._fh = self.path.open("wb")
        self._writer = Writer(self._fh, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="pentabot")
        self._groups = channel_columns(self.columns)
        self._channel_ids: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        for topic, schema_name in CHANNELS:
            cols = self._groups.get(topic)
            if cols is None and topic != EVENTS:
                continue
            cols = cols or ["cycle", "t_s", "event", "detail"]
            self._groups[topic] = cols
            schema = {"title": schema_name, "type": "object",
                      "properties": {c: _type_of(c) for c in cols}}
            sid = self._writer.register_schema(schema_name, "jsonschema", json.dumps(schema).encode())
            self._channel_ids[topic] = self._writer.register_channel(topic, "json", sid)
        sid = self._writer.register_schema("foxglove.CompressedImage", "jsonschema",
                                           json.dumps(COMPRESSED_IMAGE_SCHEMA).encode())
        self._channel_ids[CAMERA] = self._writer.register_channel(CAMERA, "json", sid)
        self._writer.add_metadata(META_NAME, {"columns": json.dumps(self.columns),
                                              **{k: json.dumps(v, default=str) for k, v in self.meta.items()}})
        self._fh.flush()

    # -- writing ---------------------------------------------------------------------------
    def _log_time_ns(self, t_s: float) -> int:
        if not math.isfinite(t_s):
            t_s = self._last_t_s
        if self._t0 is None:
            self._t0 = t_s
        self._last_t_s = t_s
        return self._start_ns + max(0, int(round((t_s - self._t0) * 1e9)))

    def _publish(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        self._writer.add_message(self._channel_ids[topic], log_time=t_ns, publish_time=t_ns, sequence=seq,
                                 data=json.dumps(message, separators=(",", ":")).encode())

    def row(self, values: dict[str, Any]) -> None:
        """One cycle or event row (the keys and values the CSV log gets)."""
        if self._fh.closed:
            raise ValueError(f"{self.path}: the MCAP log is closed")
        t_s = _number(values.get("t_s", ""))
        t_ns = self._log_time_ns(self._last_t_s if t_s is None else t_s)
        if values.get("event"):
            msg = {c: _json_value(c, values[c]) for c in self._groups[EVENTS] if values.get(c, "") != ""}
            msg.setdefault("t_s", self._last_t_s)
            self._publish(EVENTS, t_ns, msg)
        else:
            for topic, cols in self._groups.items():
                if topic == EVENTS:
                    continue
                msg = {c: _json_value(c, values[c]) for c in cols if values.get(c, "") != ""}
                if len(msg) > 2 or (len(msg) == len(cols)):
                    self._publish(topic, t_ns, msg)
        self._fh.flush()

    def event(self, name: str, **values: Any) -> None:
        """An event row (start, fault, stop reason...)."""
        self.row({"event": name, **values})

    def frame(self, jpeg: bytes, t_s: float | None = None) -> None:
        """One camera image (JPEG bytes) as a foxglove.CompressedImage at loop time t_s."""
        if self._fh.closed:
            return  # a frame that arrives after the run ended is not part of it
        t_ns = self._log_time_ns(self._last_t_s if t_s is None else float(t_s))
        msg = {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
               "frame_id": self._camera_frame_id, "format": "jpeg", "data": base64.b64encode(jpeg).decode()}
        self._publish(CAMERA, t_ns, msg)

    def close(self) -> None:
        """Write the summary and close; safe to call twice."""
        if self._fh.closed:
            return
        self._writer.finish()
        self._fh.close()

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _number(value: Any) -> float | None:
    if value == "" or value is None:
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


@functools.lru_cache(maxsize=4096)
def _kind_of(column: str) -> str:
    """_type_of's JSON type for a value of `column` ("string", "integer" or "number"), cached:
    every row of a 1 kHz log asks it for each of its ~50 columns."""
    kind = _type_of(column)["type"]
    return kind if isinstance(kind, str) else "number"


def _json_value(column: str, value: Any) -> Any:
    """A CSV cell or a Python value -> its typed JSON value (NaN -> null)."""
    kind = _kind_of(column)
    if kind == "string":
        return str(value)
    if kind == "integer":
        try:
            return int(value)
        except (TypeError, ValueError):
            return int(float(value))
    v = float(value)
    return v if math.isfinite(v) else None


def _cell(value: Any) -> str:
    """A JSON value -> the CSV cell the telemetry log writes for it."""
    if value is None:
        return "nan"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def read_mcap(path: str | Path, with_frames: bool = False) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """Read an MCAP run log back as (meta, rows), rows as the CSV reader gives them (strings).

    A file cut short (the writer killed) is read up to its last complete chunk. With
    with_frames, meta["frames"] holds (log_time_ns, jpeg bytes) of the camera channel.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    p = Path(path)
    if not p.is_file():
        raise UsageError(f"MCAP log not found: {p}")
    meta: dict[str, Any] = {}
    columns: list[str] = []
    topics: dict[int, str] = {}
    rows: list[dict[str, str]] = []
    frames: list[tuple[int, bytes]] = []
    by_cycle: dict[int, dict[str, str]] = {}
    with p.open("rb") as fh:
        reader = StreamReader(fh, skip_magic=False, emit_chunks=False)
        try:
            for rec in reader.records:
                if isinstance(rec, Metadata) and rec.name == META_NAME:
                    columns = json.loads(rec.metadata.get("columns", "[]"))
                    meta = {k: json.loads(v) for k, v in rec.metadata.items() if k != "columns"}
                elif isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = topics.get(rec.channel_id, "")
                    if topic == CAMERA:
                        if with_frames:
                            frames.append((rec.log_time, base64.b64decode(json.loads(rec.data)["data"])))
                        continue
                    msg = json.loads(rec.data)
                    cells = {k: _cell(v) for k, v in msg.items()}
                    if topic == EVENTS or "cycle" not in msg:
                        rows.append(cells)
                        continue
                    cycle = int(msg["cycle"])
                    row = by_cycle.get(cycle)
                    if row is None:  # the first channel of a new cycle starts its row
                        row = by_cycle[cycle] = {}
                        rows.append(row)
                    row.update(cells)
                elif isinstance(rec, (Schema, Chunk)):
                    continue
        except (McapError, EOFError, ValueError, json.JSONDecodeError) as exc:
            # a torn tail after kill -9: keep what was complete (the last row may lack the
            # channels of its cycle that fell into the lost chunk: it goes too)
            meta.setdefault("truncated", str(exc) or type(exc).__name__)
            if rows:
                rows.pop()
    if not columns:
        raise UsageError(f"{p}: not a pentabot MCAP log (no '{META_NAME}' metadata record)")
    if "event" not in columns:
        columns = ["event", *columns]
    meta["columns"] = columns
    if with_frames:
        meta["frames"] = frames
    full = [{c: r.get(c, "") for c in columns} for r in rows]
    return meta, full
