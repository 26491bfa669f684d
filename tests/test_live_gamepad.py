"""The gamepad input: the mapping file validated (file:line:key), and the reader fed kernel input_event
bytes through a pipe (a recorded pad: struct input_event as linux/input.h lays it out) — buttons, hats,
the e-stop chord, a stick rate-limited into commands, SYN_DROPPED, unplugging; on a machine with
/dev/uinput, a virtual pad through the evdev package end to end."""

import os
import time

import pytest

evdev = pytest.importorskip("evdev", reason="evdev not installed: pip install 'poda_hw[live]' (Linux)")

from evdev import ecodes as e  # noqa: E402

from poda_hw.errors import ConfigError, PodaError  # noqa: E402
from poda_hw.live.inbox import Inbox  # noqa: E402
from poda_hw.live.inputs import open_input  # noqa: E402
from poda_hw.live.inputs.gamepad import EVENT, GamepadInput  # noqa: E402
from poda_hw.live.inputs.gamepad_map import load_mapping  # noqa: E402
from tests.live_helpers import commands  # noqa: E402

pytestmark = pytest.mark.live

GAITS = ["walk", "trot"]
POSTURES = ["stand", "sit", "rest"]
STICK = (-32768, 32767)


def ev(type_: int, code: int, value: int) -> bytes:
    """One struct input_event, with a SYN_REPORT after it (as a pad sends each change)."""
    t = time.time()
    return EVENT.pack(int(t), int(t % 1 * 1e6), type_, code, value) + EVENT.pack(int(t), 0, e.EV_SYN, e.SYN_REPORT, 0)


def press(code: int) -> bytes:
    return ev(e.EV_KEY, code, 1) + ev(e.EV_KEY, code, 0)


@pytest.fixture
def pad():
    """(inbox, input, the pipe's write end) of the default mapping reading a pipe."""
    r, w = os.pipe()
    box = Inbox()
    inp = GamepadInput(box, r, load_mapping(None, GAITS, POSTURES), GAITS, POSTURES,
                       {e.ABS_X: STICK, e.ABS_Y: STICK})
    inp.start()
    yield box, inp, w
    inp.close()
    for fd in (r, w):
        try:
            os.close(fd)
        except OSError:
            pass


def test_buttons_and_hats_become_commands(pad):
    box, inp, w = pad
    os.write(w, press(e.BTN_START) + press(e.BTN_SOUTH) + press(e.BTN_EAST) + press(e.BTN_NORTH)
             + ev(e.EV_ABS, e.ABS_HAT0Y, -1) + ev(e.EV_ABS, e.ABS_HAT0Y, -1) + ev(e.EV_ABS, e.ABS_HAT0Y, 0)
             + ev(e.EV_ABS, e.ABS_HAT0Y, 1) + ev(e.EV_KEY, e.BTN_SELECT, 2) + press(e.BTN_SELECT)
             + press(e.BTN_MODE))
    assert commands(box, 7) == ["start", "gait walk", "gait trot", "posture stand", "posture sit", "stop", "estop"]
    assert box.rejected_counts["gamepad"] == 1           # BTN_NORTH: the figure has no third gait
    lines = inp.help_lines()
    assert "ABS_Y speed (max 0.1 m/s)" in lines[0] and "BTN_TL + BTN_TR together: E-STOP" in lines[-1]
    assert "BTN_EAST gait trot" in lines[1] and "BTN_NORTH" not in " ".join(lines)   # no third gait: not shown


def test_the_two_shoulder_buttons_held_together_are_the_estop(pad):
    box, _, w = pad
    os.write(w, press(e.BTN_TL) + ev(e.EV_KEY, e.BTN_TL, 1) + ev(e.EV_KEY, e.BTN_TR, 1))
    assert commands(box, 1) == ["estop"]


def test_the_stick_is_rate_limited_and_its_rest_position_arrives(pad):
    box, inp, w = pad
    burst = b"".join(ev(e.EV_ABS, e.ABS_Y, -v) for v in range(0, 32768, 128))       # pushed forward, 256 events
    burst += ev(e.EV_ABS, e.ABS_Y, -32768) + ev(e.EV_ABS, e.ABS_Y, 1000)             # then let go (dead zone)
    os.write(w, burst)
    got = []
    end = time.monotonic() + 5.0
    while (not got or got[-1].command.args[0] != 0.0) and time.monotonic() < end:
        got += box.take()
        time.sleep(0.01)
    assert [a.command.kind for a in got] == ["speed"] * len(got) and got[-1].command.args == (0.0,)
    interval = inp.mapping.interval_s
    assert all(b.at_s - a.at_s >= interval - 0.002 for a, b in zip(got, got[1:]))       # no flood
    assert len(got) <= 2 + (got[-1].at_s - got[0].at_s) / interval
    os.write(w, ev(e.EV_ABS, e.ABS_Y, -32768) + ev(e.EV_ABS, e.ABS_X, -32768))
    assert sorted(commands(box, 2)) == ["speed 0.1", "turn 45"]      # full forward, full left


