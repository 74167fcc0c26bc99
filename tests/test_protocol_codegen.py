"""The generated C++ header and Python module are current, and carry the spec's version and hash."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest

from pentabot.protocol import codegen, generated


def test_generated_files_match_the_spec_byte_for_byte():
    proc = subprocess.run(
        [sys.executable, "-m", "pentabot.protocol.codegen", "--check"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    for path, text in codegen.outputs().items():
        assert path.read_text(encoding="utf-8") == text


def test_check_fails_when_a_generated_file_is_stale(tmp_path, monkeypatch):
    stale = tmp_path / "generated.py"
    stale.write_text(codegen.PY_OUT.read_text() + "# edited by hand\n")
    monkeypatch.setattr(codegen, "PY_OUT", stale)
    monkeypatch.setattr(codegen, "CPP_OUT", tmp_path / "protocol_gen.h")
    assert codegen.main(["--check"]) == 1
    assert stale.read_text().endswith("# edited by hand\n")  # --check writes nothing


def test_both_outputs_carry_the_same_version_and_hash():
    spec = codegen.load_spec()
    h = codegen.spec_hash(spec)
    assert h == generated.SPEC_HASH
    assert (spec["version"]["major"], spec["version"]["minor"]) == generated.PROTOCOL_VERSION
    header = codegen.CPP_OUT.read_text()
    assert f"kSpecHash = 0x{h:08X}UL" in header
    assert f"kVersionMajor = {spec['version']['major']};" in header


def test_spec_hash_changes_with_any_field_but_not_with_key_order():
    spec = codegen.load_spec()
    changed = copy.deepcopy(spec)
    changed["messages"][1]["fields"][0]["type"] = "i32"
    assert codegen.spec_hash(changed) != codegen.spec_hash(spec)
    reordered = dict(reversed(list(spec.items())))
    assert codegen.spec_hash(reordered) == codegen.spec_hash(spec)


def test_generator_rejects_inconsistent_specs():
    spec = codegen.load_spec()
    dup = copy.deepcopy(spec)
    dup["messages"][1]["id"] = dup["messages"][0]["id"]
    with pytest.raises(codegen.SpecError, match="used by"):
        codegen.parse_messages(dup)
    big = copy.deepcopy(spec)
    big["messages"][1]["fields"][0]["count"] = 40
    with pytest.raises(codegen.SpecError, match="do not fit"):
        codegen.parse_messages(big)
    wrong_dir = copy.deepcopy(spec)
    wrong_dir["messages"][0]["id"] = 0x90
    with pytest.raises(codegen.SpecError, match="direction"):
        codegen.parse_messages(wrong_dir)


def test_every_message_fits_a_frame_and_has_units_and_docs():
    spec = codegen.load_spec()
    for msg in codegen.parse_messages(spec):
        assert msg.doc, msg.name
        assert msg.payload_size + 4 <= spec["framing"]["max_raw_bytes"]
        for f in msg.fields:
            assert f.doc, f"{msg.name}.{f.name}"
    assert generated.SetDuties.FIELDS[0].range == (-generated.PWM_TOP, generated.PWM_TOP)
    assert generated.SetDuties.FIELDS[0].unit == "counts"
