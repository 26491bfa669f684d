"""Frames computed ahead in a process of their own (poda_hw.live.ahead): in order, bounded, an error
raised where it happened, the child ended when the consumer stops; and a show whose posture cues cost
more than a slot plays on the emulated rig with its 100 ms bus watchdog (computed in the clock thread
it tripped the watchdog at its first posture; in a thread beside it, now and then)."""

import io
import multiprocessing
import time
from contextlib import redirect_stderr, redirect_stdout

import pytest

from poda_hw.cli import main
from poda_hw.live.ahead import ahead


def test_items_come_in_order_at_most_limit_ahead(tmp_path):
    made = tmp_path / "made"         # the child's own record of what it made (its memory is its own)

    def items():
        for i in range(50):
            with made.open("a") as f:
                f.write(f"{i}\n")
            yield i
    it = ahead(items(), limit=4)
    assert next(it) == 0
    time.sleep(0.3)
    assert len(made.read_text().split()) <= 1 + 4 + 1   # the one taken, the ones in flight, one waiting
    assert list(it) == list(range(1, 50))


def test_an_error_is_raised_in_the_consumer_at_its_item():
    def items():
        yield 1
        raise ValueError("frame 2 failed")
    it = ahead(items())
    assert next(it) == 1
    with pytest.raises(ValueError, match="frame 2 failed"):
        next(it)


def test_the_child_ends_when_the_consumer_does():
    def items():
        i = 0
        while True:
            yield i
            i += 1
    it = ahead(items(), limit=2)
    assert next(it) == 0
    assert multiprocessing.active_children()
    it.close()
    assert not multiprocessing.active_children()


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_a_show_with_posture_cues_plays_on_the_emulated_rig(tmp_path):
    show = tmp_path / "sit.toml"
    show.write_text('figure = "servo_quadruped"\nseconds = 7.0\nrate_hz = 100.0\n'
                    '[[cue]]\nat_s = 0.5\ncommand = "posture"\nargs = ["sit"]\n'
                    '[[cue]]\nat_s = 4.5\ncommand = "posture"\nargs = ["stand"]\n')
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = main(["play", str(show), "--rig", "dxl_quadruped", "--port", "emulated", "--soft-start", "0.2"])
    assert code == 0, err.getvalue()
    assert "stream: " in out.getvalue() and "bus faults: 0" in out.getvalue()
