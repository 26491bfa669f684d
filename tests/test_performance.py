"""Performances: the commands table a recording saves (chunked, trimmed to the frames recorded, validated
as untrusted input), the deterministic script runner, and a re-run that gives the recorded frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from poda_hw.bridge import spool
from poda_hw.bridge.recording import Recorder, load
from poda_hw.errors import PodaError
from poda_hw.figure.loader import load_figure
from poda_hw.live.commands import Command, apply
from poda_hw.live.performance import REPLAY_TOL, Performance, build_engine, check_rerun, engine_args
from poda_hw.live.script import Cue, Script, run_script
from poda_hw.locomotion.engine import Engine
from tests.test_replay import edited

FRAMES = 160
#: a command of each kind the engine takes today, two at one frame
CUES = [Cue(20, Command.make("speed", 0.05)), Cue(45, Command.make("gait", "trot")),
        Cue(80, Command.make("period", 1.1)), Cue(110, Command.make("path", "circle:2")),
        Cue(110, Command.make("speed", 0.04))]


@pytest.fixture(scope="module")
def figure():
    return load_figure("servo_quadruped")


def record(figure, path: Path, cues=CUES, frames=FRAMES, beside: bool = True) -> Path:
    args = engine_args(rate_hz=100.0)
    rec = Recorder(figure.joint_names, figure.leg_names, 100.0, figure.text,
                   {"figure": str(figure.source), "engine": args}, beside=path if beside else None)
    for f in run_script(build_engine(figure, args), Script(cues), frames,
                        lambda k, c: rec.add_command(k, "test", c.command.to_json())):
        rec.add(f)
    rec.save(path, overwrite=True)
    rec.close()
    return path


@pytest.fixture(scope="module")
def performance(figure, tmp_path_factory) -> Path:
    return record(figure, tmp_path_factory.mktemp("perf") / "perf.npz")


def test_the_commands_table_is_saved_in_frame_order(performance):
    rec = load(performance)
    assert rec.command_frame.tolist() == [c.frame for c in CUES]
    assert rec.command_json.tolist() == [c.command.to_json() for c in CUES]
    assert set(rec.command_source.tolist()) == {"test"}


@pytest.mark.parametrize("beside", [False, True])
def test_many_commands_go_in_chunks_and_those_after_the_last_frame_are_not_saved(tmp_path, beside):
    rec = Recorder(["a.j"], ["a"], 100.0, beside=tmp_path / "r.npz" if beside else None)
    n = 3 * spool.CHUNK_ROWS + 5
    texts = [Command.make("path", "straight:" + "1" * (1 + i % 7)).to_json() for i in range(n)]
    for i, text in enumerate(texts):
        rec.add_command(i // 2, "é" * (i % 3), text)
    assert len(rec.commands.rows._chunks["command_frame"]) == (0 if beside else 3)  # not kept as a list
    rec.add_command(n, "osc", texts[0])   # after the last frame recorded: dropped
    for k in range(n // 2 + 1):
        rec.add(type("F", (), dict(t=k / 100, index=k, body_in_world=np.eye(4), q=[0.0], feet_in_world=[[0, 0, 0]],
                                   contact=[True], residual_m=[0.0]))())
    got = load(rec.save(tmp_path / "r.npz"))
    assert got.command_frame.tolist() == [i // 2 for i in range(n)]
    assert got.command_json.tolist() == texts
    assert got.command_source.tolist() == ["é" * (i % 3) for i in range(n)]
    with pytest.raises(ValueError):
        rec.add_command(3, "osc", texts[0])   # before the last one: the table is in frame order
    rec.close()


BAD = {
    "short_json": ({"command_json": np.array(['["speed", 0.1]'])}, "command_json: shape (1,), expected (5,)"),
    "frames_back": ({"command_frame": np.array([20, 45, 44, 110, 110])},
                    "command_frame[2] = 44 comes before command_frame[1] = 45"),
    "frame_after": ({"command_frame": np.array([20, 45, 80, 110, FRAMES])},
                    f"command_frame[4] = {FRAMES} is outside the recording's frames 0..{FRAMES - 1}"),
    "frame_negative": ({"command_frame": np.array([-1, 45, 80, 110, 110])}, "command_frame[0] = -1 is outside"),
    "frame_floats": ({"command_frame": np.array([20.0, 45, 80, 110, 110])}, "command_frame: float64 array"),
    "no_source": ({"command_source": None}, "'command_source' is missing"),
    "frames_skipped_forever": ({"frame_index": np.r_[0:FRAMES - 1, 10**12]},
                               f"frame_index[{FRAMES - 1}] = 1000000000000: more frames skipped than the "
                               f"{FRAMES} sent"),
}


@pytest.mark.parametrize("case", BAD)
def test_load_refuses_a_bad_commands_table_in_one_line(case, performance, tmp_path):
    arrays, fragment = BAD[case]
    with pytest.raises(PodaError) as e:
        load(edited(performance, tmp_path, **arrays))
    assert fragment in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("text, fragment", [("speed 0.1", "is not JSON"), ('["speed", 1e9]', "out of range"),
                                            ('["fly"]', "unknown command"), ('["estop"]', "estop is the stream's")])
def test_a_command_row_that_is_not_a_command_is_refused_naming_the_row(performance, tmp_path, text, fragment):
    texts = load(performance).command_json.tolist()
    texts[3] = text
    rec = load(edited(performance, tmp_path, command_json=np.array(texts)))
    with pytest.raises(PodaError) as e:
        Performance.of(rec, "perf.npz")
    assert str(e.value).startswith("perf.npz: command_json[3]: ") and fragment in str(e.value)


@pytest.mark.parametrize("config, fragment", [("x = ", "config: the figure's text does not load: "),
                                              ("#" * (1 << 21), "config: 2097152 bytes, over the")])
def test_a_performance_whose_figure_text_is_not_a_figure_is_refused(performance, tmp_path, config, fragment):
    rec = load(edited(performance, tmp_path, config=np.array(config)))
    with pytest.raises(PodaError, match=fragment):
        Performance.of(rec, "perf.npz")


@pytest.mark.slow
def test_a_command_takes_effect_from_its_frame(figure):
    plain = [f.q.copy() for f in build_engine(figure, engine_args()).run(0.6)]
    eng = build_engine(figure, engine_args())
    scripted = [f.q.copy() for f in run_script(eng, Script([Cue(30, Command.make("speed", 0.04))]), 60)]
    assert all(np.array_equal(a, b) for a, b in zip(plain[:30], scripted[:30]))
    assert not np.allclose(plain[45], scripted[45])
    by_hand = build_engine(figure, engine_args())
    q = [by_hand.step().q.copy() for _ in range(30)]
    apply(by_hand, Command.make("speed", 0.04))
    q += [by_hand.step().q.copy() for _ in range(30)]
    assert all(np.array_equal(a, b) for a, b in zip(q, scripted))


def test_a_performance_reruns_to_its_recorded_frames(performance):
    rec = load(performance)
    perf = Performance.of(rec, str(performance))
    assert perf is not None and perf.frame_count == FRAMES and perf.script.rerun
    q, dq = check_rerun(rec, perf, str(performance))
    assert dq <= REPLAY_TOL and q.shape == rec.q.shape


def test_a_rerun_on_another_engine_is_refused(performance, tmp_path):
    rec = load(performance)
    rec.settings["engine"]["kinematic"] = True
    with pytest.raises(PodaError, match="the re-run differs from the recorded frame 0 by .*--frames"):
        check_rerun(rec, Performance.of(rec, "p.npz"), "p.npz")


def test_a_refused_command_in_a_rerun_says_the_engine_differs(performance, tmp_path):
    rec = load(edited(performance, tmp_path, command_json=np.array(
        [c.command.to_json() for c in CUES[:2]] + ['["period", 0.01]'] + [c.command.to_json() for c in CUES[3:]])))
    with pytest.raises(PodaError) as e:
        check_rerun(rec, Performance.of(rec, "p.npz"), "p.npz")
    assert "p.npz: command row 2 (from test): frame 80: command period 0.01: refused by the engine" in str(e.value)
    assert "not the engine that recorded it" in str(e.value)


def test_a_script_is_in_frame_order():
    with pytest.raises(PodaError, match="a script is in frame order"):
        Script([Cue(5, Command.make("start")), Cue(4, Command.make("stop"))])


def test_a_rigless_walk_recording_keeps_its_figure_text_and_settings(tmp_path, figure):
    from poda_hw.cli import main
    path = tmp_path / "walk.npz"
    assert main(["walk", "servo_quadruped", "--seconds", "0.2", "--period", "3", "--record", str(path)]) == 0
    rec = load(path)   # an empty Recorder was falsy, so `recorder_for(...) or Recorder(...)` dropped both
    assert str(rec.config) == figure.text and rec.settings["period_s"] == 3.0


def test_a_performance_that_skipped_frames_reruns_them(performance, tmp_path):
    full = load(performance)
    keep = np.r_[0:60, 66:FRAMES]
    arrays = {k: getattr(full, k)[keep] for k in ("t", "q", "body", "feet", "contact", "residual")}
    rec = load(edited(performance, tmp_path, frame_index=keep, **arrays))
    q, dq = check_rerun(rec, Performance.of(rec, "p.npz"), "p.npz")
    assert dq <= REPLAY_TOL and np.abs(q - full.q).max() <= REPLAY_TOL   # the skipped frames computed again


#: a live drive's block size and a steered walk whose path window regrows at other frames at another
#: block size (the CI failure of 4bfb83f: 2.5e-6 apart at frame 423 when the re-run took 64 a block)
STEERED = [Cue(56, Command.make("start")), Cue(103, Command.make("speed", 0.03)), Cue(177, Command.make("turn", 4.0)),
           Cue(294, Command.make("gait", "walk"))]


def record_steered(figure, path: Path, block_frames: int, frames: int = 430) -> Path:
    """A performance recorded as a live drive records it: the engine made first (LIVE_BLOCK_FRAMES a
    block), its arguments read from it (cli/_common.py settings_of)."""
    engine = Engine(figure, gait="trot", rate_hz=50.0, block_frames=block_frames)
    args = engine_args(gait="trot", rate_hz=engine.rate_hz, block_frames=engine.block_frames)
    rec = Recorder(figure.joint_names, figure.leg_names, 50.0, figure.text,
                   {"figure": str(figure.source), "engine": args})
    for f in run_script(engine, Script(STEERED), frames,
                        lambda k, c: rec.add_command(k, "test", c.command.to_json())):
        rec.add(f)
    rec.save(path, overwrite=True)
    rec.close()
    return path


@pytest.mark.slow
def test_a_steered_performance_reruns_at_the_block_size_it_was_recorded_at(figure, tmp_path):
    rec = load(record_steered(figure, tmp_path / "steered.npz", 16))
    assert rec.settings["engine"]["block_frames"] == 16
    q, dq = check_rerun(rec, Performance.of(rec, "steered.npz"), "steered.npz")
    assert dq <= REPLAY_TOL


@pytest.mark.parametrize("block", [0, -3, 10**9, 2.5, "16", True])
def test_a_recordings_block_size_is_checked(block):
    with pytest.raises(PodaError, match=r"are not an engine's \(block_frames: an integer in \[1, 1024\]"):
        build_engine(load_figure("servo_quadruped"), {**engine_args(), "block_frames": block})
