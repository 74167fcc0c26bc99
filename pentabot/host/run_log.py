"""One run's log in every format at once: the crash-safe CSV (pentabot.host.telemetry_log),
its MCAP twin (pentabot.host.mcap_log), and live listeners (the daemon's telemetry stream).

The control loop writes rows and events to a RunLog exactly as to a TelemetryLog; camera
frames (JPEG) go to the MCAP only.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any
from collections.abc import Callable, Sequence

from pentabot.host.mcap_log import McapLog
from pentabot.host.telemetry_log import TelemetryLog

log = logging.getLogger(__name__)

Listener = Callable[[dict[str, Any]], None]


class RunLog:
    """CSV + MCAP + listeners behind the TelemetryLog interface (row, event, close, path)."""

    def __init__(self, csv: TelemetryLog, mcap: McapLog | None = None) -> None:
        self.csv = csv
        self.mcap = mcap
        self._listeners: list[Listener] = []
        self._lock = threading.Lock()  # the loop writes rows while the daemon logs frames and events

    @classmethod
    def open(cls, path: str | Path, columns: Sequence[str], meta: dict[str, Any] | None = None,
             mcap: bool = True, fsync_every: int = 0) -> RunLog:
        """The CSV at `path` (suffix .csv) and, with mcap, the MCAP beside it (suffix .mcap)."""
        csv = TelemetryLog(path, columns, meta, fsync_every=fsync_every)
        twin = McapLog(csv.path.with_suffix(".mcap"), csv.columns, meta) if mcap else None
        return cls(csv, twin)

    @property
    def path(self) -> Path:
        """The CSV's path (the crash-safe record)."""
        return self.csv.path

    @property
    def mcap_path(self) -> Path | None:
        return self.mcap.path if self.mcap is not None else None

    @property
    def columns(self) -> list[str]:
        return self.csv.columns

    def add_listener(self, fn: Listener) -> None:
        """Call fn(row) after every row is written (a listener's error is logged, never raised)."""
        self._listeners.append(fn)

    def row(self, values: dict[str, Any]) -> None:
        self.write_rows([values])

    def write_rows(self, batch: Sequence[dict[str, Any]]) -> None:
        """Rows in order; the CSV gets them in one write (see TelemetryLog.write_rows)."""
        stamped = []
        with self._lock:
            last_t_s = self.csv.last_t_s
            for values in batch:
                # an event carries the time of the cycle before it, in every format
                if values.get("event") and values.get("t_s", "") == "":
                    values = {**values, "t_s": last_t_s}
                elif values.get("t_s", "") != "":
                    last_t_s = values["t_s"]
                stamped.append(values)
            try:
                self.csv.write_rows(stamped)   # writes the good rows of a batch with a bad one, then raises
            finally:
                if self.mcap is not None:
                    for values in stamped:
                        self.mcap.row(values)
        for values in stamped:
            for fn in self._listeners:
                try:
                    fn(values)
                except Exception as exc:  # a slow or broken viewer must not stop the control loop
                    log.warning("run log listener failed: %s", exc)

    def event(self, name: str, **values: Any) -> None:
        self.row({"event": name, **values})

    def frame(self, jpeg: bytes, t_s: float | None = None) -> None:
        """A camera image for the MCAP's /camera/image channel."""
        with self._lock:
            if self.mcap is not None:
                self.mcap.frame(jpeg, t_s)

    def close(self) -> None:
        with self._lock:
            self.csv.close()
            if self.mcap is not None:
                self.mcap.close()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
