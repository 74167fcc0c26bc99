"""Crash-safe per-cycle telemetry log of the control loop, as CSV plus a JSON header file.

Why CSV: every person and tool opens it (pandas, a spreadsheet, Foxglove via CSV import).
Crash safety: each row is written with one `os.write` on an unbuffered descriptor opened
with O_APPEND, so after `kill -9` the file holds every completed cycle and at most no
partial line (the kernel keeps what was written even if the process dies). `fsync_every`
adds durability against power loss at a cost per fsync.

Layout: `<log>.csv` with a header row naming every column (units in the names), and
`<log>.meta.json` with the resolved run configuration, written before the first cycle.
Events (start, faults, stop reason) are rows with the `event` column set; they carry the
loop time of the last cycle before them in `t_s` (0 before the first), so every row has a
time (PlotJuggler needs one). One value per cell: array telemetry fields get one column
per element (`fw_applied_0` ... `fw_applied_4`).

`read_log` is the one reader of run logs, for every part of the project: it reads this CSV
and the MCAP twin (pentabot.host.mcap_log) alike, and older CSVs whose `fw_applied` was one
space-separated cell.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any, Protocol
from collections.abc import Iterable, Sequence

from pentabot.config import check_input_file, read_text
from pentabot.errors import ConfigError, UsageError


class RowLog(Protocol):
    """What the control loop writes to: a TelemetryLog, or a RunLog (CSV + MCAP + listeners)."""

    def row(self, values: dict[str, Any]) -> None: ...
    def event(self, name: str, **values: Any) -> None: ...


class TelemetryLog:
    """Append-only CSV log; one row per control cycle or event."""

    def __init__(self, path: str | Path, columns: Sequence[str], meta: dict[str, Any] | None = None,
                 fsync_every: int = 0) -> None:
        self.path = Path(path)
        if self.path.suffix != ".csv":
            self.path = self.path.with_suffix(".csv")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = ["event", *columns] if "event" not in columns else list(columns)
        self._index = {c: i for i, c in enumerate(self.columns)}
        self._fsync_every = fsync_every
        self._rows = 0
        self._buf = io.StringIO()
        self._csv = csv.writer(self._buf, lineterminator="\n")
        self.last_t_s = 0.0  # loop time of the last cycle row: the time stamp of the events after it
        meta_path = self.meta_path(self.path)
        meta_path.write_text(json.dumps({"columns": self.columns, **(meta or {})}, indent=2, default=str))
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self._write_line(self.columns)

    @staticmethod
    def meta_path(csv_path: str | Path) -> Path:
        """Path of the JSON header file that goes with a log CSV."""
        p = Path(csv_path)
        return p.with_name(p.stem + ".meta.json")

    def _format(self, values: Iterable[Any]) -> str:
        """One CSV line (one writer on one buffer: making them per row cost more than the row)."""
        buf = self._buf
        buf.seek(0)
        buf.truncate()
        self._csv.writerow(values)
        return buf.getvalue()

    def _write_text(self, text: str, n_rows: int) -> None:
        """Complete lines in one write: after kill -9 the file ends on a whole row."""
        os.write(self._fd, text.encode())
        before, self._rows = self._rows, self._rows + n_rows
        if self._fsync_every and self._rows // self._fsync_every > before // self._fsync_every:
            os.fsync(self._fd)

    def _write_line(self, values: Iterable[Any]) -> None:
        self._write_text(self._format(values), 1)

    def _cells(self, values: dict[str, Any]) -> list[Any]:
        out: list[Any] = [""] * len(self.columns)
        if values.get("event") and values.get("t_s", "") == "" and "t_s" in self._index:
            values = {**values, "t_s": self.last_t_s}
        elif values.get("t_s", "") != "":
            self.last_t_s = values["t_s"]
        index = self._index
        for key, value in values.items():
            try:
                out[index[key]] = _fmt(value)
            except KeyError:
                raise KeyError(f"telemetry column {key!r} is not in the log's header") from None
        return out

    def row(self, values: dict[str, Any]) -> None:
        """Write one cycle; unknown keys are an error (a typo would silently lose data)."""
        self._write_line(self._cells(values))

    def write_rows(self, batch: Sequence[dict[str, Any]]) -> None:
        """Write several cycles (as row() each) in one write: a log writer that fell behind
        catches up with one system call per batch. A bad row (an unknown key) is left out, the
        others written, and then its error raised."""
        lines, error = [], None
        for values in batch:
            try:
                lines.append(self._format(self._cells(values)))
            except KeyError as exc:
                error = error or exc
        if lines:
            self._write_text("".join(lines), len(lines))
        if error is not None:
            raise error

    def event(self, name: str, **values: Any) -> None:
        """Write an event row (start, fault, stop reason...), stamped with the last cycle's t_s."""
        self.row({"event": name, **values})

    def close(self) -> None:
        """Flush to disk and close; safe to call twice."""
        if self._fd >= 0:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> TelemetryLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fmt(value: Any) -> Any:
    if type(value) is float:   # the common case first: a 1 kHz log formats ~60 a row
        return repr(value)     # 'nan' and 'inf' as they are
    if isinstance(value, float):   # np.float64, whose own repr is 'np.float64(...)'
        return repr(float(value))
    return value


