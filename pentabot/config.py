"""Loading and validating config files (TOML or YAML) with messages that name the bad key.

A schema is a dict `key -> Field`; nested tables are `key -> dict`. `validate()` rejects
unknown keys, missing required keys, wrong types and out-of-range values, naming the
dotted key path and the file.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable

from pentabot.errors import ConfigError


@dataclass(frozen=True)
class Field:
    """One config key: its type, whether it is required, its default, bounds and doc."""

    type: type | tuple[type, ...]
    default: Any = None
    required: bool = False
    min: float | None = None
    max: float | None = None
    choices: tuple[Any, ...] | None = None
    doc: str = ""
    check: Callable[[Any], str | None] | None = None  # returns an error message or None


def check_input_file(path: str | Path, what: str = "input file", hint: str = "") -> Path:
    """`path` as a Path if it names a readable regular file; else a ConfigError naming it.

    `what` names the file's role in the message ("scenario file", "policy"); `hint` says
    what to do (appended after a semicolon). A directory is reported as a directory, not as
    missing, and a device or FIFO as not a regular file.
    """
    p = Path(path)
    tail = f"; {hint}" if hint else ""
    if str(path) == "":
        raise ConfigError(f"{what}: an empty path was given{tail}")
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ConfigError(f"{what} not found: {p}{tail}") from None
    except NotADirectoryError:
        raise ConfigError(f"{what} not found: {p} (a part of the path is not a folder){tail}") from None
    except OSError as exc:
        raise ConfigError(f"{what} {p}: cannot be read ({exc.strerror}){tail}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{what} {p} is a directory, not a file{tail}")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{what} {p} is not a regular file (a device, FIFO or socket){tail}")
    if not os.access(p, os.R_OK):
        raise ConfigError(f"{what} {p}: permission denied (not readable by this user){tail}")
    return p


def read_text(path: str | Path, what: str = "input file", hint: str = "") -> str:
    """The UTF-8 text of a readable file; a binary or non-UTF-8 file is one clear ConfigError."""
    p = check_input_file(path, what, hint)
    tail = f"; {hint}" if hint else ""
    data = p.read_bytes()
    if b"\x00" in data:
        raise ConfigError(f"{what} {p} is a binary file, not text{tail}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{what} {p} is not UTF-8 text (undecodable byte 0x{data[exc.start]:02x} on line {line})"
                          f"{tail}") from None


def load_file(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """Read a TOML (.toml) or YAML (.yaml/.yml) file into a dict, with clear errors."""
    p = Path(path)
    text = read_text(p, what)
    try:
        if p.suffix == ".toml":
            data = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            raise ConfigError(f"{p}: unknown config format {p.suffix!r}; use .toml or .yaml")
    except ConfigError:
        raise
    except Exception as exc:  # parser errors carry line numbers; keep them
        raise ConfigError(f"{p}: cannot parse: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a table of keys, got {type(data).__name__}")
    return data


def _type_name(t: type | tuple[type, ...]) -> str:
    if isinstance(t, tuple):
        return " or ".join(x.__name__ for x in t)
    return t.__name__


def validate(data: dict[str, Any], schema: dict[str, Any], where: str = "", prefix: str = "") -> dict[str, Any]:
    """Validate `data` against `schema`; return a new dict with defaults filled in.

    `where` names the file in messages; `prefix` is the dotted path of nested tables.
    """
    out: dict[str, Any] = {}
    loc = f"{where}: " if where else ""
    for key in data:
        if key not in schema:
            known = ", ".join(sorted(schema))
            raise ConfigError(f"{loc}unknown key '{prefix}{key}' (known keys: {known})")
    for key, spec in schema.items():
        path = f"{prefix}{key}"
        if isinstance(spec, dict):
            sub = data.get(key, {})
            if not isinstance(sub, dict):
                raise ConfigError(f"{loc}'{path}' must be a table")
            out[key] = validate(sub, spec, where, path + ".")
            continue
        if key not in data:
            if spec.required:
                raise ConfigError(f"{loc}missing required key '{path}' ({spec.doc})")
            out[key] = spec.default
            continue
        value = data[key]
        want = spec.type
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(want, tuple) and float in want and isinstance(value, int) and not isinstance(value, bool):
            value = float(value) if int not in want else value
        if (want is not bool and isinstance(value, bool)) or not isinstance(value, want):
            raise ConfigError(
                f"{loc}'{path}' must be {_type_name(want)}, got {type(value).__name__} {value!r}"
                + (f" ({spec.doc})" if spec.doc else "")
            )
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{loc}'{path}' must be finite, got {value!r}")
        if spec.min is not None and isinstance(value, (int, float)) and value < spec.min:
            raise ConfigError(f"{loc}'{path}' = {value!r} is below its minimum {spec.min} ({spec.doc})")
        if spec.max is not None and isinstance(value, (int, float)) and value > spec.max:
            raise ConfigError(f"{loc}'{path}' = {value!r} is above its maximum {spec.max} ({spec.doc})")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(f"{loc}'{path}' = {value!r} is not one of {list(spec.choices)}")
        if spec.check is not None:
            msg = spec.check(value)
            if msg:
                raise ConfigError(f"{loc}'{path}': {msg}")
        out[key] = value
    return out


def _toml_value(value: Any, key: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"dumps_toml: '{key}' = {value!r} is not finite")
        return repr(value) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, key) for v in value) + "]"
    raise ConfigError(f"dumps_toml: '{key}' has a value of type {type(value).__name__}, "
                      "which TOML files here do not hold")


def dumps_toml(data: dict[str, Any]) -> str:
    """A config dict as TOML text: scalars and lists first, then [tables] (one level of nesting)
    and [[arrays of tables]]; what `load_file` reads back to the same dict."""
    lines: list[str] = []
    tables: list[tuple[str, dict[str, Any]]] = []
    arrays: list[tuple[str, list[dict[str, Any]]]] = []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            arrays.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value, key)}")
    for key, rows in arrays:
        for row in rows:
            lines += ["", f"[[{key}]]"] + [f"{k} = {_toml_value(v, f'{key}.{k}')}" for k, v in row.items()]
    for key, table in tables:
        lines += ["", f"[{key}]"] + [f"{k} = {_toml_value(v, f'{key}.{k}')}" for k, v in table.items()]
    return "\n".join(lines) + "\n"
