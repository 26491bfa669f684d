"""The live frame source (poda_hw.live.performer): frames equal the engine's without commands; a command
takes effect at its frame, as the same command given to an engine there would; a refused one (the
engine's refusal, or a block a servo could not follow) changes no frame and says why in one line; on the
emulated bus a refused speed-up sends exactly the goals of the run without it and no goal the slew cap
had to hold back; e-stop; bounded memory."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

from poda_hw.bridge.recording import Recorder
from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.bridge.safety import Safety
from poda_hw.bridge.stream import Stream, StreamOptions
from poda_hw.live.commands import Command
from poda_hw.live.inbox import Inbox
from poda_hw.live.performer import PROBE_PERIODS, EStop, Performer, SpeedCheck, snapshot
from poda_hw.locomotion.engine import Engine
from tests.conftest import rig_on_emulated_buses

RATE = 50.0


def commands_of(rec: Recorder) -> list[tuple[int, str, str]]:
    """The commands table a recorder would save: (frame, source, command JSON) rows."""
    a = {k: c.array().tolist() for k, c in rec.commands.columns(up_to_frame=2**62).items()}
    return list(zip(a["command_frame"], a["command_source"], a["command_json"]))


def walk(rig, period: float = 2.5) -> Engine:
    return Engine(rig.figure, gait="walk", period=period, rate_hz=RATE)


def perform(performer: Performer, script: dict[int, list[Command]]) -> np.ndarray:
    """(T, n) the performer's frames' q, putting script[i] in its inbox after frame i was handed out."""
    out = []
    for i, frame in enumerate(performer):
        out.append(frame.q.copy())
        assert frame.index == i
        for c in script.get(i, ()):
            performer.inbox.put(c, "api")
    return np.array(out)


def engine_q(engine: Engine, n: int, commands: dict[int, dict]) -> np.ndarray:
    """(n, n_joints) of `engine`, `engine.command(**commands[k])` before frame k."""
    out = []
    for k in range(n):
        if k in commands:
            engine.command(**commands[k])
        out.append(engine.step().q.copy())
    return np.array(out)


def test_without_commands_the_frames_are_the_engines(rig):
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)), frames=150)
    q = perform(p, {})
    assert q.shape == (150, rig.n_joints)
    assert np.array_equal(q, engine_q(walk(rig), 150, {}))
    assert len(p._pending) <= p.engine.block_frames  # one block ahead at most


def test_a_snapshot_goes_on_exactly_as_the_engine(rig):
    e = walk(rig)
    for _ in range(77):
        e.step()
    c = snapshot(e)
    assert c.figure is e.figure
    assert np.array_equal(engine_q(c, 100, {}), engine_q(e, 100, {}))


def test_a_command_takes_effect_at_its_frame_and_is_recorded(rig):
    rec = Recorder(rig.figure.joint_names, rig.figure.leg_names, RATE)
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)), recorder=rec, frames=200)
    q = perform(p, {70: [Command.make("period", 3.0)], 140: [Command.make("speed", 0.02)]})
    want = engine_q(walk(rig), 200, {71: {"period": 3.0}, 141: {"speed": 0.02}})
    assert np.abs(q - want).max() <= 1e-12
    assert commands_of(rec) == [(71, "api", '["period", 3.0]'), (141, "api", '["speed", 0.02]')]
    assert p.applied == 2 and p.refused == 0


@pytest.mark.parametrize("command, why", [
    (Command.make("gait", "nosuch"), r"unknown gait 'nosuch'"),
    (Command.make("period", 0.6), r"joint \S+ needs [\d.]+ rad/s at t = [\d.]+ s \(frame \d+\); its servo's "
                                  r"limit is 5\.91 rad/s"),
])
def test_a_refused_command_changes_no_frame_and_says_why_in_one_line(rig, command, why):
    said: list[str] = []
    rec = Recorder(rig.figure.joint_names, rig.figure.leg_names, RATE)
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)), recorder=rec, frames=200, say=said.append)
    q = perform(p, {90: [command]})
    assert np.array_equal(q, engine_q(walk(rig), 200, {}))
    assert len(said) == 1 and "\n" not in said[0]
    assert said[0].startswith(f"refused {command} (api) before frame 91: ") and re.search(why, said[0])
    assert commands_of(rec) == [] and p.refused == 1 and p.applied == 0


def test_commands_in_one_frame_are_each_tried_as_a_whole(rig):
    said: list[str] = []
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)), frames=160, say=said.append)
    q = perform(p, {30: [Command.make("period", 3.0), Command.make("period", 0.6), Command.make("speed", 0.02)]})
    assert np.abs(q - engine_q(walk(rig), 160, {31: {"period": 3.0}})).max() > 1e-6  # the speed went on
    e = walk(rig)
    want = engine_q(e, 31, {}).tolist()
    e.command(period=3.0)
    e.command(speed=0.02)
    want += engine_q(e, 129, {}).tolist()
    assert np.abs(q - np.array(want)).max() <= 1e-12
    assert len(said) == 1 and "refused period 0.6" in said[0] and p.applied == 2


def test_an_estop_command_raises_at_once(rig):
    p = Performer(walk(rig), Inbox(), frames=100)
    next(p)
    p.inbox.put(Command.make("estop"), "keyboard")
    with pytest.raises(EStop, match="e-stop from keyboard"):
        next(p)


def test_memory_stays_flat_over_a_long_run(rig):
    import tracemalloc
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)))
    for _ in range(200):
        next(p)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for _ in range(1500):
        next(p)
    grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(before, "filename"))
    tracemalloc.stop()
    assert grown < 2_000_000  # bytes: a block and a state or two, not 1500 frames' worth of states


def slow_rig(tmp_path, speed_rad_s: float):
    """A copy of dxl_quadruped whose servos may turn at most `speed_rad_s`, with a 1 s bus watchdog (a
    loaded machine's CPU stall must not trip it: the stream's clock is exact, the watchdog's is not)."""
    text = re.sub(r'(shaft = "[-+][xyz]") }', rf"\1, max_speed_rad_s = {speed_rad_s} }}",
                  resolve_rig("dxl_quadruped").read_text()).replace("watchdog_ms = 100", "watchdog_ms = 1000")
    path = tmp_path / "slow.toml"
    path.write_text(text)
    return load_rig(path)


def bus_goals(bus) -> list[list[int]]:
    """Every goal the bus's servos are written, in order, one row per write of all of them."""
    rows: list[list[int]] = []
    servos = bus.servos
    addr = servos[0].model.reg("goal_position").addr
    for s in servos:
        write = s.bus_write

        def bus_write(a: int, data: bytes, write=write, s=s):
            if a == addr:
                if not rows or len(rows[-1]) == len(servos):
                    rows.append([])
                rows[-1].append(int.from_bytes(data[:4], "little", signed=True))
            return write(a, data)
        s.bus_write = bus_write
    return rows


@pytest.mark.slow
@pytest.mark.dynamixel
def test_on_the_bus_a_speed_up_the_slow_servos_cannot_follow_is_refused(tmp_path, stream_clock):
    slow = slow_rig(tmp_path, 3.0)
    said: list[str] = []

    def stream(script):
        (bus,), drivers = rig_on_emulated_buses(slow, instant=True)
        goals = bus_goals(bus)
        p = Performer(Engine(slow.figure, gait="walk", period=4.0, rate_hz=RATE), Inbox(),
                      SpeedCheck(Safety(slow, RATE)), frames=170, say=said.append)
        script = dict(script)

        def frames():
            for i, f in enumerate(p):
                yield f
                for c in script.pop(i, ()):
                    p.inbox.put(c, "osc")
        with Stream(slow, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.1)) as s:
            s.open()
            result = s.run(frames())
        return result, s, np.array(goals)
    result, s, goals = stream({40: [Command.make("period", 1.5)]})
    assert result.reason == "end" and result.frames == 170, result.message
    assert len(said) == 1 and said[0].startswith("refused period 1.5 (osc) before frame 41: joint ")
    assert said[0].endswith("its servo's limit is 2.99 rad/s")  # 3 rad/s in whole ticks per frame
    assert not s.arrays()["slewed"].any()  # no frame sent needed the slew cap (the soft start may)
    plain, _, goals_plain = stream({})
    assert np.array_equal(goals, goals_plain)    # the servos saw the run without the command
    steps = np.abs(np.diff(goals[s.ramp_slots:], axis=0))
    assert steps.max() <= s.safety.cap.min()