def telemetry_fields() -> list[str]:
    """The firmware telemetry logged every cycle, one name per value: the protocol's Telemetry
    fields, an array field as name_0, name_1, ... (from the generated protocol module)."""
    from pentabot import protocol

    names: list[str] = []
    for f in protocol.Telemetry.FIELDS:
        names += [f.name] if f.count == 1 else [f"{f.name}_{i}" for i in range(f.count)]
    return names


def telemetry_values(msg: Any) -> dict[str, Any]:
    """A decoded telemetry message (or a link TelemetrySample) -> {telemetry_fields() name: value}."""
    src = getattr(msg, "msg", msg)  # a link TelemetrySample wraps the decoded message
    fields = getattr(type(src), "FIELDS", None)
    names = [f.name for f in fields] if fields is not None else list(vars(src))
    out: dict[str, Any] = {}
    for name in names:
        v = getattr(src, name)
        if isinstance(v, (list, tuple)):
            out.update({f"{name}_{i}": x for i, x in enumerate(v)})
        else:
            out[name] = v
    return out


def _split_array_cells(header: list[str], rows: list[dict[str, str]]) -> tuple[list[str], list[dict[str, str]]]:
    """Older logs wrote an array field as one space-separated cell (`fw_applied`): one column each."""
    wide = [c for c in header if c.startswith("fw_") and any(" " in r.get(c, "") for r in rows[:50])]
    for col in wide:
        n = max(len(r.get(col, "").split()) for r in rows)
        at = header.index(col)
        header[at:at + 1] = [f"{col}_{i}" for i in range(n)]
        for r in rows:
            parts = r.pop(col, "").split()
            r.update({f"{col}_{i}": (parts[i] if i < len(parts) else "") for i in range(n)})
    return header, rows


def _log_text(p: Path) -> str:
    """The log's text; a torn last line (power loss: cut short, or NUL-filled) is dropped, any
    other binary or non-UTF-8 content is refused with one clear line."""
    try:
        data = check_input_file(p, "telemetry log").read_bytes()
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    head, _, last = data.rpartition(b"\n")
    for chunk, is_tail in ((head, False), (last, True)):
        try:
            if b"\x00" in chunk:
                raise UnicodeDecodeError("utf-8", chunk, chunk.index(b"\x00"), chunk.index(b"\x00") + 1, "NUL")
            chunk.decode("utf-8")
        except UnicodeDecodeError:
            if is_tail and head:
                return head.decode("utf-8") + "\n"
            raise UsageError(f"telemetry log {p} is not a text CSV (binary or not UTF-8): give the telemetry.csv "
                             "written by `pentabot run` or `pentabot demo`") from None
    return data.decode("utf-8")


def read_log(path: str | Path) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """Read a run log back: (meta, rows), every value a string as in the CSV ("" = empty cell).

    A `.mcap` path is read as the MCAP twin (pentabot.host.mcap_log.read_mcap). A truncated
    last line (power loss, kill -9) is skipped.
    """
    p = Path(path)
    if p.suffix == ".mcap":
        from pentabot.host.mcap_log import read_mcap

        return read_mcap(p)
    text = _log_text(p)
    meta_file = TelemetryLog.meta_path(p)
    meta: dict[str, Any] = {}
    if meta_file.is_file():
        try:
            meta = json.loads(read_text(meta_file, "telemetry log header"))
        except json.JSONDecodeError as exc:
            raise UsageError(f"{meta_file}: corrupt log header ({exc}); the CSV itself is still readable") from None
        if not isinstance(meta, dict):
            raise UsageError(f"{meta_file}: corrupt log header (not a JSON object)")
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise UsageError(f"{p}: empty log (no header row)") from None
    except csv.Error as exc:
        raise UsageError(f"{p}: not a telemetry log (bad CSV: {exc})") from None
    try:
        rows = [dict(zip(header, r, strict=True)) for r in reader if len(r) == len(header)]
    except csv.Error as exc:
        raise UsageError(f"{p}: not a telemetry log (bad CSV: {exc})") from None
    header, rows = _split_array_cells(header, rows)
    meta["columns"] = header
    return meta, rows
