"""Rigs: loading, angle ↔ tick conversion, calibration files, and the broken-rig corpus."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from poda_hw.bridge.rig import RigJoint, load_rig, range_problem, resolve_rig
from poda_hw.drivers.models import MODELS
from poda_hw.errors import ConfigError

BROKEN = sorted(Path(__file__).parent.joinpath("data", "broken_rigs").glob("*.toml"))


def expectation(path: Path) -> tuple[str, str]:
    """(key path, message fragment) from a broken rig's `# expect: KEY :: FRAGMENT` first line."""
    m = re.match(r"# expect: (.*?) :: (.*)", path.read_text().splitlines()[0])
    return m.group(1), m.group(2)


def write_rig(tmp_path: Path, text: str, name: str = "rig.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def shipped_text(name: str) -> str:
    return resolve_rig(name).read_text()


# -- shipped rigs -------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, model, n, protocol", [
    ("dxl_quadruped", "XL430-W250", 12, "2.0"),
    ("sts_quadruped", "STS3215", 12, "sts"),
    ("ax_hexapod", "AX-12A", 18, "1.0"),
])
def test_shipped_rigs_load(name, model, n, protocol):
    rig = load_rig(name)
    (bus,) = rig.buses
    assert bus.protocol == protocol
    assert [s.id for s in bus.servos] == list(range(1, n + 1))
    assert {s.model.name for s in bus.servos} == {model}
    assert rig.driven.all() and rig.n_joints == n
    # ids follow the figure's joint order
    assert [s.joint for s in bus.servos] == rig.joint_names


def test_dxl_quadruped_ticks_follow_the_formula():
    rig = load_rig("dxl_quadruped")
    q = np.linspace(-0.5, 0.5, 12)
    (ticks,) = rig.to_ticks(q)
    # every servo mounted as the mirror image of its left twin: every sign +1 (tests/test_mounting.py)
    expected = np.rint(2048 + q * 4096 / (2 * math.pi)).astype(int)
    np.testing.assert_array_equal(ticks, expected)
    assert ticks.dtype == np.int64


def test_ax_ticks_are_1024_over_300_degrees():
    rig = load_rig("ax_hexapod")
    q = np.zeros(rig.n_joints)
    q[0] = math.radians(75.0)  # a quarter of 300°: 256 ticks from the centre
    q[3] = math.radians(-30.0)  # middle_left.coxa, sign +1
    (ticks,) = rig.to_ticks(q)
    assert ticks[0] == 512 + 256
    assert ticks[3] == round(512 - 30 * 1024 / 300)
    assert ticks[1] == 512


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.7, 0.7), min_size=12, max_size=12))
def test_to_radians_inverts_to_ticks_within_half_a_tick(qs):
    rig = load_rig("dxl_quadruped")
    q = np.array(qs)
    back = rig.to_radians(rig.to_ticks(q))
    assert np.all(np.abs(back - q) <= 0.5 * 2 * math.pi / 4096 + 1e-12)


def test_position_limits_written_to_servos_are_the_joint_limits_in_ticks():
    rig = load_rig("dxl_quadruped")
    s = rig.buses[0].servos[2]  # front_left.knee, limits [0, 150] deg from the figure, rounded inwards
    assert (s.min_ticks, s.max_ticks) == (2048, math.floor(2048 + 150 / 360 * 4096))
    s = rig.buses[0].servos[5]  # front_right.knee mirrored: [-150, 0] deg, sign +1
    assert (s.min_ticks, s.max_ticks) == (math.ceil(2048 - 150 / 360 * 4096), 2048)


def test_virtual_joints_read_nan_and_take_no_servo(tmp_path):
    text = shipped_text("dxl_quadruped").replace('knee   = { id = 12, shaft = "-y" }', "knee   = { virtual = true }")
    rig = load_rig(write_rig(tmp_path, text))
    assert rig.driven.sum() == 11 and not rig.driven[11]
    assert len(rig.buses[0].servos) == 11
    q = rig.to_radians(rig.to_ticks(np.zeros(12)))
    assert np.isnan(q[11]) and np.allclose(q[:11], 0)


