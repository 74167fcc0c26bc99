"""Frames in shared memory: one process publishes camera frames into a memory-mapped file, any
other reads them as a camera (`--camera shm:/dev/shm/NAME`).

The publisher is whatever owns the camera: a capture daemon on a rig, or the wall-clock
hardware-in-the-loop world (pentabot.sil.hil_world), so `pentabot run` reads a simulated
camera exactly as it reads a real one. Every frame carries its exposure time on
CLOCK_MONOTONIC (time.perf_counter() on Linux, the same clock in every process).

Layout (little-endian), a header then `n_slots` slots:
  header (64 B): magic b"PBFRAME1", width u32, height u32, channels u32, n_slots u32,
                 truth_dim u32, pad u32, latest u64 (sequence number of the newest frame, 0 =
                 none yet), frame_period_s f64, writer_pid u32
  slot: seq_begin u64, seq_end u64, index u64, t_exposure_s f64, t_published_s f64,
        truth f64 x3 (NaN: none), pad to 128 B, then the BGR image, rows of width*channels bytes
The writer fills slot seq % n_slots (seq_begin first, seq_end last) and then sets `latest`;
a reader copies the newest slot and keeps the copy only if seq_begin == seq_end == the seq it
read (a seqlock: it never needs a lock, and a writer never waits for a slow reader).

Frame arrival: beside the buffer the writer makes a FIFO (PATH.notify) and writes one byte into
it per published frame, never blocking (with no reader, or a full FIFO, the byte is dropped).
A reader that waits for the next frame (`wait_frame`, the control loop synced to frame
arrival) sleeps in select() on it and wakes when the frame is out, instead of polling the
header; without the FIFO (another publisher) it polls every 100 µs.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import select
import stat
import struct
import time
from pathlib import Path

import numpy as np

from pentabot.errors import PentabotError
from pentabot.host.camera import Frame

MAGIC = b"PBFRAME1"
HEADER = struct.Struct("<8sIIIIII")      # magic, width, height, channels, n_slots, truth_dim, pad
HEADER_BYTES = 64
LATEST_AT = 32                          # u64
PERIOD_AT = 40                          # f64
PID_AT = 48                             # u32
SLOT_HEAD = struct.Struct("<QQQdd3d")   # seq_begin, seq_end, index, t_exposure, t_published, truth[3]
SLOT_HEAD_BYTES = 128
DEFAULT_SLOTS = 4
SCHEME = "shm:"
POLL_S = 100e-6   # header polling interval of a frame wait without the notification FIFO


def notify_path(path: str | Path) -> Path:
    """The frame-arrival FIFO beside the shared frame buffer at `path`."""
    p = Path(path)
    return p.with_name(p.name + ".notify")


def _slot_bytes(width: int, height: int, channels: int) -> int:
    return SLOT_HEAD_BYTES + ((width * height * channels + 63) // 64) * 64


def _release(end: SharedFrameWriter | SharedFrameCamera) -> None:
    """Unmap a writer's or a reader's frames (the image views first: a mapping with views
    exported cannot close) and close its notification FIFO; a second call does nothing."""
    if end._mm is not None:
        end._images = []
        end._mm.close()
        end._mm = None
    if end._notify_fd is not None:
        os.close(end._notify_fd)
        end._notify_fd = None


class SharedFrameWriter:
    """Publishes frames into the shared file at `path` (created, or replaced, here)."""

    def __init__(self, path: str | Path, size: tuple[int, int], channels: int = 3, n_slots: int = DEFAULT_SLOTS,
                 frame_period_s: float = 0.0) -> None:
        self.path = Path(path)
        self.width, self.height = int(size[0]), int(size[1])
        self.channels = int(channels)
        if n_slots < 2:
            raise PentabotError(f"a shared frame buffer needs at least 2 slots, got {n_slots}")
        self.n_slots = int(n_slots)
        self._slot = _slot_bytes(self.width, self.height, self.channels)
        total = HEADER_BYTES + self.n_slots * self._slot
        tmp = self.path.with_name(self.path.name + f".{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            fh.truncate(total)
        fd = os.open(tmp, os.O_RDWR)
        try:
            self._mm: mmap.mmap | None = mmap.mmap(fd, total)
        finally:
            os.close(fd)
        HEADER.pack_into(self._mm, 0, MAGIC, self.width, self.height, self.channels, self.n_slots, 3, 0)
        struct.pack_into("<d", self._mm, PERIOD_AT, float(frame_period_s))
        struct.pack_into("<I", self._mm, PID_AT, os.getpid())
        self._notify_fd = self._make_fifo()
        os.replace(tmp, self.path)   # readers never see a half-made header
        self._seq = 0
        self._images = [np.ndarray((self.height, self.width, self.channels), np.uint8, self._mm,
                                   HEADER_BYTES + i * self._slot + SLOT_HEAD_BYTES) for i in range(self.n_slots)]

    def _make_fifo(self) -> int | None:
        """The notification FIFO, opened read-write so a write never blocks and never fails
        for want of a reader; None where FIFOs cannot be made (readers then poll)."""
        fifo = notify_path(self.path)
        with contextlib.suppress(FileNotFoundError):
            fifo.unlink()
        try:
            os.mkfifo(fifo, 0o600)
            return os.open(fifo, os.O_RDWR | os.O_NONBLOCK)
        except OSError:
            return None

    def publish(self, image: np.ndarray, t_exposure_s: float, index: int, truth_m: np.ndarray | None = None) -> float:
        """Make `image` (H, W, C) uint8 the newest frame; returns its publication time."""
        if image.shape != (self.height, self.width, self.channels):
            raise PentabotError(f"frame of shape {image.shape} published into a {self.width}x{self.height}x"
                                f"{self.channels} buffer")
        mm = self._mm
        if mm is None:
            raise PentabotError(f"shared frame buffer {self.path} is closed")
        self._seq += 1
        seq = self._seq
        i = seq % self.n_slots
        base = HEADER_BYTES + i * self._slot
        struct.pack_into("<Q", mm, base, seq)                    # seq_begin: the slot is being written
        self._images[i][...] = image
        truth = np.full(3, np.nan)
        if truth_m is not None:
            t = np.asarray(truth_m, float).reshape(-1)
            truth[: t.size] = t
        t_pub = time.perf_counter()
        SLOT_HEAD.pack_into(mm, base, seq, seq, int(index), float(t_exposure_s), t_pub, *truth)
        struct.pack_into("<Q", mm, LATEST_AT, seq)
        if self._notify_fd is not None:
            with contextlib.suppress(BlockingIOError):   # a reader that does not drain: its loss
                os.write(self._notify_fd, b"\x01")
        return t_pub

    def close(self, unlink: bool = True) -> None:
        _release(self)
        if unlink:
            self.path.unlink(missing_ok=True)
            notify_path(self.path).unlink(missing_ok=True)


class SharedFrameCamera:
    """A CameraSource reading the newest frame of a shared frame buffer (see the module docstring).

    `read()` returns the newest frame at once (the same one again, same index, when the loop is
    faster than the publisher); it waits up to timeout_s for the first frame, and raises when
    the newest frame is older than timeout_s (the publisher stopped). `wait_frame()` waits for
    a frame not read yet (the loop synced to frame arrival). `frame_period_s` is the
    publisher's frame period (0: unknown).
    """

    def __init__(self, path: str | Path, size: tuple[int, int], timeout_s: float = 2.0) -> None:
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self.timeout_s = float(timeout_s)
        self._mm: mmap.mmap | None = None
        self.frame_period_s = 0.0
        self._notify_fd: int | None = None
        self._last_seq = 0

    @property
    def description(self) -> str:
        return f"shared frame buffer {self.path}"

    def open(self) -> None:
        deadline = time.perf_counter() + self.timeout_s
        while not self.path.exists():
            if time.perf_counter() > deadline:
                raise PentabotError(f"{self.description} does not exist: start the program that publishes the "
                                    "frames first (e.g. `pentabot hil`), or check the path")
            time.sleep(0.01)
        fd = os.open(self.path, os.O_RDONLY)
        try:
            size = os.fstat(fd).st_size
            if size < HEADER_BYTES:
                raise PentabotError(f"{self.description} is too short ({size} bytes) to be a frame buffer")
            self._mm = mmap.mmap(fd, size, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        magic, w, h, c, n, _, _ = HEADER.unpack_from(self._mm, 0)
        if magic != MAGIC:
            self.close()
            raise PentabotError(f"{self.description} is not a pentabot frame buffer (magic {magic!r})")
        if (w, h) != self.size or c != 3:
            self.close()
            raise PentabotError(f"{self.description} holds {w}x{h} frames with {c} channels, expected "
                                f"{self.size[0]}x{self.size[1]} BGR; pass --camera-size {w}x{h} (and calibrate "
                                "at that size)")
        self._n, self._c = n, c
        self._slot = _slot_bytes(w, h, c)
        if size < HEADER_BYTES + n * self._slot:
            self.close()
            raise PentabotError(f"{self.description} is truncated ({size} bytes for {n} slots)")
        self._images = [np.ndarray((h, w, c), np.uint8, self._mm, HEADER_BYTES + i * self._slot + SLOT_HEAD_BYTES)
                        for i in range(n)]
        self.frame_period_s = struct.unpack_from("<d", self._mm, PERIOD_AT)[0]
        self._open_fifo()

    def _open_fifo(self) -> None:
        fifo = notify_path(self.path)
        try:
            if stat.S_ISFIFO(os.stat(fifo).st_mode):
                self._notify_fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
        except OSError:
            self._notify_fd = None   # no FIFO (another publisher): wait_frame polls

    def _drain(self) -> None:
        fd = self._notify_fd
        if fd is None:
            return
        with contextlib.suppress(BlockingIOError):
            while os.read(fd, 4096):
                pass

    def wait_frame(self, after_index: int | None, not_before: float, until: float) -> Frame | None:
        """The newest frame not read yet (its index differs from `after_index`), taken no earlier
        than perf_counter time `not_before` (a frame that came before is taken then); None when
        none came by `until`. Sleeps meanwhile (select on the notification FIFO)."""
        if self._mm is None:
            raise PentabotError(f"{self.description} is not open; call open() first")
        while True:
            now = time.perf_counter()
            if now >= not_before:
                self._drain()
                if self._latest() != self._last_seq:
                    frame = self.read()
                    if frame.index != after_index:
                        return frame
            if now >= until:
                return None
            wake = (until if now >= not_before else min(until, not_before)) - now   # never past `until`
            if self._notify_fd is not None:
                select.select([self._notify_fd], [], [], max(0.0, wake))
                if time.perf_counter() < not_before:
                    self._drain()   # a frame before its time: it is taken at not_before
            else:
                time.sleep(min(POLL_S, max(0.0, wake)))

    def _latest(self) -> int:
        assert self._mm is not None
        return struct.unpack_from("<Q", self._mm, LATEST_AT)[0]

    def read(self) -> Frame:
        """The newest frame (a copy), stamped with its exposure time."""
        if self._mm is None:
            raise PentabotError(f"{self.description} is not open; call open() first")
        deadline = time.perf_counter() + self.timeout_s
        while True:
            seq = self._latest()
            if seq:
                base = HEADER_BYTES + (seq % self._n) * self._slot
                begin = struct.unpack_from("<Q", self._mm, base)[0]
                image = self._images[seq % self._n].copy()
                _, end, index, t_exp, t_pub, *truth = SLOT_HEAD.unpack_from(self._mm, base)
                if begin == end == seq:
                    self._last_seq = seq
                    break
                continue   # the writer lapped us while we copied: take the newer frame
            if time.perf_counter() > deadline:
                raise PentabotError(f"{self.description} has no frame after {self.timeout_s:g} s: is its "
                                    "publisher running?")
            time.sleep(0.0005)
        age_s = time.perf_counter() - t_pub
        if age_s > self.timeout_s:
            raise PentabotError(f"{self.description}: no new frame for {age_s:.1f} s; the publisher stopped")
        t = np.asarray(truth, float)
        t = t[np.isfinite(t)]
        return Frame(image, float(t_exp), int(index), t if t.size else None)

    def close(self) -> None:
        _release(self)

    def __enter__(self) -> SharedFrameCamera:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
