"""`poda replay`: a recording played to the emulated bus reproduces its commanded ticks exactly, as the
bus receives them (decoded from the sync-write packets), through Dynamixel and through Feetech."""

from __future__ import annotations

import numpy as np
import pytest

from poda_hw.bridge.recording import load
from poda_hw.bridge.rig import load_rig
from poda_hw.bridge.stream import Stream, StreamOptions
from poda_hw.cli import main
from poda_hw.cli.replay import frames_of
from poda_hw.sim.bus import EmulatedBus
from tests.conftest import driver_on, emulated_bus

RATE = 50.0


def sync_writes(bus: EmulatedBus, protocol: str, ids: list[int]) -> np.ndarray:
    """(k, n) goal ticks of every sync write the bus received, in `ids` order."""
    rows = []
    for pkt in bus.requests():
        if protocol == "2.0" and pkt[7] == 0x83:
            size, body = pkt[10] | pkt[11] << 8, pkt[12:-2]
        elif protocol == "sts" and pkt[4] == 0x83:
            size, body = pkt[6], pkt[7:-1]
        else:
            continue
        got = {body[i]: int.from_bytes(body[i + 1:i + 1 + size], "little") for i in range(0, len(body), size + 1)}
        rows.append([got[i] for i in ids])
    return np.array(rows, dtype=np.int64)


@pytest.mark.parametrize("rig_name, protocol", [pytest.param("dxl_quadruped", "2.0", marks=pytest.mark.dynamixel),
                                                 pytest.param("sts_quadruped", "sts", marks=pytest.mark.feetech)])
@pytest.mark.slow
def test_replay_reproduces_the_recorded_commanded_ticks_exactly(tmp_path, capsys, rig_name, protocol, stream_clock):
    first = tmp_path / "walk.npz"
    assert main(["walk", "servo_quadruped", "--rig", rig_name, "--port", "emulated", "--seconds", "0.8",
                 "--period", "3", "--rate", str(RATE), "--soft-start", "0.2", "--record", str(first)]) == 0
    capsys.readouterr()
    rec = load(first)
    assert len(rec) > 10 and rec.cmd_ticks.shape == (len(rec), 12)
    rig = load_rig(rig_name)
    ids = [s.id for s in rig.buses[0].servos]
    bus = emulated_bus(rig.buses[0], capture=100_000)
    drv = driver_on(rig.buses[0], bus)
    with Stream(rig, [drv], StreamOptions(rate_hz=float(rec.rate_hz), soft_start_s=0.2)) as s:
        s.open()
        result = s.run(frames_of(rec))
    assert result.reason == "end" and result.skipped == 0
    got = sync_writes(bus, protocol, ids)
    # the last len(rec) sync writes are the recording's frames (before them: the start goal, soft start)
    assert np.array_equal(got[-len(rec):], rec.cmd_ticks)
    assert np.array_equal(s.arrays()["cmd_ticks"], rec.cmd_ticks)


@pytest.mark.dynamixel
def test_cli_replay_of_a_rigless_recording(tmp_path, capsys, stream_clock):
    plain = tmp_path / "plain.npz"
    assert main(["walk", "servo_quadruped", "--seconds", "0.3", "--period", "3", "--rate", str(RATE),
                 "--record", str(plain)]) == 0
    again = tmp_path / "again.npz"
    code = main(["replay", str(plain), "--rig", "dxl_quadruped", "--port", "emulated", "--soft-start", "0.1",
                 "--record", str(again)])
    out = capsys.readouterr()
    assert code == 0, out.err
    rec, rep = load(plain), load(again)
    assert len(rep) == len(rec) and rep.settings["stream"]["skipped"] == 0  # on the exact stream clock
    assert rep.settings["replay_of"] == str(plain)
    assert np.allclose(rep.q_cmd, rep.q[:, :], atol=2 * np.pi / 4096)


def test_cli_replay_refuses_a_recording_of_another_figure(tmp_path, capsys):
    other = tmp_path / "hex.npz"
    assert main(["walk", "hexapod", "--seconds", "0.1", "--record", str(other)]) == 0
    capsys.readouterr()
    assert main(["replay", str(other), "--rig", "dxl_quadruped", "--port", "emulated"]) == 1
    assert "not those of the rig's figure 'servo_quadruped'" in capsys.readouterr().err
