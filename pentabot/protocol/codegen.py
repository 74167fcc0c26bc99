"""Generate the C++ header and the Python module of the protocol from protocol/spec.yaml.

    python -m pentabot.protocol.codegen            # (re)write both files
    python -m pentabot.protocol.codegen --check    # exit 1 if regenerating would change a byte

Outputs: firmware/core/protocol_gen.h and protocol/generated.py. Both are committed; the
spec hash (CRC-32 of the canonical JSON of the parsed spec) is emitted in both.
"""

from __future__ import annotations

import argparse
import json
import keyword
import re
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

PACKAGE_DIR = Path(__file__).resolve().parent
ROOT = PACKAGE_DIR.parents[1]  # codegen runs from a source checkout: spec and C++ live there
SPEC_PATH = ROOT / "protocol" / "spec.yaml"
CPP_OUT = ROOT / "firmware" / "core" / "protocol_gen.h"
PY_OUT = PACKAGE_DIR / "generated.py"

# type -> (struct code, size in bytes, C++ type, min, max)
TYPES: dict[str, tuple[str, int, str, int, int]] = {
    "u8": ("B", 1, "uint8_t", 0, 0xFF),
    "i8": ("b", 1, "int8_t", -0x80, 0x7F),
    "u16": ("H", 2, "uint16_t", 0, 0xFFFF),
    "i16": ("h", 2, "int16_t", -0x8000, 0x7FFF),
    "u32": ("I", 4, "uint32_t", 0, 0xFFFFFFFF),
    "i32": ("i", 4, "int32_t", -0x80000000, 0x7FFFFFFF),
}
DIRECTIONS = ("host_to_board", "board_to_host")


class SpecError(Exception):
    """The spec file is inconsistent (duplicate id, unknown type, frame too long, ...)."""


@dataclass(frozen=True)
class FieldSpec:
    """One field of a message, as the generators need it."""

    name: str
    type: str
    count: int  # 1 = scalar
    unit: str
    range: tuple[int, int] | None
    enum: str | None
    doc: str

    @property
    def size(self) -> int:
        return TYPES[self.type][1] * self.count


@dataclass(frozen=True)
class MessageSpec:
    """One message: id, direction and fields in wire order."""

    name: str
    id: int
    direction: str
    doc: str
    fields: tuple[FieldSpec, ...]

    @property
    def payload_size(self) -> int:
        return sum(f.size for f in self.fields)

    @property
    def class_name(self) -> str:
        return camel(self.name)


_NAME_RE = re.compile(r"[a-z][a-z0-9_]*")
_ENUM_MEMBER_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
# names that compile in neither language as a field, class or enum member
_CPP_KEYWORDS = frozenset([
    "alignas", "alignof", "and", "and_eq", "asm", "auto", "bitand", "bitor", "bool", "break", "case", "catch",
    "char", "class", "compl", "const", "constexpr", "const_cast", "continue", "decltype", "default", "delete", "do",
    "double", "dynamic_cast", "else", "enum", "explicit", "export", "extern", "false", "float", "for", "friend",
    "goto", "if", "inline", "int", "long", "mutable", "namespace", "new", "noexcept", "not", "not_eq", "nullptr",
    "operator", "or", "or_eq", "private", "protected", "public", "register", "reinterpret_cast", "return", "short",
    "signed", "sizeof", "static", "static_assert", "static_cast", "struct", "switch", "template", "this",
    "thread_local", "throw", "true", "try", "typedef", "typeid", "typename", "union", "unsigned", "using", "virtual",
    "void", "volatile", "wchar_t", "while", "xor", "xor_eq",
])


