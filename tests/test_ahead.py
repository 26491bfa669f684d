"""Frames computed ahead in a thread of their own (poda_hw.live.ahead): in order, bounded, an error
raised where it happened, the producer stopped when the consumer stops; and a show whose posture cues
cost more than a slot plays on the emulated rig (by hand, on a quiet machine and the shipped rig's
100 ms watchdog: 0 of 900 frames skipped, lateness max 5.2 ms — in this test, beside others, up to
30 of 700 are skipped as late; computed in the clock thread it tripped the
watchdog at its first posture; here a 1 s watchdog, as tests/test_drive.py's `slack_rig` says why)."""

import io
import threading
import time
from contextlib import redirect_stderr, redirect_stdout

import pytest

from poda_hw.cli import main
from poda_hw.live.ahead import ahead
from tests.test_drive import slack_rig


def test_items_come_in_order_at_most_limit_ahead():
    made = []

    def items():
        for i in range(50):
            made.append(i)
            yield i
    it = ahead(items(), limit=4)
    assert next(it) == 0
    time.sleep(0.2)
    assert len(made) <= 1 + 4 + 1                     # the one taken, the queue, the one waiting for room
    assert list(it) == list(range(1, 50))


def test_an_error_is_raised_in_the_consumer_at_its_item():
    def items():
        yield 1
        raise ValueError("frame 2 failed")
    it = ahead(items())
    assert next(it) == 1
    with pytest.raises(ValueError, match="frame 2 failed"):
        next(it)


def test_the_producer_stops_when_the_consumer_does():
    def items():
        i = 0
        while True:
            yield i
            i += 1
    before = threading.active_count()
    it = ahead(items(), limit=2)
    next(it)
    it.close()
    time.sleep(0.3)
    assert threading.active_count() <= before


@pytest.mark.slow
@pytest.mark.dynamixel
def test_a_show_with_posture_cues_plays_on_the_emulated_rig(tmp_path):
    show = tmp_path / "sit.toml"
    show.write_text('figure = "servo_quadruped"\nseconds = 7.0\nrate_hz = 100.0\n'
                    '[[cue]]\nat_s = 0.5\ncommand = "posture"\nargs = ["sit"]\n'
                    '[[cue]]\nat_s = 4.5\ncommand = "posture"\nargs = ["stand"]\n')
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = main(["play", str(show), "--rig", slack_rig(tmp_path), "--port", "emulated", "--soft-start", "0.2"])
    assert code == 0, err.getvalue()
    assert "stream: " in out.getvalue() and "bus faults: 0" in out.getvalue()
