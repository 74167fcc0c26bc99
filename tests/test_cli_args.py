"""Every option of every `pentabot` command is validated, and every generated bad value is
refused with one clear line: no traceback, a non-zero exit, nothing written, no coil on.

The values are generated from each option's validator (pentabot/cli_args.py): NaN, inf,
text for numbers, values just outside the declared range, huge numbers, missing files,
directories, binary and non-UTF-8 files, unwritable output paths, control characters. The
commands are called in-process (`pentabot.cli.main`); those that take a port get the
emulator's pty, whose coils must stay off throughout.
"""

from __future__ import annotations

import argparse
import collections
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from pentabot import cli_args
from pentabot.cli import walk_parsers

if TYPE_CHECKING:
    from pentabot.firmware.emulator import EmulatorProcess

PORT_FILLER = "@PORT@"
# what each command needs besides the option under test, so that only that option is wrong
REQUIRED: dict[tuple[str, ...], list[str]] = {
    ("run",): ["--port", PORT_FILLER, "--camera", "sim", "--controller", "model", "--duration-s", "0.05"],
    ("flash",): ["--port", PORT_FILLER, "--dry-run"],
    ("export",): ["--out", "@TMP@/x.onnx"],
}
PORT_COMMANDS = ("run", "board", "flash")


def _value_actions(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    out = []
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction,
                          argparse._StoreConstAction, argparse._CountAction)) or a.nargs == 0:
            continue
        out.append(a)
    return out


def test_every_option_that_takes_a_value_is_validated() -> None:
    """The guard: a new option without a cli_args type (or choices) fails here."""
    unvalidated = []
    n = 0
    for words, parser in walk_parsers():
        for a in _value_actions(parser):
            n += 1
            if a.choices is None and not cli_args.is_validated(a.type):
                unvalidated.append(f"pentabot {' '.join(words)} {'/'.join(a.option_strings) or a.dest}")
    assert n > 100
    assert not unvalidated, "options without a pentabot.cli_args type= (or choices=): " + ", ".join(unvalidated)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad")
    rng = np.random.default_rng(0)
    (d / "binary.toml").write_bytes(rng.integers(0, 256, 3000, dtype=np.uint8).tobytes())
    (d / "latin1.toml").write_bytes("name = 'Gr\xfc\xdfe'\n".encode("latin-1"))
    (d / "nul.json").write_bytes(b'{"a": 1}\x00\x00')
    (d / "garbage.toml").write_text("this is = not [ a config\n")
    (d / "a_dir").mkdir()
    (d / "plain.txt").write_text("not a folder\n")
    return {"binary": d / "binary.toml", "latin1": d / "latin1.toml", "nul": d / "nul.json", "dir": d / "a_dir",
            "file": d / "plain.txt", "garbage": d / "garbage.toml", "missing": d / "missing" / "nope.toml"}


def bad_values(action: argparse.Action, files: dict[str, Path]) -> list[str]:
    """Values this option must refuse, generated from its validator's declared kind and range."""
    info = getattr(action.type, "pentabot_info", {})
    kind = info.get("kind")
    if kind in ("number", "integer"):
        vals = ["nan", "inf", "-inf", "1e400", "abc", "", "0x1p3", "1,5"]
        lo, hi = info.get("lo"), info.get("hi")
        if kind == "integer":
            vals += ["1.5", "nan1"]
        if lo is not None:
            vals += [str(lo) if info.get("lo_open") else str(lo - 1), str(lo - 1e6), "-1e300"]
        if hi is not None:
            vals += [str(hi) if info.get("hi_open") else str(hi * 10 + 1), "1e300", "9" * 30]
        return vals
    if kind == "integer_list":
        vals = ["", ",", "1,,2", "a,b", "1.5", "nan", "0,1e400"]
        if info.get("lo") is not None:
            vals += [f"0,{info['lo'] - 1}"]
        return vals
    if kind == "text":
        vals = ["bad\x01control", "x" * (info["max_len"] + 1)]
        return vals + ([] if info.get("allow_empty") else [""])
    if kind == "input_file":
        vals = ["", str(files["missing"]), str(files["dir"])]
        return vals + ([str(files["binary"]), str(files["latin1"]), str(files["nul"]), str(files["garbage"])]
                       if info.get("text") else [str(files["garbage"])])
    if kind == "input_dir":
        return ["", str(files["missing"]), str(files["file"])]
    if kind == "output_file":
        return ["", str(files["dir"]), "/proc/pentabot/x.out", f"{files['file']}/x.out"]
    if kind == "output_dir":
        return ["", str(files["file"]), "/proc/pentabot", f"{files['file']}/sub"]
    if kind == "name_or_file":
        vals = ["", "no-such-name-or-file", str(files["dir"]), str(files["missing"])]
        text_bad = [str(files["binary"]), str(files["latin1"])] if info.get("text") else []
        return [*vals, str(files["garbage"]), *text_bad]
    if kind == "size":
        return ["0x0", "abc", "99999x1", "640x", "-640x480", "640x480x3"]
    if kind == "port":
        return ["", str(files["dir"]), str(files["file"])]
    if action.choices is not None:
        return ["not-a-choice", ""]
    raise AssertionError(f"no generator for {action}")


RUNTIME_PORTS = ["/dev/null", "/dev/zero", "/dev/urandom", "/dev/no-such-pentabot-port"]


