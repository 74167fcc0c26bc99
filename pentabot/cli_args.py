"""The one validation layer for command-line values: argparse `type=` factories.

Every option of every `pentabot` command that takes a value uses one of these as its
`type=` (or has `choices=`), so a bad number or path is refused while parsing, before
anything is opened or driven, with one line naming the option:

    pentabot run: error: argument --duration-s: must be a finite number in (0, 86400] s, got 'inf'

tests/test_cli_args.py walks every parser of `pentabot` (bench sub-benchmarks and board
actions included) and fails on an option that takes a value without a validated type, so a
new option cannot skip this. To adopt it in a new command:

    from pentabot import cli_args as ca

    p.add_argument("--period-ms", type=ca.number(lo=0.1, hi=1000, unit="ms"), default=10.0)
    p.add_argument("--count", type=ca.integer(lo=1, hi=1_000_000), default=10)
    p.add_argument("--seed", type=ca.SEED, default=0)
    p.add_argument("--duration-s", type=ca.number(lo=0, lo_open=True, hi=86400, unit="s"))
    p.add_argument("--config", type=ca.input_file("config file", text=True))
    p.add_argument("--scenario", type=ca.SCENARIO, default="2d")     # a built-in name or a file
    p.add_argument("--out", type=ca.output_file("figure"))           # its folder must be writable
    p.add_argument("--out", type=ca.output_dir("output folder"))
    p.add_argument("--name", type=ca.text("run name", max_len=100))  # free text, checked for sanity

Numbers: NaN and infinities are always refused; `lo`/`hi` are inclusive unless
`lo_open`/`hi_open`. Input files: must exist, be a regular file (a directory is reported as
a directory), be readable, and with `text=True` be UTF-8 without NUL bytes (the same check
as pentabot.config.read_text, which the config loaders use). Output paths: not a
directory (for files), and the nearest existing parent must be a writable folder; nothing
is created while parsing. Each factory returns a function marked `pentabot_validated`.

Layer 0: imports only the standard library, pentabot.errors and pentabot.config.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from pentabot.config import check_input_file, read_text
from pentabot.errors import ConfigError

MAX_RUN_S = 86400.0  # the longest run a command line may ask for (a day)


def _mark(fn: Callable[[str], Any], what: str, **info: Any) -> Callable[[str], Any]:
    """Mark `fn` as validated; `info` (kind, bounds, ...) lets tests generate values it must refuse."""
    fn.pentabot_validated = True  # type: ignore[attr-defined]
    fn.pentabot_info = {"kind": what, **info}  # type: ignore[attr-defined]
    fn.__name__ = what  # argparse names the type in "invalid <name> value" messages
    return fn


def is_validated(type_fn: Any) -> bool:
    """True if `type_fn` is one of this module's validators (the parser-walking test uses it)."""
    return bool(getattr(type_fn, "pentabot_validated", False))


def _fmt(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}{u}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_fmt(lo)}{u}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {_fmt(hi)}{u}"
    return f"(any finite value){u}"


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
           unit: str = "") -> Callable[[str], float]:
    """A finite float in the given range (NaN, inf and text refused)."""
    rng = _range_text(lo, hi, lo_open, hi_open, unit)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be a number {rng}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number {rng}, got {text!r}")
        if (lo is not None and (value < lo or (lo_open and value == lo))) or \
                (hi is not None and (value > hi or (hi_open and value == hi))):
            raise argparse.ArgumentTypeError(f"must be {rng}, got {text!r}")
        return value

    return _mark(parse, "number", lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)


def integer(lo: int | None = None, hi: int | None = None, *, unit: str = "") -> Callable[[str], int]:
    """A whole number in [lo, hi]; accepts 5e6 and 5_000_000 for 5000000."""
    rng = _range_text(lo, hi, False, False, unit)

    def parse(text: str) -> int:
        t = str(text).strip().replace("_", "")
        try:
            value = int(t)
        except ValueError:
            try:
                f = float(t)
            except ValueError:
                raise argparse.ArgumentTypeError(f"must be a whole number {rng}, got {text!r}") from None
            if not math.isfinite(f) or f != int(f):
                raise argparse.ArgumentTypeError(f"must be a whole number {rng}, got {text!r}") from None
            value = int(f)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must be a whole number {rng}, got {text!r}")
        return value

    return _mark(parse, "integer", lo=lo, hi=hi)


