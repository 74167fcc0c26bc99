"""Loading and validating config files (TOML or YAML) with messages that name the bad key.

A schema is a dict `key -> Field`; nested tables are `key -> dict`. `validate()` rejects
unknown keys, missing required keys, wrong types and out-of-range values, naming the
dotted key path and the file.
"""

from __future__ import annotations

import math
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


def load_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML (.toml) or YAML (.yaml/.yml) file into a dict, with clear errors."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    text = p.read_text(encoding="utf-8")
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