def check_name(kind: str, value: Any, pattern: re.Pattern[str] = _NAME_RE) -> str:
    """A spec name usable as a Python and C++ identifier, else SpecError naming it.

    YAML 1.1 reads unquoted on/off/yes/no/true/false as booleans and 1e3 as a number: such a
    "name" arrives here as a bool or a number, and the message says to quote it.
    """
    if not isinstance(value, str):
        raise SpecError(f"{kind} {value!r} is a {type(value).__name__}, not a name: YAML reads unquoted "
                        "on/off/yes/no/true/false as booleans and digits as numbers; quote it ('on')")
    if not pattern.fullmatch(value):
        raise SpecError(f"{kind} {value!r} must match {pattern.pattern}")
    if keyword.iskeyword(value) or keyword.issoftkeyword(value) or value in _CPP_KEYWORDS:
        raise SpecError(f"{kind} {value!r} is a Python or C++ keyword: choose another name")
    return value


def camel(snake: str) -> str:
    """identify_reply -> IdentifyReply."""
    return "".join(part.capitalize() for part in snake.split("_"))


def load_spec(path: Path = SPEC_PATH) -> dict[str, Any]:
    """Parse the spec YAML into plain data."""
    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def spec_hash(spec: dict[str, Any]) -> int:
    """CRC-32 of the canonical JSON of the parsed spec (sorted keys, no whitespace)."""
    canonical = json.dumps(spec, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return zlib.crc32(canonical.encode("ascii")) & 0xFFFFFFFF


def parse_messages(spec: dict[str, Any]) -> list[MessageSpec]:
    """Validate the messages section and return it in file order."""
    framing = spec["framing"]
    overhead = framing["header_bytes"] + framing["crc_bytes"]
    seen_ids: dict[int, str] = {}
    seen_names: set[str] = set()
    out: list[MessageSpec] = []
    for raw in spec["messages"]:
        name, mid, direction = check_name("message name", raw["name"]), int(raw["id"]), raw["direction"]
        if name in seen_names:
            raise SpecError(f"message {name!r} defined twice")
        if mid in seen_ids:
            raise SpecError(f"message id 0x{mid:02X} used by {seen_ids[mid]!r} and {name!r}")
        if direction not in DIRECTIONS:
            raise SpecError(f"message {name!r}: direction must be one of {DIRECTIONS}")
        if (direction == "host_to_board") != (mid < 0x80) or mid == 0:
            raise SpecError(f"message {name!r}: id 0x{mid:02X} outside its direction's range")
        seen_ids[mid] = name
        seen_names.add(name)
        fields = []
        field_names: set[str] = set()
        for f in raw.get("fields") or []:
            check_name(f"field name in message {name!r}:", f["name"])
            if f["name"] in field_names or f["name"] in RESERVED_FIELD_NAMES:
                raise SpecError(f"{name}.{f['name']}: defined twice, or clashes with a generated attribute")
            field_names.add(f["name"])
            if f["type"] not in TYPES:
                raise SpecError(f"{name}.{f['name']}: unknown type {f['type']!r}")
            rng = tuple(f["range"]) if "range" in f else None
            if f.get("enum") and f["enum"] not in spec["enums"]:
                raise SpecError(f"{name}.{f['name']}: unknown enum {f['enum']!r}")
            fields.append(
                FieldSpec(
                    f["name"],
                    f["type"],
                    int(f.get("count", 1)),
                    f.get("unit", ""),
                    rng,
                    f.get("enum"),
                    f.get("doc", ""),
                )
            )
        msg = MessageSpec(name, mid, direction, " ".join(str(raw.get("doc", "")).split()), tuple(fields))
        if msg.payload_size + overhead > framing["max_raw_bytes"]:
            raise SpecError(f"message {name!r}: {msg.payload_size} payload bytes do not fit a frame")
        out.append(msg)
    return out


RESERVED_FIELD_NAMES = frozenset({"name", "encode", "decode", "payload"})


def _enum_members(enum: dict[str, Any]) -> list[tuple[str, int, str]]:
    members = []
    for key, val in enum["values"].items():
        check_name("enum member", key, _ENUM_MEMBER_RE)
        number = (1 << val["bit"]) if enum["kind"] == "bitfield" else val["value"]
        members.append((key, number, val.get("doc", "")))
    return members


def _scalar_constants(spec: dict[str, Any]) -> list[tuple[str, int, int, str]]:
    """(snake_case name, value, hex digits or 0 for decimal, doc) of every framing and spec constant.

    Both generated languages take their scalar constants from this one list, so the C++ header and
    the Python module cannot disagree on a name or a value.
    """
    fr = spec["framing"]
    crc = fr["crc"]
    rows = [
        ("max_frame_bytes", fr["max_frame_bytes"], 0, "encoded, incl. delimiter"),
        ("max_raw_bytes", fr["max_raw_bytes"], 0, "id + seq + payload + crc"),
        ("header_bytes", fr["header_bytes"], 0, ""),
        ("crc_bytes", fr["crc_bytes"], 0, ""),
        ("crc_poly", crc["poly"], 4, crc["name"]),
        ("crc_init", crc["init"], 4, ""),
        ("crc_check", crc["check"], 4, "CRC of the ASCII bytes 123456789"),
    ]
    rows += [(key, c["value"], 0, c["doc"]) for key, c in spec["constants"].items()]
    return rows


_CPP_PREAMBLE = """\
// Generated from protocol/spec.yaml by protocol/codegen.py: do not edit; regenerate.
// Protocol constants, enums and packed little-endian codecs of every message (no heap).
#pragma once
#include <stdint.h>

namespace pentabot {
namespace proto {
"""

_PY_PREAMBLE = '''\
"""Generated from protocol/spec.yaml by protocol/codegen.py: do not edit; regenerate.

Protocol constants, enums and one dataclass per message with its little-endian struct layout.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import ClassVar
'''


# ----------------------------------------------------------------------------- C++


def render_cpp(spec: dict[str, Any]) -> str:
    """The firmware header: constants, enums, one struct + encode/decode per message."""
    h = spec_hash(spec)
    msgs = parse_messages(spec)
    L: list[str] = [*_CPP_PREAMBLE.split("\n")]
    w = L.append
    w(f"constexpr uint8_t kVersionMajor = {spec['version']['major']};")
    w(f"constexpr uint8_t kVersionMinor = {spec['version']['minor']};")
    w(f"constexpr uint32_t kSpecHash = 0x{h:08X}UL;")
    for key, value, hex_digits, doc in _scalar_constants(spec):
        ctype = "uint16_t" if value > 0xFF else "uint8_t"
        text = f"0x{value:0{hex_digits}X}" if hex_digits else str(value)
        w(f"constexpr {ctype} k{camel(key)} = {text};" + (f"  // {doc}" if doc else ""))
    w("")
    for ename, enum in spec["enums"].items():
        ctype = TYPES[enum["type"]][2]
        w(f"// {enum['doc']}")
        w(f"namespace {ename} {{")
        for key, number, doc in _enum_members(enum):
            w(f"constexpr {ctype} k{camel(key)} = 0x{number:X};  // {doc}")
        w("}")
        w("")
    for m in msgs:
        w(f"// {m.name} ({m.direction}): {m.doc}")
        w(f"struct {m.class_name} {{")
        w(f"  static constexpr uint8_t kId = 0x{m.id:02X};")
        w(f"  static constexpr uint8_t kSize = {m.payload_size};")
        for f in m.fields:
            ctype = TYPES[f.type][2]
            arr = f"[{f.count}]" if f.count > 1 else ""
            unit = f" [{f.unit}]" if f.unit else ""
            w(f"  {ctype} {f.name}{arr};  // {f.doc}{unit}")
        w("};")
        w("")
    w("namespace detail {")
    # Each put takes its own width: 32-bit shifts cost the AVR dearly.
    w("#define PENTABOT_PROTO_INLINE __attribute__((always_inline)) inline")
    w("PENTABOT_PROTO_INLINE void put_u8(uint8_t*& p, uint8_t v) { *p++ = v; }")
    w("PENTABOT_PROTO_INLINE void put_u16(uint8_t*& p, uint16_t v) { *p++ = (uint8_t)v; *p++ = (uint8_t)(v >> 8); }")
    w("PENTABOT_PROTO_INLINE void put_u32(uint8_t*& p, uint32_t v) {")
    w("  *p++ = (uint8_t)v; *p++ = (uint8_t)(v >> 8); *p++ = (uint8_t)(v >> 16); *p++ = (uint8_t)(v >> 24);")
    w("}")
    w("inline uint8_t get_u8(const uint8_t*& p) { return *p++; }")
    w(
        "inline uint16_t get_u16(const uint8_t*& p) { uint16_t v = (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); "
        "p += 2; return v; }"
    )
    w("inline uint32_t get_u32(const uint8_t*& p) {")
    w("  uint32_t v = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);")
    w("  p += 4;")
    w("  return v;")
    w("}")
    w("}  // namespace detail")
    w("")
    bits = {1: "u8", 2: "u16", 4: "u32"}
    for m in msgs:
        cn = m.class_name
        w(f"// Writes {cn}::kSize bytes; returns the count.")
        w(f"inline uint8_t encode_payload(const {cn}& m, uint8_t* out) {{")
        if not m.fields:
            w("  (void)m;")
            w("  (void)out;")
        else:
            w("  uint8_t* p = out;")
            for f in m.fields:
                put = f"detail::put_{bits[TYPES[f.type][1]]}"
                cast = f"(uint{TYPES[f.type][1] * 8}_t)"
                if f.count > 1:
                    w(f"  for (uint8_t i = 0; i < {f.count}; ++i) {put}(p, {cast}m.{f.name}[i]);")
                else:
                    w(f"  {put}(p, {cast}m.{f.name});")
        w(f"  return {cn}::kSize;")
        w("}")
        w(f"// False (m untouched) unless len == {cn}::kSize.")
        w(f"inline bool decode_payload(const uint8_t* in, uint8_t len, {cn}& m) {{")
        w(f"  if (len != {cn}::kSize) return false;")
        if not m.fields:
            w("  (void)in;")
            w("  (void)m;")
        else:
            w("  const uint8_t* p = in;")
            for f in m.fields:
                get = f"detail::get_{bits[TYPES[f.type][1]]}"
                ctype = TYPES[f.type][2]
                if f.count > 1:
                    w(f"  for (uint8_t i = 0; i < {f.count}; ++i) m.{f.name}[i] = ({ctype}){get}(p);")
                else:
                    w(f"  m.{f.name} = ({ctype}){get}(p);")
        w("  return true;")
        w("}")
        w("")
    w("// Payload size of a known message id, or -1 for an unknown id.")
    w("inline int16_t payload_size(uint8_t id) {")
    w("  switch (id) {")
    for m in msgs:
        w(f"    case {m.class_name}::kId: return {m.class_name}::kSize;")
    w("    default: return -1;")
    w("  }")
    w("}")
    w("")
    w("}  // namespace proto")
    w("}  // namespace pentabot")
    w("")
    return "\n".join(L)


# ----------------------------------------------------------------------------- Python


def render_python(spec: dict[str, Any]) -> str:
    """The host module: constants, enums, one dataclass per message with struct layout."""
    h = spec_hash(spec)
    msgs = parse_messages(spec)
    L: list[str] = [*_PY_PREAMBLE.split("\n")]
    w = L.append
    w(f"PROTOCOL_VERSION = ({spec['version']['major']}, {spec['version']['minor']})")
    w(f"SPEC_HASH = 0x{h:08X}")
    for key, value, hex_digits, doc in _scalar_constants(spec):
        text = f"0x{value:0{hex_digits}X}" if hex_digits else str(value)
        w(f"{key.upper()} = {text}" + (f"  # {doc}" if doc else ""))
    w("")
    for ename, enum in spec["enums"].items():
        base = "enum.IntFlag" if enum["kind"] == "bitfield" else "enum.IntEnum"
        w("")
        w(f"class {camel(ename)}({base}):")
        w(f'    """{enum["doc"]}"""')
        w("")
        for key, number, doc in _enum_members(enum):
            w(f"    {key.upper()} = 0x{number:X}  # {doc}")
        w("")
    w("")
    w("@dataclass(frozen=True)")
    w("class FieldInfo:")
    w('    """One field of a message: wire type, array count, unit, documented range."""')
    w("")
    w("    name: str")
    w("    type: str")
    w("    count: int")
    w("    unit: str")
    w("    range: tuple[int, int] | None")
    w("    doc: str")
    w("")
    w("")
    w("class Message:")
    w('    """Base of every message dataclass."""')
    w("")
    w("    MSG_ID: ClassVar[int]")
    w("    NAME: ClassVar[str]")
    w("    DIRECTION: ClassVar[str]")
    w("    FORMAT: ClassVar[struct.Struct]")
    w("    FIELDS: ClassVar[tuple[FieldInfo, ...]]")
    w("")
    for m in msgs:
        fmt = "<" + "".join((str(f.count) if f.count > 1 else "") + TYPES[f.type][0] for f in m.fields)
        w("")
        w("@dataclass(frozen=True)")
        w(f"class {m.class_name}(Message):")
        w(f'    """{m.name} ({m.direction}): {m.doc}"""')
        w("")
        w(f"    MSG_ID: ClassVar[int] = 0x{m.id:02X}")
        w(f"    NAME: ClassVar[str] = {m.name!r}")
        w(f"    DIRECTION: ClassVar[str] = {m.direction!r}")
        w(f"    FORMAT: ClassVar[struct.Struct] = struct.Struct({fmt!r})")
        w("    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (")
        for f in m.fields:
            w(f"        FieldInfo({f.name!r}, {f.type!r}, {f.count}, {f.unit!r}, {f.range!r}, {f.doc!r}),")
        w("    )")
        if m.fields:
            w("")
        for f in m.fields:
            unit = f" [{f.unit}]" if f.unit else ""
            if f.count > 1:
                w(f"    {f.name}: tuple[int, ...] = {tuple([0] * f.count)!r}  # {f.doc}{unit}")
            else:
                w(f"    {f.name}: int = 0  # {f.doc}{unit}")
        w("")
    w("")
    w("MESSAGES: dict[int, type[Message]] = {")
    for m in msgs:
        w(f"    0x{m.id:02X}: {m.class_name},")
    w("}")
    w("")
    return "\n".join(L)


def outputs(spec_path: Path = SPEC_PATH) -> dict[Path, str]:
    """Every generated file and its content; the Python module is compiled first, so a spec
    that would generate a broken module raises SpecError and nothing is written."""
    spec = load_spec(spec_path)
    if not isinstance(spec, dict):
        raise SpecError("the spec must be a YAML mapping")
    for ename in spec.get("enums") or {}:
        check_name("enum name", ename)
    py = render_python(spec)
    try:
        compile(py, str(PY_OUT), "exec")
    except SyntaxError as exc:
        raise SpecError(f"the generated Python module would not compile (line {exc.lineno}: {exc.msg}); "
                        "nothing was written") from None
    return {CPP_OUT: render_cpp(spec), PY_OUT: py}


def _shown(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def main(argv: list[str] | None = None) -> int:
    """CLI entry: write or check the generated files."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="do not write; exit 1 if a file would change")
    ap.add_argument("--spec", type=Path, default=SPEC_PATH,
                    help="the spec to generate from (default protocol/spec.yaml)")
    args = ap.parse_args(argv)
    try:
        files = outputs(args.spec)
    except (SpecError, KeyError, TypeError, ValueError, OSError, yaml.YAMLError) as exc:
        print(f"error: {args.spec}: {exc}", file=sys.stderr)
        return 2
    stale = []
    for path, text in files.items():
        current = path.read_text(encoding="utf-8") if path.exists() else None
        if current != text:
            stale.append(path)
            if not args.check:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(text, encoding="utf-8")
    if args.check and stale:
        for path in stale:
            print(f"stale: {_shown(path)} differs from what {SPEC_PATH.name} generates", file=sys.stderr)
        print("run: python -m pentabot.protocol.codegen", file=sys.stderr)
        return 1
    for path in stale:
        print(f"wrote {_shown(path)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
