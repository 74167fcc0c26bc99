"""The benches' shared reporting: median timing, the aligned table and the --json output."""

from __future__ import annotations

import argparse
import json

import pytest

from pentabot.bench.report import Column, Table, add_json_option, emit, median_per_call_s


def _table() -> Table:
    t = Table("demo figures", [Column("name", "name"), Column("t_us", "time us", ".2f"), Column("n", "n")],
              notes=["a note"])
    t.add(name="short", t_us=1.23456, n=3)
    t.add(name="a longer name", t_us=None, n=12)
    return t


def test_table_aligns_columns_formats_values_and_marks_missing_ones():
    lines = _table().render().splitlines()
    assert lines[0] == "demo figures" and lines[-1] == "a note"
    assert lines[1] == "name           time us   n"
    assert lines[2] == "short             1.23   3"
    assert lines[3] == "a longer name        -  12"


def test_json_to_a_file_and_to_stdout(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    add_json_option(parser)
    emit(parser.parse_args(["--json", str(tmp_path / "f.json")]), _table(), meta={"bench": "demo"})
    assert "demo figures" in capsys.readouterr().out  # the table is still printed
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["bench"] == "demo" and doc["tables"][0]["rows"][0] == {"name": "short", "t_us": 1.23456, "n": 3}
    emit(parser.parse_args(["--json", "-"]), _table())
    assert json.loads(capsys.readouterr().out)["tables"][0]["columns"] == ["name", "t_us", "n"]  # JSON only


def test_median_per_call_counts_every_call():
    calls = []
    t = median_per_call_s(lambda: calls.append(1), calls=10, repeats=3)
    assert len(calls) == 30 and 0 < t < 0.01
    with pytest.raises(ValueError):
        median_per_call_s(lambda: None, calls=0, repeats=1)