def _argv(words: list[str], action: argparse.Action, value: str, port: str, tmp: Path) -> list[str]:
    fill = [port if x == PORT_FILLER else x.replace("@TMP@", str(tmp)) for x in REQUIRED.get(tuple(words[:1]), [])]
    if action.option_strings:
        opt = action.option_strings[-1]
        args = [f"{opt}={value}"] if opt.startswith("--") else [opt, value]
    else:
        args = [value]
    if words[:1] == ["export"] and action.option_strings:
        fill = [str(tmp), *fill]  # the RUN positional
    if "--port" in (action.option_strings or []):
        fill = [x for i, x in enumerate(fill) if not (x == "--port" or (i and fill[i - 1] == "--port"))]
    return [*words, *args, *fill]


def _snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


SLOW: list[tuple[float, str]] = []


def _check_one(argv: list[str], names: list[str], tmp: Path, capsys: pytest.CaptureFixture[str],
               emu: EmulatorProcess | None = None) -> str | None:
    """Run one bad command line; the reason it fails the contract, or None if it holds."""
    import time

    from pentabot.cli import main

    before = _snapshot(tmp)
    n_before = len(emu.duty_history()[0]) if emu is not None else 0
    t0 = time.perf_counter()
    try:
        rc = main(argv)
    except SystemExit as exc:  # main must return, never exit
        return f"raised SystemExit({exc.code})"
    elapsed = time.perf_counter() - t0
    SLOW.append((elapsed, " ".join(argv)))
    out, err = capsys.readouterr()
    if elapsed > 15:
        return f"took {elapsed:.0f} s to refuse it (a bad input must be refused before the work starts)"
    if emu is not None:
        _, duties = emu.duty_history()
        if np.any(duties[n_before:]):
            return "energized a coil on the emulator"
    lines = [line for line in err.splitlines() if line.strip()]
    if rc == 0:
        return f"exit 0 (stdout {out[-200:]!r})"
    if "Traceback" in err:
        return f"traceback: {err[-600:]}"
    if len(lines) != 1:
        return f"{len(lines)} lines on stderr: {err[-600:]!r}"
    if not any(n in lines[0] for n in names):
        return f"message does not name {names}: {lines[0]!r}"
    if _snapshot(tmp) != before:
        return f"wrote {sorted(_snapshot(tmp) - before)}"
    return None


def test_generated_bad_values_are_refused_clearly(files: dict[str, Path], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import functools
    import gettext

    from pentabot.firmware.emulator import EmulatorProcess

    # argparse looks its messages' translation files up on disk for every string of every parser it
    # builds (half of a `main` call that fails in the parser): cached for these ~2,800 calls
    monkeypatch.setattr(gettext, "find", functools.lru_cache(maxsize=None)(gettext.find))
    monkeypatch.chdir(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    counts: collections.Counter[str] = collections.Counter()
    failures = []
    with EmulatorProcess() as emu:
        for words, parser in walk_parsers():
            if not words:
                continue
            for action in _value_actions(parser):
                names = [*action.option_strings, action.dest, str(action.metavar)]
                for value in bad_values(action, files):
                    argv = _argv(words, action, value, emu.port, work)
                    # an option's value that passes the parser (a file) is named by its path instead
                    why = _check_one(argv, [*names, *([value] if len(value) > 3 else [])], tmp_path, capsys,
                                     emu if words[0] in PORT_COMMANDS else None)
                    counts[" ".join(words)] += 1
                    if why:
                        failures.append(f"pentabot {' '.join(argv)}: {why}")
            # ports that pass the parser but are no serial port: refused when opened
            if words[0] in PORT_COMMANDS and any("--port" in a.option_strings for a in _value_actions(parser)):
                for port in RUNTIME_PORTS:
                    fill = REQUIRED.get(tuple(words[:1]), [])
                    fill = [x for i, x in enumerate(fill) if not (x == "--port" or (i and fill[i - 1] == "--port"))]
                    extra = ["0.1"] if words == ["board", "duty"] else []
                    if words[0] == "flash":
                        continue  # flash --dry-run never opens the port (it checks that it exists)
                    argv = [*words, *extra, "--port", port, "--timeout", "0.3"] if words[0] == "board" \
                        else [*words, "--port", port, *fill]
                    why = _check_one(argv, ["--port", port, "serial port"], tmp_path, capsys, emu)
                    counts[" ".join(words)] += 1
                    if why:
                        failures.append(f"pentabot {' '.join(argv)}: {why}")
    report = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))
    print(f"\ngenerated bad inputs per command ({sum(counts.values())} in all): {report}")
    print("slowest:", sorted(SLOW, reverse=True)[:8])
    assert sum(counts.values()) > 1000
    assert not failures, f"{len(failures)} of {sum(counts.values())} bad inputs broke the contract:\n" + \
        "\n".join(failures[:40])


def test_validators_accept_good_values(files: dict[str, Path], tmp_path: Path) -> None:
    ca = cli_args
    assert ca.number(0, 1)("0.5") == 0.5 and ca.integer(1, 10)("5e0") == 5 and ca.integer(1, 10**7)("5_000") == 5000
    assert ca.SCENARIO("2d") == "2d" and ca.CONTROLLER("pentabot2d_ppo") == "pentabot2d_ppo"
    assert ca.output_file("out")(str(tmp_path / "new" / "deeper" / "x.csv"))
    assert ca.output_dir("out")(str(tmp_path / "new"))
    assert not (tmp_path / "new").exists()  # parsing creates nothing
    assert ca.input_file("f", text=True)(str(files["file"]))
    with pytest.raises(argparse.ArgumentTypeError, match="is a directory"):
        ca.input_file("scenario file")(str(files["dir"]))
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        with pytest.raises(argparse.ArgumentTypeError, match="cannot write"):
            ca.output_file("log")(str(ro / "x.csv"))
