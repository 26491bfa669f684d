"""The live frame source computed apart (poda_hw.live.apart): a command is prepared for a frame counted
from the first frame the consumer has not sent, not from the child's look-ahead — it takes effect
inside the frames the child had computed ahead (those are dropped) — and the frames handed out are
consecutive and those of an engine given the recorded commands at their frames; `newest()` is the newest
frame the child computed, ahead of those handed out."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from poda_hw.bridge.recording import Recorder
from poda_hw.bridge.rig import load_rig
from poda_hw.bridge.safety import Safety
from poda_hw.live import apart
from poda_hw.live.commands import Command
from poda_hw.live.inbox import Inbox
from poda_hw.live.performer import Performer, SpeedCheck
from poda_hw.locomotion.engine import Engine
from tests.test_performer import commands_of

RATE = 50.0
PERIOD_S = 2.5          # as tests/test_performer.py walks dxl_quadruped's servos
BLOCK = 16              # poda drive's LIVE_BLOCK_FRAMES
#: the consumer takes a frame every 40 ms (a 50 Hz stream on a machine 2x slower): the lead a command
#: is prepared for (frames at 50 Hz per second it takes) then holds on a loaded machine, and a retry's too
PACE_S = 0.04


@pytest.mark.slow
def test_a_command_takes_effect_inside_the_frames_computed_ahead_and_the_frames_rerun(monkeypatch):
    monkeypatch.setattr(apart, "AHEAD_S", 4.0)     # 200 frames ahead: a command's lead (~10) falls inside
    rig = load_rig("dxl_quadruped")
    fig = rig.figure
    rec = Recorder(fig.joint_names, fig.leg_names, RATE)
    engine = Engine(fig, period=PERIOD_S, rate_hz=RATE, block_frames=BLOCK)
    p = Performer(engine, Inbox(), SpeedCheck(Safety(rig, RATE)), recorder=rec, driven=rig.driven, background=True)
    q = []
    with apart.Apart(p) as frames:
        t0 = time.perf_counter()
        for i, frame in zip(range(400), frames):    # until 50 frames after the command's (a loaded machine
            assert frame.index == i                  # prepares it in seconds, tried again further ahead)
            q.append(frame.q.copy())
            if i == 30:
                time.sleep(2.0)                      # the child fills its look-ahead meanwhile
                t0 = time.perf_counter() - (i + 1) * PACE_S
                frames.inbox.put(Command.make("speed", 0.02), "api")
            if commands_of(rec) and i >= commands_of(rec)[0][0] + 50:
                break
            time.sleep(max(0.0, t0 + (i + 1) * PACE_S - time.perf_counter()))
        dropped = frames.dropped
    table = commands_of(rec)
    assert [c for _, _, c in table] == ['["speed", 0.02]'] and 31 <= table[0][0] < len(q)
    assert dropped > 0                              # the child's frames from the command's frame on, replaced
    e = Engine(fig, period=PERIOD_S, rate_hz=RATE)                   # the re-run, in blocks of 64
    rerun = []
    for k in range(len(q)):
        if k == table[0][0]:
            e.command(speed=json.loads(table[0][2])[1])
        rerun.append(e.step().q.copy())
    assert np.abs(np.array(q) - np.array(rerun)).max() <= 1e-9


@pytest.mark.slow
def test_newest_is_a_frame_computed_ahead_of_the_one_handed_out():
    rig = load_rig("dxl_quadruped")
    engine = Engine(rig.figure, period=PERIOD_S, rate_hz=RATE, block_frames=BLOCK)
    p = Performer(engine, Inbox(), SpeedCheck(Safety(rig, RATE)), driven=rig.driven, background=True)
    depth = max(2, int(np.ceil(apart.AHEAD_S * RATE)))
    with apart.Apart(p) as frames:
        assert frames.newest() is None                      # nothing received yet
        seen = []
        for _, frame in zip(range(40), frames):
            time.sleep(0.02)                                # the child fills its look-ahead meanwhile
            newest = frames.newest()
            if newest is not None:
                assert frame.index < newest.index <= frame.index + depth
                seen.append(newest.index - frame.index)
        assert max(seen) > 1
