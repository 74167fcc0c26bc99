"""Run logs for robotics tools: the MCAP twin of every run (typed JSON channels, read back by
the mcap package's own reader), CSV <-> MCAP without loss, a time on every CSV row and one
value per cell, and both files usable after the writer is killed with SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pentabot.host.mcap_log import McapLog, read_mcap
from pentabot.host.telemetry_log import TelemetryLog, read_log, telemetry_fields

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo_log(tmp_path_factory):
    from pentabot.model.scenario import load_scenario
    from pentabot.sil.demo import run_demo

    out = tmp_path_factory.mktemp("demo")
    res = run_demo(load_scenario("2d"), "model", switches=2, dwell_s=1.0, seed=1, log_path=out / "telemetry.csv")
    assert res.loop.ok, res.loop.message
    return res, out / "telemetry.csv", out / "telemetry.mcap"


def test_demo_mcap_opens_in_the_mcap_reader_with_typed_channels(demo_log):
    from mcap.reader import make_reader

    res, _, mcap_path = demo_log
    with mcap_path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None  # finished: summary + index
        channels = {c.topic: c for c in summary.channels.values()}
        for topic in ("/pentabot/state", "/pentabot/target", "/pentabot/action", "/pentabot/duties",
                      "/pentabot/firmware", "/pentabot/timing", "/pentabot/events", "/camera/image"):
            assert topic in channels, topic
            schema = summary.schemas[channels[topic].schema_id]
            assert schema.encoding == "jsonschema" and channels[topic].message_encoding == "json"
            json.loads(schema.data)  # a valid JSON schema document
        assert summary.schemas[channels["/camera/image"].schema_id].name == "foxglove.CompressedImage"
        counts = summary.statistics.channel_message_counts
        by_topic = {channels_id.topic: counts.get(cid, 0) for cid, channels_id in summary.channels.items()}
        assert by_topic["/pentabot/state"] == res.loop.cycles
        assert by_topic["/pentabot/duties"] == res.loop.cycles
        assert by_topic["/pentabot/events"] == 4  # start, handover (bumpless take-over), link_stats, stop
        state = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/pentabot/state"])]
        times = [m.log_time for _, _, m in reader.iter_messages(topics=["/pentabot/state"])]
    assert np.all(np.diff(times) > 0), "log time increases with the loop time"
    assert (times[-1] - times[0]) * 1e-9 == pytest.approx(res.loop.t_s[-1] - res.loop.t_s[0], abs=1e-6)
    pos = np.array([[m["pos_x_m"], m["pos_y_m"]] for m in state])
    np.testing.assert_allclose(pos, res.loop.pos_m)
    assert isinstance(state[0]["cycle"], int) and isinstance(state[0]["valid"], int)


def test_csv_and_mcap_hold_the_same_rows_and_convert_both_ways(demo_log, tmp_path):
    from pentabot.commands.log import convert

    _, csv_path, mcap_path = demo_log
    meta_c, rows_c = read_log(csv_path)
    meta_m, rows_m = read_log(mcap_path)
    assert rows_c == rows_m and meta_c["columns"] == meta_m["columns"]
    n, back = convert(str(mcap_path), str(tmp_path / "back.csv"))
    assert n == len(rows_c)
    assert read_log(back)[1] == rows_c
    n, again = convert(str(csv_path), str(tmp_path / "again.mcap"))
    assert read_log(again)[1] == rows_c


def test_csv_has_a_time_on_every_row_and_one_value_per_cell(demo_log):
    _, csv_path, _ = demo_log
    meta, rows = read_log(csv_path)
    assert all(r["t_s"] != "" for r in rows)
    assert [r["event"] for r in rows if r["event"]] == ["start", "handover", "link_stats", "stop"]
    assert rows[-1]["t_s"] == [r for r in rows if not r["event"]][-1]["t_s"], "an event carries the last cycle's time"
    assert {f"fw_{f}" for f in telemetry_fields()} <= set(meta["columns"])
    assert "fw_applied_4" in meta["columns"] and "fw_applied" not in meta["columns"]
    for r in rows:
        assert all(" " not in v for k, v in r.items() if k != "detail"), "one value per cell"
    cycle = next(r for r in rows if not r["event"])
    int(cycle["fw_applied_0"])  # the duties the board applied (its duties_ack), a number per cell


def test_older_csv_with_a_space_separated_cell_is_read_as_columns(tmp_path):
    with TelemetryLog(tmp_path / "old.csv", ["cycle", "t_s", "fw_applied"]) as log:
        log.row({"cycle": 0, "t_s": 0.0, "fw_applied": "71 -726 0 0 0"})
        log.event("stop")
    meta, rows = read_log(tmp_path / "old.csv")
    assert meta["columns"] == ["event", "cycle", "t_s"] + [f"fw_applied_{i}" for i in range(5)]
    assert rows[0]["fw_applied_1"] == "-726" and rows[1]["fw_applied_0"] == "" and rows[1]["t_s"] == "0.0"


def test_camera_frames_are_compressed_images(tmp_path):
    import cv2

    img = np.zeros((48, 64, 3), np.uint8)
    img[10:20, 10:30] = 255
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    with McapLog(tmp_path / "f.mcap", ["event", "cycle", "t_s", "pos_x_m"], {"started_unix_s": 100.0}) as log:
        log.row({"cycle": 0, "t_s": 5.0, "pos_x_m": float("nan")})
        log.frame(jpeg, 5.0)
    meta, rows = read_mcap(tmp_path / "f.mcap", with_frames=True)
    assert rows[0]["pos_x_m"] == "nan"   # NaN is null in JSON and nan again in the CSV view
    (t_ns, data), = meta["frames"]
    assert data == jpeg and t_ns == 100 * 10**9


WRITER = """
import sys, time
from pentabot.host.run_log import RunLog
log = RunLog.open(sys.argv[1], ["cycle", "t_s", "pos_x_m", "duty_0"], {"started_unix_s": 0.0})
log.event("start")
k = 0
while True:
    log.row({"cycle": k, "t_s": k * 0.01, "pos_x_m": 0.001 * k, "duty_0": 0.5})
    if k == 3000:
        print("ready", flush=True)
    k += 1
"""


def test_both_logs_are_readable_after_kill_9(tmp_path):
    path = tmp_path / "crash.csv"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, env=env)
    assert proc.stdout is not None
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
        proc.stdout.close()
    _, rows_csv = read_log(path)
    cycles = [r for r in rows_csv if not r["event"]]
    assert len(cycles) > 3000 and [int(r["cycle"]) for r in cycles] == list(range(len(cycles)))
    meta, rows_mcap = read_mcap(path.with_suffix(".mcap"))
    assert "truncated" in meta, "no summary after SIGKILL: read up to the last complete chunk"
    assert len(rows_mcap) > 2000, "at most one small chunk is lost"
    assert rows_mcap == rows_csv[: len(rows_mcap)]
