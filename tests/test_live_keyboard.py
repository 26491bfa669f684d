"""The keyboard input through a pty: key bytes written on the master side become commands in the inbox,
and the terminal's attributes come back as they were on every exit (close, an exception, a signal, the
terminal hanging up)."""

import os
import signal
import subprocess
import sys
import termios
import textwrap
import time

import pytest

from poda_hw.errors import PodaError
from poda_hw.live.inbox import Inbox
from poda_hw.live.inputs import open_input
from poda_hw.live.inputs.keyboard import KeyboardInput, posture_keys
from poda_hw.live.inputs.keys import ESC_WAIT_S, KeyDecoder
from tests.live_helpers import commands

GAITS = ["walk", "trot"]
POSTURES = ["stand", "sit", "rest"]


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    yield master, slave
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def test_the_decoder_tells_arrows_esc_and_keys_apart():
    keys = KeyDecoder()
    assert keys.feed(b"\x1b[Aw \x1bOD\x1b[1;5C\x1bq\xc3\xa9\x01", 0.0) == \
        ["up", "w", "space", "left", "unknown:b'\\x1b[1;5C'", "esc", "q", "é", "unknown:b'\\x01'"]
    assert keys.feed(b"\x1b", 1.0) == [] and keys.due_s() == pytest.approx(1.0 + ESC_WAIT_S)
    assert keys.expire(1.0 + ESC_WAIT_S / 2) == []
    assert keys.feed(b"[", 1.01) == [] and keys.feed(b"B", 1.02) == ["down"]      # split across reads
    assert keys.feed(b"\x1b", 2.0) == [] and keys.expire(2.0 + ESC_WAIT_S) == ["esc"] and keys.due_s() is None
    assert keys.feed(b"\x1b[", 3.0) == [] and keys.expire(3.1) == ["unknown:b'\\x1b['"]
    assert keys.feed(b"\xff\xe2\x82", 4.0) == ["unknown:b'\\xff'"] and keys.feed(b"\xac", 4.0) == ["€"]


def test_postures_take_their_first_free_letter():
    assert posture_keys(POSTURES) == {"t": "stand", "i": "sit", "r": "rest"}
    assert posture_keys(["sad", "wasd"]) == {}


def test_keys_through_a_pty_become_commands_and_the_terminal_is_restored(pty_pair):
    master, slave = pty_pair
    before = termios.tcgetattr(slave)
    box = Inbox()
    inp = KeyboardInput(box, slave, GAITS, POSTURES, speed_mps=0.05)
    lflag = termios.tcgetattr(slave)[3]
    assert not lflag & termios.ECHO and not lflag & termios.ICANON and lflag & termios.ISIG
    inp.start()
    os.write(master, b"w\x1b[A s\x1b[Ddd02ti 3x\x1bq")
    assert commands(box, 14) == ["speed 0.06", "speed 0.07", "stop", "speed 0.06", "turn 10", "turn 0",
                                 "turn -10", "turn 0", "gait trot", "posture stand", "posture sit", "start",
                                 "estop", "stop"]
    assert inp.quit_requested.is_set()
    assert box.rejected_counts["keyboard"] == 2        # 3 (no third gait) and x
    assert any("postures: t stand  i sit  r rest" in line for line in inp.help_lines())
    inp.close()
    inp.close()                                        # idempotent
    assert termios.tcgetattr(slave) == before


def test_esc_alone_is_an_estop_within_the_wait(pty_pair):
    master, slave = pty_pair
    box = Inbox()
    with KeyboardInput(box, slave, GAITS, POSTURES):
        t0 = time.monotonic()
        os.write(master, b"\x1b")
        assert commands(box, 1) == ["estop"]
        assert time.monotonic() - t0 < 0.5                 # ESC_WAIT_S, and the thread's wake-ups under load


def test_speed_never_goes_below_zero(pty_pair):
    master, slave = pty_pair
    box = Inbox()
    with KeyboardInput(box, slave, GAITS, POSTURES, speed_mps=0.01):
        os.write(master, b"ss")
        assert commands(box, 2) == ["speed 0", "speed 0"]


def test_an_exception_restores_the_terminal(pty_pair):
    _, slave = pty_pair
    before = termios.tcgetattr(slave)
    with pytest.raises(RuntimeError), KeyboardInput(Inbox(), slave, GAITS, POSTURES):
        assert termios.tcgetattr(slave) != before
        raise RuntimeError("boom")
    assert termios.tcgetattr(slave) == before


def test_a_hung_up_terminal_stops_the_puppet(pty_pair):
    master, slave = pty_pair
    box = Inbox()
    with KeyboardInput(box, slave, GAITS, POSTURES):
        os.close(master)
        assert commands(box, 1) == ["stop"]
    assert "closed" in box.rejected[-1][1]


SCRIPT = textwrap.dedent("""
    import signal, sys, time
    from poda_hw.live.inbox import Inbox
    from poda_hw.live.inputs import open_input
    def term(signum, frame):
        raise SystemExit(143)
    signal.signal(signal.SIGTERM, term)
    inp = open_input("keyboard", Inbox(), ["walk"], [])
    inp.start()
    try:
        print("ready", flush=True)
        time.sleep(30)
    finally:
        inp.close()
""")


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, -signal.SIGINT), (signal.SIGTERM, 143)])
def test_a_signal_restores_the_terminal_of_a_program(pty_pair, signum, code):
    """`open_input("keyboard")` on a program's standard input (a pty), ended by a signal: the `finally`
    that closes the input restores the terminal (SIGINT: KeyboardInterrupt, then Python ends by the
    signal; SIGTERM: a handler's SystemExit)."""
    _, slave = pty_pair
    before = termios.tcgetattr(slave)
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT], stdin=slave, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        assert termios.tcgetattr(slave)[3] & termios.ICANON == 0
        proc.send_signal(signum)
        assert proc.wait(20) == code
    finally:
        proc.kill()
        proc.wait()
    assert termios.tcgetattr(slave) == before


def test_keyboard_needs_a_terminal(monkeypatch, tmp_path):
    with open(os.devnull) as f:
        monkeypatch.setattr(sys, "stdin", f)
        with pytest.raises(PodaError, match="not a terminal"):
            open_input("keyboard", Inbox(), GAITS, POSTURES)