def test_split_events_and_syn_dropped(pad):
    box, _, w = pad
    data = press(e.BTN_START)
    os.write(w, data[:7])
    time.sleep(0.05)
    os.write(w, data[7:])
    assert commands(box, 1) == ["start"]
    dropped = EVENT.pack(0, 0, e.EV_SYN, e.SYN_DROPPED, 0)
    os.write(w, ev(e.EV_KEY, e.BTN_TL, 1) + dropped + EVENT.pack(0, 0, e.EV_KEY, e.BTN_SELECT, 1)
             + EVENT.pack(0, 0, e.EV_SYN, e.SYN_REPORT, 0) + ev(e.EV_KEY, e.BTN_TR, 1) + press(e.BTN_SOUTH))
    assert commands(box, 1) == ["gait walk"]                 # neither the dropped stop nor an e-stop chord


def test_an_unplugged_pad_stops_the_puppet(pad):
    box, _, w = pad
    os.close(w)
    assert commands(box, 1) == ["stop"]
    assert "gamepad input closed" in box.rejected[-1][1]


BAD = """\
[axes.speed]
code = "ABS_NOPE"
max_mps = -1
wobble = 2

[buttons]
BTN_NOPE = "start"
BTN_SOUTH = "jump"
BTN_EAST = "gait gallop"
BTN_WEST = "posture sit soon"
"ABS_HAT9Z-" = "stop"
BTN_START = "stop now"

[estop]
together = ["BTN_TL"]
"""


def test_a_bad_mapping_names_every_problem_by_line_and_key(tmp_path):
    f = tmp_path / "pad.toml"
    f.write_text(BAD)
    with pytest.raises(ConfigError) as err:
        load_mapping(f, GAITS, POSTURES)
    lines = str(err.value).splitlines()
    expect = [(2, "axes.speed.code"), (3, "axes.speed.max_mps"), (4, "axes.speed.wobble"), (7, "buttons.BTN_NOPE"),
              (8, "buttons.BTN_SOUTH"), (9, "buttons.BTN_EAST"), (10, "buttons.BTN_WEST"),
              (11, "buttons.ABS_HAT9Z-"), (12, "buttons.BTN_START"), (15, "estop.together")]
    assert len(lines) == len(expect)
    for line, key in expect:
        assert any(x.startswith(f"{f}:{line}: {key}: ") for x in lines), (line, key, lines)


def test_a_mapping_by_names_and_without_axes(tmp_path):
    f = tmp_path / "pad.toml"
    f.write_text('[buttons]\nBTN_SOUTH = "posture rest 2.5"\nKEY_SPACE = "toggle"\n')
    m = load_mapping(f, GAITS, POSTURES)
    assert m.axes == {} and m.estop_together == ()
    r, w = os.pipe()
    box = Inbox()
    with GamepadInput(box, r, m, GAITS, POSTURES, {}):
        os.write(w, press(e.BTN_SOUTH) + press(e.KEY_SPACE) + press(e.KEY_SPACE))
        assert commands(box, 3) == ["posture rest 2.5", "stop", "start"]
    os.close(w)


@pytest.mark.parametrize("spec, error, match", [
    ("gamepad:/dev/input/event99", PodaError, "no such device"),
    ("gamepad:Some Pad", PodaError, "no input device named 'Some Pad'"),
    ("gamepad:missing.toml", ConfigError, "missing.toml"),
])
def test_a_missing_device_or_mapping_is_one_line(spec, error, match):
    with pytest.raises(error, match=match) as err:
        open_input(spec, Inbox(), GAITS, POSTURES)
    assert "\n" not in str(err.value)


@pytest.mark.skipif(not os.access("/dev/uinput", os.W_OK), reason="no writable /dev/uinput on this machine")
def test_a_virtual_pad_through_uinput():
    caps = {e.EV_KEY: [e.BTN_SOUTH, e.BTN_EAST, e.BTN_START, e.BTN_SELECT, e.BTN_TL, e.BTN_TR],
            e.EV_ABS: [(e.ABS_X, evdev.AbsInfo(0, 0, 255, 0, 0, 0)), (e.ABS_Y, evdev.AbsInfo(0, 0, 255, 0, 0, 0))]}
    with evdev.UInput(caps, name="poda test pad") as ui:
        time.sleep(0.3)                                  # udev makes the node
        box = Inbox()
        with open_input("gamepad:poda test pad", box, GAITS, POSTURES) as inp:
            assert "poda test pad" in inp.help_lines()[0]
            for code in (e.BTN_START, e.BTN_EAST):
                ui.write(e.EV_KEY, code, 1)
                ui.syn()
                ui.write(e.EV_KEY, code, 0)
                ui.syn()
            ui.write(e.EV_ABS, e.ABS_Y, 0)
            ui.syn()
            assert commands(box, 3) == ["start", "gait trot", "speed 0.1"]