def integer_list(lo: int | None = None, hi: int | None = None, *, example: str = "0,1,2") -> Callable[[str], list[int]]:
    """A comma-separated list of one or more whole numbers, each in [lo, hi] (e.g. seeds '0,1,2,3,4')."""
    one = integer(lo, hi)

    def parse(text: str) -> list[int]:
        parts = [p.strip() for p in str(text).split(",")]
        if not any(parts) or "" in parts[:-1]:
            raise argparse.ArgumentTypeError(f"must be a comma-separated list of whole numbers, e.g. {example}, "
                                             f"got {text!r}")
        try:
            return [one(p) for p in parts if p]
        except argparse.ArgumentTypeError as e:
            raise argparse.ArgumentTypeError(f"each item {e}; e.g. {example}") from None

    return _mark(parse, "integer_list", lo=lo, hi=hi)


SEED = integer(0, 2**32 - 1)
BAUD = integer(50, 4_000_000, unit="baud")   # what a serial port can be set to
PACED_BAUD = integer(0, 4_000_000, unit="baud (0 = unpaced)")
PROBABILITY = number(0.0, 1.0)


def text(what: str, max_len: int = 200, pattern: str | None = None, allow_empty: bool = False) -> Callable[[str], str]:
    """Free text (a name, a list): no control characters, at most max_len; optional regex."""
    rx = re.compile(pattern) if pattern else None

    def parse(value: str) -> str:
        if not value and not allow_empty:
            raise argparse.ArgumentTypeError(f"{what} must not be empty")
        if len(value) > max_len:
            raise argparse.ArgumentTypeError(f"{what} is longer than {max_len} characters")
        if any(ord(c) < 32 for c in value):
            raise argparse.ArgumentTypeError(f"{what} must not contain control characters, got {value!r}")
        if rx is not None and not rx.fullmatch(value):
            raise argparse.ArgumentTypeError(f"{what} {value!r} is not valid (expected {pattern})")
        return value

    return _mark(parse, "text", max_len=max_len, allow_empty=allow_empty)


def _check_readable(value: str, what: str, hint: str, text: bool) -> None:
    """A readable regular file (UTF-8 text without NUL bytes if `text`), else ConfigError."""
    if text:
        read_text(value, what, hint)
    else:
        check_input_file(value, what, hint)


