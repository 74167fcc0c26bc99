#!/usr/bin/env python3
"""Turn protocol/golden.json into a C++ include for the native tests (stdlib only: runs in make).

Each golden frame becomes GOLDEN(CppType, seq, "name", {bytes...}, CppType{fields...}), with the
struct fields aggregate-initialized in wire order from the JSON, so the C++ test checks the
C++ encoder against the very bytes the Python codec is tested against.
"""

import json
import sys


def camel(snake: str) -> str:
    return "".join(p.capitalize() for p in snake.split("_"))


def init(value) -> str:
    if isinstance(value, list):
        return "{" + ", ".join(init(v) for v in value) + "}"
    return f"({int(value)})"


def main(src: str, dst: str) -> int:
    with open(src, encoding="utf-8") as fh:
        doc = json.load(fh)
    lines = ["// Generated from protocol/golden.json by firmware/tests/golden_to_inc.py at build time."]
    for fr in doc["frames"]:
        cls = camel(fr["message"])
        data = bytes.fromhex(fr["hex"])
        body = ", ".join(f"0x{b:02X}" for b in data)
        fields = ", ".join(init(v) for v in fr["fields"].values())
        lines.append(
            f'GOLDEN(proto::{cls}, {fr["seq"]}, "{fr["message"]}", ({{{body}}}), (proto::{cls}{{{fields}}}))'
        )
    with open(dst, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