FASTER = """points = [[0.0, 0.0], [2.0, 0.0]]
[[speed]]
s_m = 0.0
v_mps = 0.02
[[speed]]
s_m = 0.06
v_mps = 0.02
[[speed]]
s_m = 0.1
v_mps = 0.1
"""


def test_a_walk_the_servos_cannot_follow_comes_to_a_controlled_stop(tmp_path):
    """On servos slowed to 3.5 rad/s a 3.5 s walk along a path that speeds up fails the check of its
    third block: the performer stops instead, from that block's first frame (128); every frame handed
    out passes the check, and the engine settles."""
    slow = slow_rig(tmp_path, 3.5)
    path = tmp_path / "faster.toml"
    path.write_text(FASTER)
    said: list[str] = []
    rec = Recorder(slow.figure.joint_names, slow.figure.leg_names, RATE)
    check = SpeedCheck(Safety(slow, RATE))

    def engine():
        return Engine(slow.figure, gait="walk", period=3.5, rate_hz=RATE, path=str(path))
    p = Performer(engine(), Inbox(), check, recorder=rec, frames=500, say=said.append)
    q = perform(p, {})
    assert len(said) == 1 and said[0].startswith("the walk cannot go on at frame 128: joint ")
    assert said[0].endswith("; stopping")
    assert commands_of(rec) == [(128, "performer", '["stop"]')]
    e = engine()
    want = engine_q(e, 128, {})
    e.stop()
    assert np.abs(q - np.vstack([want, engine_q(e, 372, {})])).max() <= 1e-12
    assert check(None, q, 0) is None and len(q) == 500 and e.settled


