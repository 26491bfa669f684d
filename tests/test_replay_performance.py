"""`poda replay` of a performance (re-run with its commands, or its recorded frames with --frames) and
of a stream recording that skipped frames (played by frame index, the gap interpolated), on the
emulated Dynamixel bus."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from poda_hw.bridge.recording import load
from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.bridge.safety import Safety, preflight
from poda_hw.cli import main
from poda_hw.cli.replay import frames_of
from poda_hw.figure.loader import load_figure
from poda_hw.live.performance import REPLAY_TOL
from tests.test_performance import CUES, FRAMES, record
from tests.test_replay import edited

pytestmark = pytest.mark.dynamixel


@pytest.fixture(scope="module")
def RIG(tmp_path_factory) -> list[str]:
    """The rig flags: a dxl_quadruped copy with no bus watchdog (a loaded machine's stall while the
    engine computes a block after a command would trip its 100 ms), on the emulated bus."""
    rig = tmp_path_factory.mktemp("rig") / "rig.toml"
    rig.write_text(resolve_rig("dxl_quadruped").read_text().replace("watchdog_ms = 100", "watchdog_ms = 0"))
    return ["--rig", str(rig), "--port", "emulated", "--soft-start", "0"]


@pytest.fixture(scope="module")
def performance(tmp_path_factory) -> Path:
    return record(load_figure("servo_quadruped"), tmp_path_factory.mktemp("perf") / "perf.npz")


@pytest.mark.slow
def test_a_performance_replays_by_rerunning_its_engine_to_the_same_frames(RIG, performance, tmp_path, capsys,
                                                                          stream_clock):
    again = tmp_path / "again.npz"
    code = main(["replay", str(performance), *RIG, "--record", str(again)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert f"a performance of {len(CUES)} commands over {FRAMES} frames; re-run" in out.out
    rec, rep = load(performance), load(again)
    assert np.abs(rep.q - rec.q).max() <= REPLAY_TOL and np.array_equal(rep.frame_index, np.arange(FRAMES))
    assert rep.command_json.tolist() == rec.command_json.tolist()        # the replay is a performance too
    assert rep.command_frame.tolist() == rec.command_frame.tolist()
    assert set(rep.command_source.tolist()) == {"test"}


@pytest.mark.slow
def test_replay_frames_plays_a_performances_recorded_frames(RIG, performance, tmp_path, capsys, stream_clock):
    again = tmp_path / "again.npz"
    assert main(["replay", str(performance), *RIG, "--frames", "--record", str(again)]) == 0
    assert "re-run" not in capsys.readouterr().out
    rep = load(again)
    assert np.array_equal(rep.q, load(performance).q) and "command_frame" not in rep.arrays


@pytest.mark.slow
def test_a_performance_whose_rerun_differs_is_refused_before_a_port_opens(RIG, performance, tmp_path, capsys):
    q = np.load(performance)["q"] + np.where(np.arange(FRAMES) == 150, 1e-6, 0.0)[:, None]
    bad = edited(performance, tmp_path, q=q)
    assert main(["replay", str(bad), *RIG]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "the re-run differs from the recorded frame 150 by 1e-06" in err[0], err


@pytest.fixture(scope="module")
def skipped(tmp_path_factory) -> tuple[Path, Path]:
    """A rigless walk's recording (1 s) and a copy as a stream that skipped frames 40..44 would leave it."""
    folder = tmp_path_factory.mktemp("gap")
    full = folder / "full.npz"
    assert main(["walk", "servo_quadruped", "--seconds", "1", "--record", str(full)]) == 0
    arrays = dict(np.load(full))
    keep = np.r_[0:40, 45:100]
    for k in ("t", "q", "body", "feet", "contact", "residual"):
        arrays[k] = arrays[k][keep]
    arrays["frame_index"] = keep
    gap = folder / "gap.npz"
    np.savez(gap, **arrays)
    return full, gap


def test_a_recording_that_skipped_frames_plays_by_frame_index(skipped):
    full, gap = skipped
    rec = load(gap)
    frames = frames_of(rec)
    assert [f.index for f in frames] == list(range(100))
    for m in range(40, 45):
        w = (m - 39) / 6
        assert np.allclose(frames[m].q, (1 - w) * rec.q[39] + w * rec.q[40], atol=1e-15)
        assert frames[m].t == pytest.approx(m / 100)
    rig = load_rig("dxl_quadruped")
    # back to back the gap reads as one frame's jump, faster than the servos; by frame index it does not
    assert "needs" in str(preflight(Safety(rig, 100.0), rec.q))
    assert preflight(Safety(rig, 100.0), np.array([f.q for f in frames])) is None


@pytest.mark.slow
def test_replay_of_a_recording_that_skipped_frames_streams_every_frame(RIG, skipped, tmp_path, capsys, stream_clock):
    full, gap = skipped
    again = tmp_path / "again.npz"
    code = main(["replay", str(gap), *RIG, "--record", str(again)])
    assert code == 0, capsys.readouterr().err
    rep, rec = load(again), load(full)
    assert np.array_equal(rep.frame_index, np.arange(100))
    kept = np.r_[0:40, 45:100]
    assert np.array_equal(rep.q[kept], rec.q[kept])