def test_zero_offset_in_degrees_and_ticks(tmp_path):
    text = shipped_text("dxl_quadruped")
    text = text.replace('abduct = { id =  1, shaft = "+x" }',
                        'abduct = { id =  1, shaft = "+x", zero_offset_deg = 9.0 }')
    text = text.replace('hip    = { id =  2, shaft = "+y" }',
                        'hip    = { id =  2, shaft = "+y", zero_offset_ticks = -17 }')
    rig = load_rig(write_rig(tmp_path, text))
    (ticks,) = rig.to_ticks(np.zeros(12))
    assert ticks[0] == 2048 + round(9.0 / 360 * 4096) and ticks[1] == 2048 - 17


def test_calibration_beside_the_rig_is_loaded(tmp_path):
    rig_path = write_rig(tmp_path, shipped_text("dxl_quadruped"), "dxl.toml")
    cal = tmp_path / "dxl.calibration.json"
    cal.write_text(json.dumps({"zero_offset_ticks": {"front_left.hip": 40, "rear_right.knee": -25}}))
    rig = load_rig(rig_path)
    assert rig.calibration == cal
    (ticks,) = rig.to_ticks(np.zeros(12))
    assert ticks[1] == 2048 + 40 and ticks[11] == 2048 - 25 and ticks[0] == 2048
    assert load_rig(rig_path, calibration=False).to_ticks(np.zeros(12))[0][1] == 2048


def test_calibration_that_makes_a_range_straddle_the_wrap_is_refused(tmp_path):
    rig_path = write_rig(tmp_path, shipped_text("dxl_quadruped"), "dxl.toml")
    (tmp_path / "dxl.calibration.json").write_text(json.dumps({"zero_offset_ticks": {"front_left.knee": 1600}}))
    with pytest.raises(ConfigError) as e:
        load_rig(rig_path)
    (p,) = e.value.problems
    assert p.key == "joints.front_left.knee" and "dxl.calibration.json" in p.message and "wrap" in p.message


def test_several_buses(tmp_path):
    text = (Path(__file__).parent / "data" / "broken_rigs" / "feetech_byte_order_mix.toml").read_text()
    text = text.replace('protocol = "scs"\nmodel = "SCS0009"', 'protocol = "sts"\nmodel = "STS3215"')
    text = text.split("[joints.rear_left]")[0] + """
[joints.rear_left]
abduct = { bus = "rear", id = 1, shaft = "+x" }
hip    = { bus = "rear", id = 2, shaft = "+y" }
knee   = { bus = "rear", id = 3, shaft = "+y" }

[joints.rear_right]
abduct = { bus = "rear", id = 1, shaft = "+x" }
hip    = { bus = "rear", id = 5, shaft = "-y" }
knee   = { bus = "rear", id = 6, shaft = "-y" }
"""
    with pytest.raises(ConfigError) as e:  # same id twice on one bus
        load_rig(write_rig(tmp_path, text))
    assert [p.key for p in e.value.problems] == ["joints.rear_right.abduct.id"]
    clash = 'abduct = { bus = "rear", id = 1, shaft = "+x" }\nhip    = { bus = "rear", id = 5, shaft = "-y" }'
    rig = load_rig(write_rig(tmp_path, text.replace(clash, clash.replace("id = 1", "id = 4"))))
    assert [b.name for b in rig.buses] == ["front", "rear"]
    front, rear = rig.to_ticks(np.zeros(12))
    assert len(front) == len(rear) == 6
    np.testing.assert_array_equal(rig.bus_joint_index(1), np.arange(6, 12))


# -- tick ranges ---------------------------------------------------------------------------------------

