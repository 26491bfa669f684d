"""Show files and `poda play`: a show plays its cues at their frames, a broken show is refused in one
line per problem (file:line: key), a cue the engine refuses names its line before any port opens, and
a played show's recording re-runs to the same frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from poda_hw.bridge.recording import load
from poda_hw.bridge.rig import resolve_rig
from poda_hw.cli import _bridge as bridge_cli
from poda_hw.cli import main
from poda_hw.errors import PodaError
from poda_hw.figure.loader import resolve_figure, resolve_shipped, shipped
from poda_hw.live.performance import REPLAY_TOL, Performance, build_engine, check_rerun
from poda_hw.live.show import TAIL_S, load_show
from tests.depth import depth

SHOW = """figure = "servo_quadruped"
seconds = 2.5

[walk]
speed_mps = 0.04

[[cue]]
at_s = 1.0
command = "speed"
args = [0.05]

[[cue]]
at_s = 1.5
command = "path"
args = ["circle:2"]
"""


def write(tmp_path: Path, text: str, name: str = "show.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_shipped_show_loads_with_its_cues_at_their_frames():
    assert [p.stem for p in shipped("shows")] == ["quadruped_tour"]
    show = load_show("quadruped_tour")
    assert show.figure.name == "servo_quadruped" and show.frame_count == 1400
    assert [(c.frame, c.command.kind) for c in show.script.cues] == [(200, "speed"), (500, "path"),
                                                                   (800, "period"), (1100, "speed")]
    assert all(c.where.startswith(f"{show.path}:") and c.source == "show" for c in show.script.cues)


def test_a_show_without_seconds_ends_after_its_last_cue_and_finds_its_figure_beside_it(tmp_path):
    write(tmp_path, resolve_figure("servo_quadruped").read_text(), "puppet.toml")
    show = load_show(write(tmp_path, SHOW.replace("seconds = 2.5\n", "").replace('"servo_quadruped"',
                                                                                 '"puppet.toml"')))
    assert show.seconds == 1.5 + TAIL_S and show.figure.source == str(tmp_path / "puppet.toml")


@pytest.mark.slow
def test_a_show_plays_its_cues_from_their_frames(tmp_path, capsys):
    path = write(tmp_path, SHOW)
    out = tmp_path / "show.npz"
    assert main(["play", str(path), "--record", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "cues: 2 of 2 played (frames 100..150)" in printed and "250 frames at 100 Hz" in printed
    rec = load(out)
    show = load_show(path)
    plain = build_engine(show.figure, show.args)
    q = np.array([plain.step().q for _ in range(250)])
    assert np.array_equal(rec.q[:100], q[:100])            # before the speed cue: the walk as it was
    assert np.abs(rec.q[100:] - q[100:]).max() > 1e-3       # from it on: another walk
    speed = np.linalg.norm(np.diff(rec.body[:, :2, 3], axis=0), axis=1) * 100
    assert speed[60:95].mean() < 0.043 < 0.048 < speed[120:150].mean()   # 0.04 m/s, then 0.05
    assert rec.command_frame.tolist() == [100, 150]
    assert rec.command_json.tolist() == ['["speed", 0.05]', '["path", "circle:2"]']
    assert rec.settings["show"] == str(path)


@pytest.mark.slow
def test_a_played_show_reruns_to_the_same_frames(tmp_path, capsys):
    path = write(tmp_path, SHOW)
    out = tmp_path / "show.npz"
    assert main(["play", str(path), "--seconds", "1.6", "--record", str(out)]) == 0
    rec = load(out)
    q, dq = check_rerun(rec, Performance.of(rec, str(out)), str(out))
    assert dq <= REPLAY_TOL and len(q) == 160


def _line(text: str, key: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if line.startswith(key))


# name -> (edit of SHOW, key the line starts with, fragment of the message)
BROKEN = {
    "unknown_key": (lambda s: s.replace("args = [0.05]", "args = [0.05]\nspeed = 3"), "speed = 3",
                    "cue[0].speed: unknown key"),
    "time_goes_back": (lambda s: s.replace("at_s = 1.5", "at_s = 0.5"), "at_s = 0.5",
                       "cue[1].at_s: 0.5 s is before the cue before it (1 s)"),
    "unknown_command": (lambda s: s.replace('command = "speed"', 'command = "fly"'), 'command = "fly"',
                        "cue[0].command: must be one of"),
    "estop": (lambda s: s.replace('command = "speed"', 'command = "estop"'), 'command = "estop"',
              "cue[0].command: must be one of"),
    "speed_out_of_range": (lambda s: s.replace("[0.05]", "[1e9]"), "args = [1e9]",
                           "cue[0].args: command speed: 1000000000.0 m/s is out of range"),
    "args_not_a_list": (lambda s: s.replace("[0.05]", "0.05"), "args = 0.05", "cue[0].args: must be a list"),
    "too_many_args": (lambda s: s.replace("[0.05]", "[0.05, 2]"), "args = [0.05, 2]",
                      "cue[0].args: command speed: 2 arguments, it takes 1"),
    "seconds_before_last_cue": (lambda s: s.replace("seconds = 2.5", "seconds = 1.2"), "seconds = 1.2",
                                "seconds: 1.2 s ends the show before its last cue (at 1.5 s)"),
    "walk_speed_negative": (lambda s: s.replace("speed_mps = 0.04", "speed_mps = -1"), "speed_mps = -1",
                            "walk.speed_mps: must be in"),
    "no_figure": (lambda s: s.replace('figure = "servo_quadruped"\n', ""), None, "missing required key 'figure'"),
    "unknown_figure": (lambda s: s.replace('"servo_quadruped"', '"puppet"'), "figure =",
                       "figure: no figure file 'puppet' (beside the show or from here) and no shipped figure"),
    "not_toml": (lambda s: s.replace("at_s = 1.0", "at_s = = 1.0"), "at_s = = 1.0", "not valid TOML"),
}


@pytest.mark.parametrize("case", BROKEN)
def test_a_broken_show_is_refused_in_one_line_naming_file_line_and_key(case, tmp_path, capsys):
    edit, key, fragment = BROKEN[case]
    text = edit(SHOW)
    path = write(tmp_path, text)
    assert main(["play", str(path)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    where = f"{path}:{_line(text, key)}: " if key else f"{path}: "
    assert err[0].startswith(f"poda play: {where}") and fragment in err[0], err


@pytest.fixture
def no_port(monkeypatch):
    def refuse(*args, **kw):
        raise AssertionError("poda play built the rig's drivers for a show it should have refused")
    monkeypatch.setattr(bridge_cli, "make_drivers", refuse)


@pytest.mark.parametrize("rig", [[], ["--rig", "dxl_quadruped", "--port", "emulated"]])
def test_a_cue_the_engine_refuses_names_its_line_before_a_port_opens(rig, tmp_path, capsys, no_port):
    text = SHOW.replace('["circle:2"]', '["circle:0.01"]')   # a circle no leg can follow
    path = write(tmp_path, text)
    assert main(["play", str(path), *rig]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    line = _line(text, 'command = "path"')
    assert err[0].startswith(f"poda play: {path}:{line}: cue[1]: frame 150: command path circle:0.01: refused by "
                             f"the engine: "), err


@pytest.mark.dynamixel
@pytest.mark.slow
def test_a_show_streams_to_a_rig_and_its_recording_reruns_to_the_same_frames(tmp_path, capsys, stream_clock):
    rig = tmp_path / "rig.toml"   # no bus watchdog: a loaded machine's stall after a cue would trip it
    rig.write_text(resolve_rig("dxl_quadruped").read_text().replace("watchdog_ms = 100", "watchdog_ms = 0"))
    path = write(tmp_path, SHOW)
    out = tmp_path / "rig.npz"
    code = main(["play", str(path), "--rig", str(rig), "--port", "emulated", "--soft-start", "0",
                 "--record", str(out)])
    assert code == 0, capsys.readouterr().err
    rec = load(out)
    assert rec.command_frame.tolist() == [100, 150] and len(rec) == 250
    offline = tmp_path / "offline.npz"
    assert main(["play", str(path), "--record", str(offline)]) == 0
    assert np.abs(load(offline).q - rec.q).max() <= REPLAY_TOL
    assert check_rerun(rec, Performance.of(rec, str(out)), str(out))[1] <= REPLAY_TOL


HOSTILE = ["1e308", "-1e308", "nan", "-inf", "inf", "-1", "0", "9" * 400, '"x"', "true", "[1, [2]]", "{ a = 1 }",
           "[" * 40 + "]" * 40, '"estop"', '"circle:0"', "[]", '["sit", 1e9]', '"\\u0000"', "1979-05-27"]


@settings(**depth(60, 20), deadline=10_000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_a_mutated_show_loads_or_is_refused_naming_its_file(tmp_path, data):
    lines = resolve_shipped("quadruped_tour", "shows").read_text().splitlines()
    values = [i for i, line in enumerate(lines) if " = " in line]
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.sampled_from(values))
        if data.draw(st.booleans()):
            key = lines[i].split(" = ")[0]
            lines[i] = f"{key} = {data.draw(st.sampled_from(HOSTILE))}"
        else:
            lines[i] = ""
    path = write(tmp_path, "\n".join(lines))
    try:
        load_show(path)
    except PodaError as e:
        assert all(line.startswith(f"{path}:") for line in str(e).splitlines()), str(e)
