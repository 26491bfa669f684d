"""`poda walk FIG --rig RIG` streams online (the live frame source) the walk `poda walk FIG` computes:
every walk flag reaches the engine (the dynamics flags were ignored), the named figure file is the one
walked (it was silently replaced by the rig's), a figure with other joints is refused in one line, and
the pre-flight still refuses a gait the servos cannot follow before torque on."""

from __future__ import annotations

import numpy as np
import pytest

from poda_hw.bridge.recording import load
from poda_hw.figure.loader import resolve_figure
from poda_hw.locomotion.engine import Engine
from tests.conftest import cli_with_emulated_buses, record, shipped_figure
from tests.test_performer import slow_rig

RATE = "50"
WALK = ["--seconds", "0.8", "--period", "2.5", "--rate", RATE]


def streamed(tmp_path, mp, figure: str, *flags: str) -> tuple:
    """(recording streamed to the in-process emulated bus, recording of the same walk without a rig)."""
    out, plain = tmp_path / "rig.npz", tmp_path / "plain.npz"
    code, err, _ = cli_with_emulated_buses(["walk", figure, "--rig", "dxl_quadruped", "--port", "emulated",
                                            "--soft-start", "0.1", "--record", str(out), *WALK, *flags], mp)
    assert code == 0, err
    code, err, _ = cli_with_emulated_buses(["walk", figure, "--record", str(plain), *WALK, *flags], mp)
    assert code == 0, err
    return load(out), load(plain)


@pytest.mark.dynamixel
@pytest.mark.parametrize("flags", [["--kinematic"], ["--mass", "3", "--max-force", "4"],
                                   ["--gravity", "9.5", "--vertical-force", "2.5"]])
@pytest.mark.realtime
def test_the_rig_gets_the_walk_every_flag_asks_for(tmp_path, monkeypatch, stream_clock, flags):
    rig, plain = streamed(tmp_path, monkeypatch, "servo_quadruped", *flags)
    assert rig.settings["stream"]["skipped"] == 0 and len(rig) == len(plain) == 40
    assert np.abs(rig.q - plain.q).max() <= 1e-12
    assert rig.settings["kinematic"] == ("--kinematic" in flags)
    default = record(Engine(shipped_figure("servo_quadruped"), period=2.5, rate_hz=float(RATE)), 0.8)
    assert np.abs(default["q"] - plain.q).max() > 1e-6  # the flags change the walk


@pytest.mark.dynamixel
@pytest.mark.realtime
def test_the_named_figure_file_is_the_one_walked(tmp_path, monkeypatch, stream_clock):
    text = resolve_figure("servo_quadruped").read_text()
    assert "period_s = 2.5" in text
    edited = tmp_path / "servo_quadruped.toml"
    edited.write_text(text.replace("period_s = 2.5", "period_s = 3.0"))
    out = tmp_path / "rig.npz"
    code, err, _ = cli_with_emulated_buses(["walk", str(edited), "--rig", "dxl_quadruped", "--port", "emulated",
                                            "--soft-start", "0.1", "--record", str(out), "--seconds", "0.6",
                                            "--rate", RATE], monkeypatch)
    assert code == 0, err
    rec = load(out)
    assert rec.settings["period_s"] == 3.0 and rec.settings["figure"] == str(edited)
    assert str(rec.config) == edited.read_text()


def test_a_figure_with_other_joints_is_refused_in_one_line(monkeypatch):
    code, err, buses = cli_with_emulated_buses(["walk", "hexapod", "--rig", "dxl_quadruped", "--port", "emulated",
                                                "--seconds", "1"], monkeypatch)
    assert code == 1 and len(err) == 1 and not buses
    assert err[0].startswith("poda walk: hexapod: its joints are not those of the rig ")
    assert "'servo_quadruped'" in err[0]


def test_the_start_preflight_looks_past_the_first_block(tmp_path, monkeypatch):
    """Servos slowed to 3.5 rad/s cannot follow a 2.9 s walk at 200 Hz: its first violation lies past
    the first block (64 frames); it is refused before torque on, in one line."""
    rig = slow_rig(tmp_path, 3.5)
    code, err, buses = cli_with_emulated_buses(["walk", "servo_quadruped", "--rig", str(rig.path), "--port",
                                                "emulated", "--seconds", "0", "--preflight", "2", "--period",
                                                "2.9", "--rate", "200"], monkeypatch)
    assert code == 1 and len(err) == 1 and "pre-flight: joint " in err[0] and "--force" in err[0], err
    assert all(not s.torque_enabled for b in buses for s in b.servos)
    assert int(err[0].split("(frame ")[1].split(")")[0]) >= 64
