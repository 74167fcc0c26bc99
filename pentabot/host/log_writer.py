"""Writing the run's log off the control thread (`pentabot run --realtime`).

A telemetry row costs the loop ~35 µs to format as CSV and ~100 µs with its MCAP twin, and a
write now and then stalls for milliseconds (a full page cache, a compressed MCAP chunk): at a
1 ms period that alone misses deadlines. `BackgroundLog` takes rows, events and deferred rows
(`defer(fn, *args)`: the row is built by the writer too) into a queue in O(1) and a writer
thread formats and writes them, in order. Under a real-time loop (SCHED_FIFO) the writer takes
the lowest real-time priority, 1, on the loop's CPU: it only runs while the loop waits for its
next frame, and it never delays a cycle except for the GIL, which it hands back between rows
and within the interpreter's switch interval (0.1 ms under `request_realtime`). Not at the
normal scheduler: a loop that wakes while the writer holds the GIL waits for the writer to let
go, and a normal-priority writer on a busy machine waited behind every other process for its
turn (a priority inversion: 50 ms without a cycle in `pentabot hil --busy 2`).

The queue is bounded (MAX_PENDING rows); rows beyond it are dropped, counted, and said in a
`log_overflow` event, so a writer starved of CPU costs log rows, never the loop's memory.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

MAX_PENDING = 100_000   # rows waiting for the writer (100 s at 1 ms)
POLL_S = 0.005          # the writer looks for new rows this often
MAX_BATCH = 50          # rows per write at most (a batch's rows are built before it is written)
WRITER_PRIORITY = 1     # SCHED_FIFO priority of the writer under a real-time loop (module docstring)


class BackgroundLog:
    """A RowLog (row, event, close) whose writing is done by a writer thread; see the module
    docstring. Any other attribute is the wrapped log's (path, mcap_path, add_listener, ...)."""

    def __init__(self, inner: Any, max_pending: int = MAX_PENDING, poll_s: float = POLL_S) -> None:
        self.inner = inner
        self.max_pending = int(max_pending)
        self.poll_s = float(poll_s)
        self.dropped = 0
        self._queue: deque[tuple[Callable[..., dict[str, Any]] | None, Any]] = deque()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="run log writer", daemon=True)
        self._thread.start()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def _put(self, item: tuple[Callable[..., dict[str, Any]] | None, Any]) -> None:
        if len(self._queue) >= self.max_pending:
            self.dropped += 1
            return
        self._queue.append(item)

    def row(self, values: dict[str, Any]) -> None:
        self._put((None, values))

    def event(self, name: str, **values: Any) -> None:
        self._put((None, {"event": name, **values}))

    def defer(self, fn: Callable[..., dict[str, Any]], *args: Any) -> None:
        """A row that `fn(*args)` builds, in the writer (its arguments must not change after)."""
        self._put((fn, args))

    def _main(self) -> None:
        if hasattr(os, "sched_getscheduler"):
            with contextlib.suppress(OSError):   # this thread only: just below the loop it serves
                if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(WRITER_PRIORITY))
        reported = 0
        while True:
            stopping = self._stop.is_set()
            self._drain()
            if self.dropped > reported:
                self.inner.event("log_overflow", detail=f"{self.dropped - reported} rows dropped: the log writer "
                                                        "got too little CPU")
                reported = self.dropped
            if stopping:
                return
            self._stop.wait(self.poll_s)

    def _drain(self) -> None:
        """Write what is queued, up to MAX_BATCH rows per write (one system call a batch where
        the wrapped log takes batches: its `write_rows`)."""
        q = self._queue
        write_many = getattr(self.inner, "write_rows", None)
        while q:
            batch = []
            while q and len(batch) < MAX_BATCH:
                fn, payload = q.popleft()
                with self._keeping_error():
                    batch.append(fn(*payload) if fn is not None else payload)
                time.sleep(0)   # hand the GIL to the loop if it is waiting for it
            if write_many is not None:
                with self._keeping_error():
                    write_many(batch)   # the good rows of a batch with a bad one are written
            else:
                for values in batch:
                    with self._keeping_error():
                        self.inner.row(values)

    @contextlib.contextmanager
    def _keeping_error(self) -> Iterator[None]:
        """The first error is kept for close(): the loop must not die of its log."""
        try:
            yield
        except BaseException as exc:
            if self._error is None:
                self._error = exc

    def close(self) -> None:
        """Write what is queued, stop the writer and close the wrapped log; raises the first
        error the writer met."""
        self._stop.set()
        self._thread.join()
        self.inner.close()
        if self._error is not None:
            raise self._error

    def __enter__(self) -> BackgroundLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
