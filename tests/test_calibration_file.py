"""A rig's calibration file (`<rig stem>.calibration.json`) as hostile input: whatever it holds, loading
the rig either succeeds or raises one ConfigError whose every line names the calibration file — and
`poda check` says so in one line and exits 1. Never a traceback, never a read that blocks."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.cli import main
from poda_hw.errors import ConfigError
from tests.depth import depth

CAL = "dxl.calibration.json"


@pytest.fixture
def rig_path(tmp_path) -> Path:
    """A copy of the shipped dxl_quadruped rig in tmp_path (its calibration file: tmp_path / CAL)."""
    path = tmp_path / "dxl.toml"
    path.write_text(resolve_rig("dxl_quadruped").read_text())
    return path


def json_text(offsets) -> str:
    return json.dumps({"zero_offset_ticks": offsets}, indent=1)


# name -> (writes the calibration file at the path, fragment of the one line)
CASES = {
    "binary": (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x00"), "not UTF-8 text"),
    "directory": (lambda p: p.mkdir(), "not a regular file (a directory)"),
    "fifo": (lambda p: os.mkfifo(p), "not a regular file (a FIFO)"),
    "huge": (lambda p: p.write_text(json_text({}) + " " * (2 << 20)), "bytes such a file may have"),
    "deeply_nested": (lambda p: p.write_text('{"zero_offset_ticks": ' + "[" * 100_000), "not valid JSON"),
    "digits": (lambda p: p.write_text('{"zero_offset_ticks": {"front_left.hip": ' + "7" * 5000 + "}}"),
               "not valid JSON"),
    "not_an_object": (lambda p: p.write_text("[1, 2]"), "zero_offset_ticks: missing, or not an object"),
    "a_string": (lambda p: p.write_text(json_text({"front_left.hip": "40"})), "must be an integer, got '40'"),
    "nan": (lambda p: p.write_text(json_text({"front_left.hip": float("nan")})), "must be an integer, got nan"),
    "inf": (lambda p: p.write_text(json_text({"front_left.hip": float("inf")})), "must be an integer, got inf"),
    "1e308": (lambda p: p.write_text(json_text({"front_left.hip": 1e308})), "must be an integer, got 1e+308"),
    "10**400": (lambda p: p.write_text(json_text({"front_left.hip": 10**400})), "ticks is beyond the XL430-W250"),
    "a_turn": (lambda p: p.write_text(json_text({"front_left.hip": -4096})), "-4096 ticks is beyond the XL430"),
    "unknown_joint": (lambda p: p.write_text(json_text({"front_left.toe": 3})), "unknown joint"),
}


@pytest.mark.parametrize("case", CASES)
def test_a_bad_calibration_file_is_one_line_naming_it(case, rig_path, capsys):
    write, fragment = CASES[case]
    write(rig_path.parent / CAL)
    assert main(["check", str(rig_path)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(str(rig_path.parent / CAL)) and fragment in err[0], err


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.integers(-10**400, 10**400) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)
joints = st.sampled_from(["front_left.hip", "rear_right.knee", "front_left.toe", ""]) | st.text(max_size=12)
documents = st.one_of(
    json_values.map(json.dumps),
    st.dictionaries(joints, json_values | st.integers(-5000, 5000), max_size=4).map(json_text),
    st.integers(1, 50_000).map(lambda n: '{"zero_offset_ticks": ' + "[" * n + "]" * n + "}"),
).map(str.encode) | st.binary(max_size=64)


@pytest.mark.slow
@settings(**depth(60, 20), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=documents)
def test_any_calibration_bytes_load_or_are_refused_naming_the_file(doc, rig_path):
    cal = rig_path.parent / CAL
    cal.write_bytes(doc)
    try:
        rig = load_rig(rig_path)
    except ConfigError as e:
        assert e.problems and all(CAL in str(p) for p in e.problems), str(e)
    else:
        assert rig.calibration == cal