def input_file(what: str, text: bool = False, hint: str = "") -> Callable[[str], str]:
    """An existing, readable regular file (UTF-8 text without NUL bytes if `text`)."""

    def parse(value: str) -> str:
        try:
            _check_readable(value, what, hint, text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return value

    return _mark(parse, "input_file", text=text)


def input_dir(what: str) -> Callable[[str], str]:
    """An existing, readable folder."""

    def parse(value: str) -> str:
        p = Path(value)
        if not value:
            raise argparse.ArgumentTypeError(f"{what}: an empty path was given")
        if not p.exists():
            raise argparse.ArgumentTypeError(f"{what} not found: {p}")
        if not p.is_dir():
            raise argparse.ArgumentTypeError(f"{what} {p} is a file, not a folder")
        if not os.access(p, os.R_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{what} {p}: permission denied")
        return value

    return _mark(parse, "input_dir")


def _writable_parent(p: Path, what: str) -> None:
    """The nearest existing ancestor of p must be a writable folder (nothing is created here)."""
    parent = p.parent if str(p.parent) else Path(".")
    anc = parent
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise argparse.ArgumentTypeError(f"{what} {p}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{what} {p}: cannot write in {anc} (permission denied or read-only)")
    # /proc and /sys report write access for root but accept no new files
    real = str(anc.resolve())
    if real == "/proc" or real.startswith(("/proc/", "/sys/")) or real == "/sys":
        raise argparse.ArgumentTypeError(f"{what} {p}: {anc} is a kernel interface, not a folder for files")


def output_file(what: str, suffixes: Iterable[str] | None = None, stdout: bool = False) -> Callable[[str], str]:
    """A file path this user can create or overwrite: not a directory, in a writable folder
    ('-' too with `stdout=True`: standard output)."""
    allowed = tuple(suffixes) if suffixes else ()

    def parse(value: str) -> str:
        if stdout and value == "-":
            return value
        if not value:
            raise argparse.ArgumentTypeError(f"{what}: an empty path was given")
        p = Path(value)
        if p.is_dir():
            raise argparse.ArgumentTypeError(f"{what} {p} is a directory: give a file path")
        if p.exists() and not p.is_file():
            raise argparse.ArgumentTypeError(f"{what} {p} exists and is not a regular file")
        if p.exists() and not os.access(p, os.W_OK):
            raise argparse.ArgumentTypeError(f"{what} {p}: not writable (permission denied)")
        if allowed and p.suffix.lower() not in allowed:
            raise argparse.ArgumentTypeError(f"{what} {p} must end in {' or '.join(allowed)}")
        _writable_parent(p, what)
        return value

    return _mark(parse, "output_file")


def output_dir(what: str) -> Callable[[str], str]:
    """A folder this user can create or write into (nothing is created while parsing)."""

    def parse(value: str) -> str:
        if not value:
            raise argparse.ArgumentTypeError(f"{what}: an empty path was given")
        p = Path(value)
        if p.exists() and not p.is_dir():
            raise argparse.ArgumentTypeError(f"{what} {p} is a file, not a folder")
        if p.is_dir():
            if not os.access(p, os.W_OK | os.X_OK):
                raise argparse.ArgumentTypeError(f"{what} {p}: cannot write in it (permission denied or read-only)")
            _writable_parent(p / "x", what)
        else:
            _writable_parent(p, what)
        return value

    return _mark(parse, "output_dir")


def name_or_file(what: str, names: Callable[[], Iterable[str]], text: bool = True,
                 hint: str = "", file_what: str | None = None) -> Callable[[str], str]:
    """A built-in name (from `names()`, called at parse time) or a readable file.

    A value that is neither: "unknown WHAT 'x': use one of ..." if it looks like a name,
    "FILE_WHAT not found: x" if it looks like a path (has a folder or a suffix).
    """
    file_what = file_what or f"{what} file"

    def parse(value: str) -> str:
        if value in set(names()):
            return value
        if not value:
            raise argparse.ArgumentTypeError(f"{what}: an empty name was given")
        known = ", ".join(sorted(names()))
        try:
            _check_readable(value, what, hint, text)
        except ConfigError as exc:
            msg = str(exc)
            if "not found" in msg:
                looks_like_path = "/" in value or Path(value).suffix != ""
                msg = (f"{file_what} not found: {value}" + (f"; {hint}" if hint else "") if looks_like_path
                       else f"unknown {what} {value!r}: use one of {known}, or a path to a file")
            raise argparse.ArgumentTypeError(msg) from None
        return value

    return _mark(parse, "name_or_file", text=text)


def _scenario_names() -> list[str]:
    from pentabot.model.scenario import BUILTIN_SCENARIOS

    return list(BUILTIN_SCENARIOS)


def _scenario_list(value: str) -> str:
    names = [s.strip() for s in value.split(",") if s.strip()]
    if not names:
        raise argparse.ArgumentTypeError("needs at least one of 2d, 3d, transport or a scenario .toml path")
    for n in names:
        SCENARIO(n)
    return value


SCENARIO = name_or_file("scenario", _scenario_names)
SCENARIO_LIST = _mark(_scenario_list, "name_or_file", text=True)


def _controller_names() -> list[str]:
    from pentabot.policies import shipped_policies

    return ["pid", "model"] + [n for p in shipped_policies() for n in (p.stem, p.name)]


CONTROLLER = name_or_file("controller", _controller_names, text=False, file_what="policy file",
                          hint="use pid, model, a shipped policy's name or an exported .onnx file")
POLICY = name_or_file("policy", lambda: [n for n in _controller_names() if n not in ("pid", "model")], text=False,
                      file_what="policy file",
                      hint="export one with `pentabot export RUN --out X.onnx`")


def camera_size(value: str) -> str:
    """WxH, each in 16..8192 pixels."""
    m = re.fullmatch(r"\s*(\d{1,5})\s*[xX]\s*(\d{1,5})\s*", value)
    if not m or not all(16 <= int(g) <= 8192 for g in m.groups()):
        raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT in pixels (16..8192 each), e.g. 640x480; got {value!r}")
    return value


CAMERA_SIZE = _mark(camera_size, "size")


def serial_port(value: str) -> str:
    """A serial port path (or a pyserial URL): refuses an empty name and paths that cannot be a
    port (a folder, a regular file); the link checks the rest when it opens it."""
    if not value:
        raise argparse.ArgumentTypeError("an empty port name was given")
    if "://" in value:
        return value
    p = Path(value)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{p} is a directory, not a serial port")
    if p.is_file():
        raise argparse.ArgumentTypeError(f"{p} is a regular file, not a serial port (a board is /dev/ttyACM0 or "
                                         "/dev/ttyUSB0; the emulator prints a /dev/pts/N)")
    return value


SERIAL_PORT = _mark(serial_port, "port")


# `--spin-us` of run, hil and bench latency (LoopConfig.spin_s): one type and one help text
SPIN_US = number(0, 100_000, unit="us")
SPIN_HELP = ("frame-synced loop: sleep only until N us before the next frame is due, then poll the camera for it "
             "(the CPU stays awake and its caches warm; costs N us of CPU per cycle; must be under the period). "
             "With --realtime keep N plus the cycle's work under ~90 %% of the period: the kernel stops SCHED_FIFO "
             "tasks that take more than 95 %% of a CPU for the rest of each second (sched_rt_runtime_us). "
             "Default 0: sleep until the frame comes")
