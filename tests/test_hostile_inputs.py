"""The hostile-input findings of issue 12, one test each (each failed before its fix)."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pentabot import protocol as proto
from pentabot.cli import main
from pentabot.errors import ConfigError, EXIT_CODES, PentabotError
from pentabot.model.scenario import load_scenario


def _one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# -- 1: config files that are not UTF-8 text ---------------------------------------------------

def test_binary_and_non_utf8_configs_are_one_clear_error(tmp_path: Path) -> None:
    from pentabot.host.calibration import load_calibration
    from pentabot.host.targets_file import load_targets
    from pentabot.model.controllers.gains import load_gains

    binary = tmp_path / "x.toml"
    binary.write_bytes(np.random.default_rng(1).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    latin = tmp_path / "l.toml"
    latin.write_bytes("targets_m = [[0.0, 0.0]] # Gr\xfc\xdfe\n".encode("latin-1"))
    scn = load_scenario("2d")
    for load in (load_scenario, lambda p: load_targets(p, scn), lambda p: load_gains("pid", scn, p),
                 load_calibration):
        for path in (binary, latin):
            with pytest.raises(ConfigError, match="binary file|not UTF-8"):
                load(path)


def test_plot_on_a_binary_csv_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "t.csv"
    log.write_bytes(bytes(range(256)) * 20)
    assert main(["plot", str(log)]) == 2
    assert "not a text CSV" in _one_line(capsys.readouterr().err)
    log.write_text("a,b\n1,2\n")  # text, but not a telemetry log
    assert main(["plot", str(log)]) == 2
    assert "not a telemetry log" in _one_line(capsys.readouterr().err)


def test_a_torn_nul_filled_last_line_of_a_log_is_skipped(tmp_path: Path) -> None:
    from pentabot.host.telemetry_log import read_log

    log = tmp_path / "t.csv"
    log.write_bytes(b"cycle,t_s\n0,0.0\n1,0.01\n\x00\x00\x00\x00")  # power loss on ext4
    _, rows = read_log(log)
    assert [r["cycle"] for r in rows] == ["0", "1"]


# -- a directory is a directory, not "not found" ------------------------------------------------

def test_a_directory_is_reported_as_a_directory(tmp_path: Path) -> None:
    from pentabot.host.targets_file import load_targets
    from pentabot.model.controllers.factory import make_controller

    scn = load_scenario("2d")
    for load in (load_scenario, lambda p: load_targets(p, scn), lambda p: make_controller(str(p), scn)):
        with pytest.raises(ConfigError, match="is a directory"):
            load(tmp_path)


# -- 2, 3: numbers never validated; files with absurd durations ----------------------------------

@pytest.mark.parametrize("argv, option", [
    (["demo", "--dwell-s", "0"], "--dwell-s"), (["demo", "--dwell-s", "nan"], "--dwell-s"),
    (["demo", "--seed", "-1"], "--seed"), (["demo", "--switches", "0"], "--switches"),
    (["demo", "--inject", "nan", "--inject-at-s=-1"], "--inject-at-s"),
    (["demo", "--inject", "stall", "--inject-at-s", "nan"], "--inject-at-s"),
    (["demo", "--out", "/proc/nope"], "--out"), (["demo", "--period-ms", "1e-9"], "--period-ms"),
    (["run", "--port", "/dev/null", "--duration-s", "inf"], "--duration-s"),
    (["run", "--port", "/dev/null", "--duration-s", "1e12"], "--duration-s"),
    (["run", "--port", "/dev/null", "--period-ms", "nan"], "--period-ms"),
    (["run", "--port", "/dev/null", "--period-ms=-10"], "--period-ms"),
    (["run", "--port", "/dev/null", "--period-ms", "0.001"], "--period-ms"),
    (["run", "--port", "/dev/null", "--lost-frames", "0"], "--lost-frames"),
    (["run", "--port", "/dev/null", "--reconnect-s", "nan"], "--reconnect-s"),
    (["run", "--port", "/dev/null", "--log", "/proc/x/t.csv"], "--log"),
    (["calibrate", "--camera", "sim", "--grid", "-3"], "--grid"),
    (["board", "info", "--port", "/dev/null", "--baud", "99999999999"], "--baud"),
    (["board", "info", "--port", "/dev/null", "--baud=-1"], "--baud"),
    (["board", "info", "--port", "/dev/null", "--timeout", "nan"], "--timeout"),
])
def test_bad_numbers_are_refused_while_parsing(argv: list[str], option: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert f"argument {option}" in _one_line(capsys.readouterr().err)


@pytest.mark.parametrize("text, match", [
    ("targets_m = [[0.0, -0.075]]\ndwell_s = 1e300\n", "dwell_s"),
    ("targets_m = [[0.0, -0.075]]\ndwell_s = 3600\n" + "", None),
])
def test_targets_file_durations_are_bounded(tmp_path: Path, text: str, match: str | None) -> None:
    from pentabot.host.targets_file import load_path, load_targets

    scn = load_scenario("2d")
    f = tmp_path / "t.toml"
    f.write_text(text)
    if match:
        with pytest.raises(ConfigError, match=match):
            load_targets(f, scn)
    else:
        assert load_targets(f, scn)[1] == 3600
    f.write_text("waypoints_m = [[0.0, -0.075], [0.01, -0.075]]\nlaps = 1e12\n")
    with pytest.raises(ConfigError, match="laps"):
        load_path(f, scn)
    f.write_text("waypoints_m = [[0.0, -0.075], [0.01, -0.075]]\nlaps = 1000\nleg_s = 3600\n")
    with pytest.raises(ConfigError, match="longer than a day"):
        load_path(f, scn)


# -- 4: a policy whose output width differs from its metadata -----------------------------------

def test_policy_with_wrong_output_width_is_refused_on_load(tmp_path: Path) -> None:
    import onnx
    from onnx import TensorProto, helper

    from pentabot.model.controllers.onnx_policy import OnnxPolicy
    from pentabot.model.observation import ObservationBuilder
    from pentabot.policies import find_shipped

    scn = load_scenario("2d")
    shipped = onnx.load(str(find_shipped("pentabot2d_ppo")))
    obs_dim = ObservationBuilder(scn).obs_dim
    w = helper.make_tensor("w", TensorProto.FLOAT, [obs_dim, 3], np.zeros(obs_dim * 3, np.float32).tolist())
    graph = helper.make_graph([helper.make_node("MatMul", ["obs", "w"], ["action"])], "g",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
                              [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", None])], [w])
    model = helper.make_model(graph, opset_imports=shipped.opset_import)
    model.ir_version = shipped.ir_version
    for p in shipped.metadata_props:
        model.metadata_props.add(key=p.key, value=p.value)
    path = tmp_path / "wide.onnx"
    onnx.save(model, str(path))
    with pytest.raises(ConfigError, match="outputs 3 values per step but its metadata"):
        OnnxPolicy(path, scn)


# -- 7: codegen and YAML's `on` -----------------------------------------------------------------

def test_codegen_refuses_a_field_named_on_and_writes_nothing(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    from pentabot.protocol import codegen

    spec = codegen.SPEC_PATH.read_text().replace("name: uptime_ms", "name: on", 1)
    bad = tmp_path / "spec.yaml"
    bad.write_text(spec)
    before = codegen.PY_OUT.read_bytes()
    assert codegen.main(["--spec", str(bad)]) == 2
    assert "quote it" in capsys.readouterr().err
    assert codegen.PY_OUT.read_bytes() == before
    bad.write_text(codegen.SPEC_PATH.read_text().replace("name: uptime_ms", "name: class", 1))
    assert codegen.main(["--spec", str(bad), "--check"]) == 2
    assert "keyword" in capsys.readouterr().err


# -- 8: a board speaking another spec is named as such -------------------------------------------

def _fake_board(reply: bytes) -> tuple[str, threading.Event, int]:
    """A pty whose far end answers every frame with `reply` (until the event is set)."""
    master, slave = os.openpty()
    name = os.ttyname(slave)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            import select

            r, _, _ = select.select([master], [], [], 0.05)
            if r:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    return
                if b"\x00" in data:
                    os.write(master, reply)

    threading.Thread(target=serve, daemon=True).start()
    return name, stop, slave


def _frame(msg_id: int, payload: bytes, crc_init: int | None = None) -> bytes:
    from pentabot.protocol.codec import cobs_encode, crc16

    raw = bytes((msg_id, 0)) + payload
    crc = crc16(raw) if crc_init is None else crc16(raw, crc_init)
    return cobs_encode(raw + struct.pack("<H", crc)) + b"\x00"


@pytest.mark.parametrize("how, match", [("longer", "identify_reply with"), ("crc", "CRC")])
def test_a_board_of_another_spec_is_named_not_a_silent_one(how: str, match: str) -> None:
    from pentabot.host.link import BoardLink
    from pentabot.host.link_errors import ProtocolMismatchError
    from pentabot.protocol.codec import pack_payload

    payload = pack_payload(proto.IdentifyReply(protocol_major=proto.PROTOCOL_VERSION[0],
                                               protocol_minor=proto.PROTOCOL_VERSION[1], spec_hash=proto.SPEC_HASH))
    reply = (_frame(proto.IdentifyReply.MSG_ID, payload + b"\x01\x02\x03\x04") if how == "longer"
             else _frame(proto.IdentifyReply.MSG_ID, payload, crc_init=0x1D0F))
    port, stop, slave = _fake_board(reply)
    try:
        with pytest.raises(ProtocolMismatchError, match=match) as exc:
            BoardLink(port, handshake_timeout_s=0.8, auto_reconnect=False).connect()
        assert "another protocol spec" in str(exc.value) and "baud" not in str(exc.value)
    finally:
        stop.set()
        os.close(slave)


# -- 10: a --port that cannot be a serial port ----------------------------------------------------

@pytest.mark.parametrize("port", ["/dev/null", "/dev/zero", "/dev/urandom", "FILE", "DIR"])
def test_a_port_that_is_no_serial_port_says_so(port: str, tmp_path: Path) -> None:
    from pentabot.host.link import BoardLink
    from pentabot.host.link_errors import NotASerialPortError

    if port == "FILE":
        port = str(tmp_path / "f")
        Path(port).write_text("x")
    elif port == "DIR":
        port = str(tmp_path)
    with pytest.raises(NotASerialPortError) as exc:
        BoardLink(port, handshake_timeout_s=0.5, auto_reconnect=False).connect()
    assert "not a serial port" in str(exc.value) and "dialout" not in str(exc.value)


def test_board_info_on_dev_null_is_exit_4(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["board", "info", "--port", "/dev/null", "--timeout", "0.5"]) == 4
    assert "not a serial port" in _one_line(capsys.readouterr().err)


# -- 11: the host notices duties it did not send ---------------------------------------------------

def test_cross_check_unit() -> None:
    from pentabot.host.duty_check import DutyCrossCheck

    c = DutyCrossCheck(5, 1999)
    c.sent(0)  # identify
    c.arm()
    assert c.report(0, (0,) * 5) is None
    c.sent(1, (100, -100, 0, 0, 0))
    c.sent(2, (200, 0, 0, 0, 0))  # frame 1 lost on the wire: the board applied 2 only
    assert c.report(2, (200, 0, 0, 0, 0)) is None
    assert c.report(2, (200, 0, 0, 0, 0)) is None  # a periodic report: nothing new
    c.sent(3, None, duty_limit=150)  # configure: the board clamps to the new limit
    assert c.report(3, (150, 0, 0, 0, 0)) is None
    c.sent(4, (1999, 0, 0, 0, 0))
    assert c.report(4, (150, 0, 0, 0, 0)) is None
    assert c.report(4, (0,) * 5, faults=1) is None  # a fault switched them off: the fault path's job
    replay = DutyCrossCheck(5, 1999)
    replay.sent(10)
    replay.arm()
    replay.sent(11, (5, 5, 5, 5, 5))
    assert replay.report(11, (5,) * 5) is None
    assert "did not send" in (replay.report(7, (1999,) * 5) or "")  # an old frame (seq 7) replayed
    other = DutyCrossCheck(5, 1999)
    other.sent(20)
    other.arm()
    other.sent(21, (5, 0, 0, 0, 0))
    assert "another program" in (other.report(21, (1999, 1999, 0, 0, 0)) or "")  # same seq, other duties
    reset = DutyCrossCheck(5, 1999)
    reset.sent(30)
    reset.arm()
    assert reset.report(30, (0,) * 5, uptime_ms=5000) is None
    assert "reset" in (reset.report(30, (0,) * 5, uptime_ms=20) or "")


def _foreign_writer(port: str, stop: threading.Event, sent: list[int]) -> None:
    """Another program on the pty: full-drive frames with seq numbers of its own."""
    fd = os.open(port, os.O_WRONLY | os.O_NOCTTY)
    try:
        seq = 200
        while not stop.is_set():
            os.write(fd, proto.encode(proto.SetDuties(duties=(1999, -1999, 1999, 0, 0)), seq))
            sent.append(seq)
            seq = (seq + 1) & 0xFF
            time.sleep(0.02)
    finally:
        os.close(fd)


def test_link_flags_a_second_writer_and_the_port_is_exclusive() -> None:
    from pentabot.firmware.emulator import EmulatorProcess
    from pentabot.host.link import BoardLink
    from pentabot.host.link_errors import DutyMismatchError, PortBusyError

    with EmulatorProcess() as emu, BoardLink(emu.port) as link:
        with pytest.raises(PortBusyError):
            BoardLink(emu.port, auto_reconnect=False).connect()
        for _ in range(20):
            link.set_duties_and_wait([0.1, -0.1, 0, 0, 0])
        assert link.duty_mismatch is None, "no false alarm on a link this host alone drives"
        stop, sent = threading.Event(), []
        t = threading.Thread(target=_foreign_writer, args=(emu.port, stop, sent), daemon=True)
        t.start()
        try:
            deadline = time.monotonic() + 3
            while link.duty_mismatch is None and time.monotonic() < deadline:
                link.set_duties([0.1, -0.1, 0, 0, 0])
                link.request_telemetry()
                time.sleep(0.01)
        finally:
            stop.set()
            t.join()
        assert sent and link.duty_mismatch is not None
        with pytest.raises(DutyMismatchError):
            link.check_applied()


def test_run_stops_safely_when_another_program_drives_the_coils(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    from pentabot.firmware.emulator import EmulatorProcess
    from pentabot.host.telemetry_log import read_log

    log = tmp_path / "run.csv"
    with EmulatorProcess() as emu:
        stop, sent = threading.Event(), []

        def start_later() -> None:
            while not (log.exists() and log.read_text().count("\n") > 20):
                if stop.wait(0.05):
                    return
            _foreign_writer(emu.port, stop, sent)

        t = threading.Thread(target=start_later, daemon=True)
        t.start()
        try:
            rc = main(["run", "--port", emu.port, "--camera", "sim", "--controller", "model", "--duration-s", "20",
                       "--log", str(log)])
        finally:
            stop.set()
            t.join()
        out = capsys.readouterr().out
        assert rc == 3, out  # a safe stop
        assert "duty_mismatch" in out and "coils off" in out
        time.sleep(0.1)
        _, applied = emu.applied_duties()
        assert not np.any(applied)
    _, rows = read_log(log)
    assert rows[-1]["event"] == "stop" and rows[-1]["detail"].startswith("duty_mismatch")


# -- 12 (host side): demo --inject unplug says what the coils are ---------------------------------

def test_demo_unplug_prints_the_coils_after_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["demo", "--controller", "model", "--inject", "unplug", "--inject-at-s", "0.3", "--switches", "1",
               "--dwell-s", "0.6", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 3 and "serial_error" in out
    assert "coils after the run: off (the emulator process exited" in out


# -- 13: a NaN policy's stop is logged; signals exit 130 / 143 ------------------------------------

class _RaisingPolicy:
    """A controller that refuses its own output, as OnnxPolicy does on NaN."""

    def __init__(self, inner, at_s: float) -> None:
        self.inner, self.at_s, self.name = inner, at_s, "raising"

    def reset(self) -> None:
        self.inner.reset()

    def act(self, inp):
        if inp.t_s >= self.at_s:
            raise PentabotError("policy returned a non-finite action [nan, nan]: coils off")
        return self.inner.act(inp)


def test_a_policy_that_raises_on_nan_stops_with_a_logged_stop_event(tmp_path: Path) -> None:
    from pentabot.host.safety import StopReason
    from pentabot.host.telemetry_log import read_log
    from pentabot.model.controllers.factory import make_controller
    from pentabot.sil.demo import run_demo

    scn = load_scenario("2d")
    res = run_demo(scn, _RaisingPolicy(make_controller("model", scn), 0.3), switches=1, dwell_s=1.0,
                   log_path=tmp_path / "log.csv")
    assert res.loop.reason is StopReason.POLICY_NAN and "non-finite" in res.loop.message
    assert res.final_applied is not None and not np.any(res.final_applied)
    _, rows = read_log(tmp_path / "log.csv")
    assert rows[-1]["event"] == "stop" and rows[-1]["detail"].startswith("policy_nan")


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_run_stopped_by_a_signal_exits_128_plus_n(tmp_path: Path, sig: int, code: int) -> None:
    from pentabot.firmware.emulator import EmulatorProcess
    from pentabot.host.telemetry_log import read_log

    log = tmp_path / "run.csv"
    with EmulatorProcess() as emu:
        proc = subprocess.Popen([sys.executable, "-m", "pentabot.cli", "run", "--port", emu.port, "--camera", "sim",
                                 "--controller", "model", "--duration-s", "60", "--log", str(log)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while not (log.exists() and log.read_text().count("\n") > 20) and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == code, err
        assert f"stopped by {signal.Signals(sig).name}" in out
        _, applied = emu.applied_duties()
        assert not np.any(applied)
    _, rows = read_log(log)
    assert rows[-1]["event"] == "stop" and rows[-1]["detail"].startswith("signal")


def test_exit_code_table_is_in_help_and_readme(capsys: pytest.CaptureFixture[str]) -> None:
    from pentabot.source_tree import checkout_root

    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    root = checkout_root()
    assert root is not None, "run from a checkout"
    readme = (root / "README.md").read_text()
    for code in EXIT_CODES:
        assert f"  {code:<4} " in out
        assert f"| {code} |" in readme


# -- 15: run --camera sim in lock step gets the demo's watchdog ------------------------------------

def test_run_with_the_sim_camera_uses_the_lockstep_watchdog(tmp_path: Path) -> None:
    from pentabot.firmware.emulator import EmulatorProcess
    from pentabot.host.control_loop import LOCKSTEP_WATCHDOG_MS
    from pentabot.host.link import BoardLink

    with EmulatorProcess() as emu:
        assert main(["run", "--port", emu.port, "--camera", "sim", "--controller", "model", "--duration-s", "0.2",
                     "--log", str(tmp_path / "l.csv")]) == 0
        with BoardLink(emu.port) as link:
            assert link.identity is not None
            assert link.identity.watchdog_timeout_ms == LOCKSTEP_WATCHDOG_MS == 500


# -- the demo's emulator folder after kill -9 ------------------------------------------------------

def test_emulator_folder_of_a_killed_owner_is_swept(tmp_path: Path) -> None:
    from pentabot.firmware.emulator import TMP_PREFIX, sweep_stale_folders

    script = ("import sys, time\nfrom pentabot.firmware.emulator import EmulatorProcess\n"
              "e = EmulatorProcess().start()\nprint(e._tmp.name, e._proc.pid, flush=True)\ntime.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    folder, emu_pid = proc.stdout.readline().split()
    assert Path(folder).name.startswith(f"{TMP_PREFIX}{proc.pid}-")
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 5
    while Path(f"/proc/{emu_pid}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not Path(f"/proc/{emu_pid}").exists() or "Z" in Path(f"/proc/{emu_pid}/stat").read_text().split()[2], \
        "the emulator died with its owner (coils off)"
    assert Path(folder).is_dir()  # kill -9 left it behind ...
    live = Path(folder).parent / f"{TMP_PREFIX}{os.getpid()}-live"
    live.mkdir(exist_ok=True)
    try:
        removed = sweep_stale_folders(Path(folder).parent)  # ... the next emulator start removes it
        assert Path(folder) in removed and not Path(folder).exists()
        assert live.is_dir(), "a folder whose owner is alive is kept"
    finally:
        live.rmdir()