def test_tick_range_and_its_problems():
    x, ax = MODELS["XL430-W250"], MODELS["AX-12A"]
    up, down = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
    assert RigJoint("j", 0, 0, 1, x, 1, 0, -math.pi / 2, math.pi / 2, 1.0, up).tick_range() == (1024, 3072)
    assert RigJoint("j", 0, 0, 1, x, -1, 100, 0.0, math.pi / 2, 1.0, down).tick_range() == (2148 - 1024, 2148)
    assert range_problem(x, 0, 4095) is None
    assert "straddles the encoder wrap" in range_problem(x, -10, 2000)
    assert "straddles the encoder wrap" in range_problem(x, 3000, 4100)
    assert "exceeds" in range_problem(x, 0, 4096)
    assert range_problem(ax, 0, 1023) is None
    assert "beyond the AX-12A's range 0..1023" in range_problem(ax, 100, 1100)


# -- the broken-rig corpus -----------------------------------------------------------------------------

def test_the_corpus_is_large_enough():
    assert len(BROKEN) >= 15


@pytest.mark.parametrize("path", BROKEN, ids=lambda p: p.stem)
def test_broken_rig_is_refused_with_one_clear_line(path, tmp_path):
    key, fragment = expectation(path)
    with pytest.raises(ConfigError) as e:
        load_rig(path)
    problems = e.value.problems
    assert len(problems) == 1, str(e.value)
    (p,) = problems
    assert p.key == key and fragment in p.message, str(p)
    assert p.line is not None
    assert Path(p.file).name.startswith(path.stem)
    assert "\n" not in str(p)


def test_the_default_rate_is_100_hz_or_what_the_rigs_wire_keeps_with_a_margin():
    assert load_rig("dxl_quadruped").default_rate_hz() == 100.0
    lx = load_rig("lx16a_hexapod")        # 15.6 ms of goals + 21.9 ms of reads: 26.6 Hz; goals alone 64 Hz
    assert lx.default_rate_hz() == 20.0 and lx.default_rate_hz(feedback_every=4) == 35.0
    lx.check_rate(lx.default_rate_hz())
    lx.check_rate(lx.default_rate_hz(4), 4)


#: (shipped rig, its first joint's id text, the highest id its protocol or board takes, what a higher one says)
ID_RANGES = [
    ("dxl_quadruped", "abduct = { id =  1,", 252, "protocol 2.0 ids run 0..252"),
    ("ax_hexapod", "coxa   = { id =  1,", 253, "protocol 1.0 ids run 0..253"),
    ("sts_quadruped", "abduct = { id =  1,", 253, "protocol sts ids run 0..253"),
    ("lx16a_hexapod", "coxa   = { id =  1,", 253, "protocol lx16a ids run 0..253"),
    ("pwm_quadruped", "abduct = { id =  0,", 15, "driver pca9685 has channels 0..15"),
    ("maestro_quadruped", "knee   = { id = 11,", 11, "the Mini Maestro 12 has channels 0..11"),
]


@pytest.mark.parametrize("name, first, top, says", ID_RANGES, ids=[r[0] for r in ID_RANGES])
def test_each_protocol_and_board_takes_its_own_id_range(tmp_path, name, first, top, says):
    """The highest id of the protocol (or channel of the board) loads; one more is one line naming the
    file, the line and the key."""
    text = shipped_text(name)
    assert first in text
    line = next(k + 1 for k, t in enumerate(text.splitlines()) if first in t)
    ok = write_rig(tmp_path, text.replace(first, first.rsplit("=", 1)[0] + f"= {top},", 1), f"{name}.toml")
    assert any(j.id == top for j in load_rig(ok).joints)
    bad = write_rig(tmp_path, text.replace(first, first.rsplit("=", 1)[0] + f"= {top + 1},", 1), f"{name}_bad.toml")
    with pytest.raises(ConfigError) as e:
        load_rig(bad)
    (p,) = e.value.problems
    assert str(p).startswith(f"{bad}:{line}: ") and p.key.endswith(".id") and says in p.message, str(p)
    assert f"id {top + 1}" in p.message or f"channel {top + 1}" in p.message