def test_finish_stops_the_walk_into_the_rest_posture_refuses_commands_and_ends_there(rig):
    said: list[str] = []
    asked = []
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)), stop_when=lambda: bool(asked),
                  say=said.append)
    out = []
    for i, frame in enumerate(p):
        out.append(frame.q.copy())
        if i == 59:
            asked.append(True)
        if i == 80:
            p.inbox.put(Command.make("speed", 0.02), "api")
        assert i < 60 + 60 * RATE  # ends: bounded
    e = walk(rig)
    want = engine_q(e, 60, {})
    bound_s = e.rest_time_bound_s()
    e.rest()
    rest = []
    while not e.posed:
        rest.append(e.step().q.copy())
    q = np.array(out)
    assert p.finale == 60 and len(q) - 60 >= len(rest) and len(q) - 60 - len(rest) < e.block_frames
    assert len(rest) <= bound_s * RATE
    assert np.abs(q[:60 + len(rest)] - np.vstack([want, rest])).max() <= 1e-12
    assert np.abs(q[-1] - rest[-1]).max() <= 1e-12          # the frames end holding the rest posture
    assert said[0].startswith("controlled stop from frame 60: at rest within ")
    assert said[1] == "refused speed 0.02 (api) before frame 81: a controlled stop is under way"


def paced(performer: Performer, script: dict[int, list[Command]], period_s: float = 0.01) -> np.ndarray:
    """`perform` with `period_s` between frames, as a stream would (the background's jobs need time)."""
    out = []
    for i, frame in enumerate(performer):
        out.append(frame.q.copy())
        for c in script.get(i, ()):
            performer.inbox.put(c, "api")
        time.sleep(period_s)
    return np.array(out)


def test_in_the_background_a_command_takes_effect_at_the_frame_it_was_prepared_for(rig):
    said: list[str] = []
    rec = Recorder(rig.figure.joint_names, rig.figure.leg_names, RATE)
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)), recorder=rec, frames=260, background=True,
                  say=said.append)
    q = paced(p, {30: [Command.make("period", 3.0)], 100: [Command.make("period", 0.6)],
                  160: [Command.make("speed", 0.01), Command.make("speed", 0.02)]})
    (k1, src, text), (k2, _, text2) = commands_of(rec)
    assert text == '["period", 3.0]' and src == "api" and 31 < k1 < 100
    assert text2 == '["speed", 0.02]' and 161 < k2 < 260  # the newer speed replaced the one waiting
    assert len(said) == 1 and said[0].startswith("refused period 0.6 (api) before frame ")
    assert np.abs(q - engine_q(walk(rig), 260, {k1: {"period": 3.0}, k2: {"speed": 0.02}})).max() <= 1e-12


def test_a_command_is_walked_through_once(rig, monkeypatch):
    """The servo-speed check of a command rides on the engine's own walk-through of it (Engine.command's
    `watch`): one walk of the longer of the two spans — the engine's (1.25 old + 1.25 new periods for a
    speed) and the performer's (its block and PROBE_PERIODS new periods and one old past it) — whose
    frames the engine keeps: the block after the command is the walk's, not computed again, nor are
    the frames stepped over to the command (the snapshot holds the block they are in)."""
    p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)))
    for _ in range(20):
        next(p)
    computed = [0]
    real = Engine._compute_block

    def compute(self, k0, n):
        computed[0] += n
        return real(self, k0, n)
    monkeypatch.setattr(Engine, "_compute_block", compute)
    assert p.command(Command.make("speed", 0.03), "api")
    block = p.engine.block_frames
    span = block + math.ceil((PROBE_PERIODS * 2.5 + 2.5) * RATE)
    assert span <= computed[0] < span + block      # the walk, in blocks, and nothing more


def test_without_a_rig_a_late_command_is_waited_for_at_its_frame_with_a_rig_prepared_again_further(rig):
    """`late_waits` (no rig: only a display follows): the command prepared for the next frame but one
    (`lead_margin=0`, frames taken unpaced: its preparation always late) is waited for and takes effect
    at that frame, prepared once; without it (a rig's performer) it is prepared again further ahead
    (here, unpaced, until the frames end)."""
    def command_frames(late_waits: bool) -> tuple[list[int], np.ndarray]:
        rec = Recorder(rig.figure.joint_names, rig.figure.leg_names, RATE)
        p = Performer(walk(rig), Inbox(), SpeedCheck(Safety(rig, RATE)), recorder=rec, frames=120, background=True,
                      lead_margin=0.0, late_waits=late_waits)
        q = []
        for i, frame in enumerate(p):
            q.append(frame.q.copy())
            if i == 20:
                p.inbox.put(Command.make("speed", 0.03), "api")
        return [k for k, _, _ in commands_of(rec)], np.array(q)

    ks, q = command_frames(True)
    assert ks == [22]                     # submitted before frame 21, for frame 21 + 1
    assert np.abs(q - engine_q(walk(rig), 120, {22: {"speed": 0.03}})).max() <= 1e-12
    ks, _ = command_frames(False)
    assert 22 not in ks and all(k > 22 for k in ks)
