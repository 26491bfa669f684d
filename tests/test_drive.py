"""`poda drive`: the engine driven live (commands through the input hook, here the Python API's inbox),
with and without a rig; Ctrl-C on a walking puppet on the emulated bus is a controlled stop — the
feet planted and the body at rest (the goals the servos hold) before torque goes off, within the bound
printed at the start, exit 130 — and a second Ctrl-C turns torque off at once. Times are measured on
the bus's side."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import signal
import socket
import struct
import threading
import time
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

from poda_hw.bridge.recording import load
from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.cli import _drivers as drivers_cli
from poda_hw.cli import drive, main
from poda_hw.live import apart, performer
from poda_hw.live.commands import Command
from poda_hw.live.performance import Performance, check_rerun
from poda_hw.live.script import Script, run_script
from poda_hw.locomotion.engine import Engine
from tests.conftest import shipped_figure


def scripted(monkeypatch, script: list[tuple[str, tuple]]) -> None:
    """`poda drive`'s input is `script` (kind, args), put in its inbox before the first frame."""
    @contextlib.contextmanager
    def live_input(spec, inbox, engine):
        for kind, args in script:
            inbox.put(Command.make(kind, *args), "api")
        yield ["input: a test script"]
    monkeypatch.setattr(drive, "live_input", live_input)


def run_cli(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    RUNNING.set()
    try:
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            code = main(argv)
    finally:
        RUNNING.clear()
    return code, err.getvalue()


def test_drive_without_a_rig_applies_and_records_commands_and_refuses_in_one_line(tmp_path, monkeypatch):
    scripted(monkeypatch, [("period", (3.0,)), ("gait", ("nosuch",)), ("speed", (0.02,))])
    out = tmp_path / "drive.npz"
    # 6 s: the three commands are prepared in the background one after another; on a loaded machine
    # (a fresh clone's suite at load 6) the last was taken only at frame 150
    code, err = run_cli(["drive", "servo_quadruped", "--seconds", "6", "--period", "2.5", "--rate", "50",
                         "--record", str(out)])
    assert code == 0, err
    refused = [line for line in err.splitlines() if line.startswith("refused")]
    assert len(refused) == 1 and re.match(r"refused gait nosuch \(api\) before frame \d+: unknown gait 'nosuch'",
                                          refused[0]) and "Ctrl-C: a controlled stop" in err
    rec = load(out)
    assert list(rec.command_json) == ['["period", 3.0]', '["speed", 0.02]']
    k1, k2 = rec.command_frame  # prepared in the background, each for a frame ahead
    assert 0 < k1 < k2 < 300
    e = Engine(shipped_figure("servo_quadruped"), period=2.5, rate_hz=50)
    q = []
    for k in range(300):
        if k == k1:
            e.command(period=3.0)
        if k == k2:
            e.command(speed=0.02)
        q.append(e.step().q)
    assert np.abs(rec.q - np.array(q)).max() <= 1e-12


def test_drive_refuses_a_driver_without_a_rig():
    code, err = run_cli(["drive", "servo_quadruped", "--driver", "null"])
    assert code == 1 and err.count("\n") == 1 and "--driver null: a driver needs a rig" in err


class BusWatch:
    """The emulated buses `poda drive --port emulated` builds, watched from the servos' side: the time
    of the first torque-off write, the goals held then, the present positions."""

    def __init__(self, monkeypatch):
        self.buses: list = []
        self.torque_on = threading.Event()
        self.torque_off_at: float | None = None
        self.goals_at_off: list[int] = []
        self.present_at_off: list[int] = []
        self.goals_first: list[int] = []          # every goal written to the first servo, in order
        build = drivers_cli.emulated_bus

        def keep(*args, **kw):
            bus = build(*args, **kw)
            self.buses.append(bus)
            for s in bus.servos:
                self._watch(bus, s)
            return bus
        monkeypatch.setattr(drivers_cli, "emulated_bus", keep)

    def _watch(self, bus, servo) -> None:
        torque = servo.model.reg("torque_enable").addr
        goal = servo.model.reg("goal_position")
        first = servo is bus.servos[0]
        write = servo.bus_write

        def bus_write(addr: int, data: bytes):
            if first and addr == goal.addr and len(data) >= goal.size:
                self.goals_first.append(int.from_bytes(data[:goal.size], "little", signed=True))
            if addr == torque and data[0] == 1:
                self.torque_on.set()
            if addr == torque and data[0] == 0 and self.torque_on.is_set() and self.torque_off_at is None:
                self.torque_off_at = time.perf_counter()
                self.goals_at_off = [s.goal_ticks for s in bus.servos]
                self.present_at_off = [s.present_ticks for s in bus.servos]
            return write(addr, data)
        servo.bus_write = bus_write


def slack_rig(tmp_path) -> str:
    """dxl_quadruped with a 1 s bus watchdog, not 100 ms (still armed: set-up sends the same
    transactions), for the OSC sessions only: with the frame source in a process of its own and the heap
    frozen, the Ctrl-C and show tests hold the shipped 100 ms, but a session's posture or controlled stop
    still trips it now and then on a loaded machine (2 of 2 runs at load 4: a posture's move begins with
    a ~160 ms engine step, `Engine._begin_move`, that the frame source's child must absorb within a
    block): issue 14, open — these tests check what the commands do, not that."""
    rig_file = tmp_path / "dxl_quadruped.toml"
    rig_file.write_text(resolve_rig("dxl_quadruped").read_text().replace("watchdog_ms = 100", "watchdog_ms = 1000"))
    return str(rig_file)


RUNNING = threading.Event()   # set while run_cli runs: a test thread's SIGINT must not outlive its test


def sigint_while_running(watch: BusWatch) -> None:
    """SIGINT to this process, if `poda drive` still runs with `watch`'s servos on (a thread whose test
    ended early must not interrupt the next test)."""
    if RUNNING.is_set() and watch.torque_off_at is None:
        os.kill(os.getpid(), signal.SIGINT)


def drive_with_sigints(monkeypatch, tmp_path, gaps_s: list[float]) -> tuple[int, str, BusWatch, list[float]]:
    """`poda drive` on the emulated bus, SIGINT sent 1.5 s after torque on and again after each gap;
    (exit, stderr, the watch, the times the signals were sent)."""
    watch = BusWatch(monkeypatch)
    sent: list[float] = []

    def signals():
        if not watch.torque_on.wait(60):
            return
        time.sleep(1.5)
        for gap in [0.0, *gaps_s]:
            time.sleep(gap)
            sent.append(time.perf_counter())
            sigint_while_running(watch)
    t = threading.Thread(target=signals, daemon=True)
    t.start()
    code, err = run_cli(["drive", "servo_quadruped", "--rig", "dxl_quadruped", "--port", "emulated", "--period",
                         "2.5", "--rate", "50", "--soft-start", "0.2", "--preflight", "1",
                         "--record", str(tmp_path / "drive.npz")])
    t.join(5)
    return code, err, watch, sent


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_ctrl_c_is_a_controlled_stop_the_feet_planted_before_torque_off(monkeypatch, tmp_path):
    code, err, watch, sent = drive_with_sigints(monkeypatch, tmp_path, [])
    assert code == 130, err
    assert len(sent) == 1 and watch.torque_off_at is not None
    took_s = watch.torque_off_at - sent[0]
    bound_s = float(re.search(r"controlled stop \(.*\) within ([\d.]+) s", err).group(1))
    assert 0.5 < took_s <= bound_s + 0.5, (took_s, bound_s)  # + the stop's frames computed once at the signal
    rec = load(tmp_path / "drive.npz")
    assert rec.settings["stream"]["reason"] == "SIGINT" and "controlled stop" in rec.settings["stream"]["message"]
    assert list(rec.command_json) == ['["posture", "rest"]'] and list(rec.command_source) == ["signal"]
    assert rec.contact[-1].all()                            # every foot planted
    perf = Performance.of(rec, "drive.npz")                 # the run again: it ends at the rest posture
    e = perf.engine()
    last = list(run_script(e, perf.script, perf.frame_count))[-1]
    assert e.posed and e.state().posture == "rest" and np.abs(last.q - rec.q[-1]).max() <= 1e-9
    rig = load_rig("dxl_quadruped")
    assert watch.goals_at_off == list(rec.cmd_ticks[-1])    # the servos hold the settled pose's goals
    assert np.array_equal(rec.cmd_ticks[-1], np.rint(rig.ticks(rec.q[-1])).astype(int)) or \
        np.abs(rec.cmd_ticks[-1] - rig.ticks(rec.q[-1])).max() <= 0.5
    assert np.abs(np.array(watch.present_at_off) - watch.goals_at_off).max() <= 20  # and have reached them
    print(f"controlled stop: {took_s:.2f} s (bound {bound_s:.2f} s)")


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_a_second_ctrl_c_turns_torque_off_at_once(monkeypatch, tmp_path):
    code, err, watch, sent = drive_with_sigints(monkeypatch, tmp_path, [0.5])
    assert code == 130, err
    assert len(sent) == 2 and watch.torque_off_at is not None
    took_s = watch.torque_off_at - sent[1]
    assert took_s <= 0.1, took_s
    rec = load(tmp_path / "drive.npz")
    assert rec.settings["stream"]["reason"] == "SIGINT" and "controlled" not in rec.settings["stream"]["message"]
    print(f"second Ctrl-C to torque off: {took_s * 1e3:.1f} ms")


def inputs_opened(monkeypatch) -> list:
    """The inputs `poda drive` opens (poda_hw.live.inputs), kept as they open: a test's client reads an
    OSC server's address from them."""
    opened: list = []
    real = drive.open_input

    def open_input(*args, **kw):
        opened.append(real(*args, **kw))
        return opened[-1]
    monkeypatch.setattr(drive, "open_input", open_input)
    return opened


def drive_over_osc(session, tmp_path, out, walk_flags: list[str]) -> tuple[int, str]:
    """`poda drive servo_quadruped` on the emulated (slack) rig at 50 Hz with OSC input, recording to
    `out`, while `session()` (a test's OSC client) runs in a thread; (exit, stderr)."""
    t = threading.Thread(target=session, daemon=True)
    t.start()
    code, err = run_cli(["drive", "servo_quadruped", "--rig", slack_rig(tmp_path), "--port", "emulated", *walk_flags,
                         "--rate", "50", "--soft-start", "0.2", "--preflight", "1", "--input", "osc:127.0.0.1:0",
                         "--record", str(out)])
    t.join(10)
    return code, err


def osc(address: str, *args: float | str) -> bytes:
    """An OSC 1.0 message (floats as f, strings as s; spec: opensoundcontrol.org, OSC 1.0)."""
    def padded(b: bytes) -> bytes:
        return b + b"\0" * (4 - len(b) % 4)
    tags = "," + "".join("s" if isinstance(a, str) else "f" for a in args)
    body = b"".join(padded(a.encode()) if isinstance(a, str) else struct.pack(">f", a) for a in args)
    return padded(address.encode()) + padded(tags.encode()) + body


@pytest.mark.slow
@pytest.mark.live
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_an_osc_session_steers_the_puppet_on_the_emulated_bus(monkeypatch, tmp_path):
    """`poda drive --input osc:127.0.0.1:0` on the emulated bus: speed, period and stop sent over UDP each
    take effect (the commands table, from osc, in order), the bus holds the last goal recorded, and
    Ctrl-C after the stop ends with torque off, exit 130."""
    pytest.importorskip("pythonosc", reason="pythonosc not installed: pip install 'poda_hw[live]'")
    watch = BusWatch(monkeypatch)
    opened = inputs_opened(monkeypatch)

    def session():
        if not watch.torque_on.wait(60):
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for dgram in (osc("/poda/speed", 0.02), osc("/poda/period", 3.0), osc("/poda/stop")):
            time.sleep(1.0)
            sock.sendto(dgram, opened[0].address)
        time.sleep(5.0)
        sigint_while_running(watch)
        sock.close()
    out = tmp_path / "osc.npz"
    code, err = drive_over_osc(session, tmp_path, out, ["--period", "2.5"])
    assert code == 130, err
    assert "OSC on udp 127.0.0.1:" in err
    rec = load(out)
    got = [(str(s), json.loads(str(j))) for s, j in zip(rec.command_source, rec.command_json)]
    assert got[:3] == [("osc", ["speed", pytest.approx(0.02)]), ("osc", ["period", 3.0]), ("osc", ["stop"])], err
    assert np.all(np.diff(rec.command_frame) > 0)
    assert watch.goals_at_off == list(rec.cmd_ticks[-1]) and rec.contact[-1].all()


@pytest.mark.dynamixel
@pytest.mark.parametrize("rig", [[], ["--rig", "dxl_quadruped", "--port", "emulated"]])
def test_an_estop_ends_the_run_at_once_with_exit_4(monkeypatch, rig):
    scripted(monkeypatch, [("estop", ())])
    watch = BusWatch(monkeypatch)
    code, err = run_cli(["drive", "servo_quadruped", "--period", "2.5", "--rate", "50", *rig])
    assert code == 4, err
    assert "stopped by an e-stop from api" in err and "Traceback" not in err
    assert all(not s.torque_enabled for b in watch.buses for s in b.servos)


@pytest.mark.dynamixel
@pytest.mark.parametrize("rig", [[], ["--rig", "dxl_quadruped", "--port", "emulated"]])
def test_with_a_rig_the_frames_ahead_and_the_command_lead_are_the_watchdogs_without_the_least(monkeypatch, rig):
    """With a rig the child computes AHEAD_S of frames ahead and commands are prepared LEAD_MARGIN × their
    cost ahead, a late one prepared again (the bus watchdog's margins); without one (a display only) two
    frames ahead, and a command prepared for its expected end, a late one waited for."""
    seen: list[tuple[int, float, bool]] = []

    class Seen(apart.Apart):
        def __init__(self, p, **kw):
            super().__init__(p, **kw)
            seen.append((self._depth, p.lead_margin, p.late_waits))
    monkeypatch.setattr(drive, "Apart", Seen)
    scripted(monkeypatch, [("estop", ())])
    code, err = run_cli(["drive", "servo_quadruped", "--period", "2.5", "--rate", "50", *rig])
    assert code == 4, err
    assert seen == ([(math.ceil(apart.AHEAD_S * 50), performer.LEAD_MARGIN, False)] if rig else [(2, 1.0, True)])


SESSION = [(1.0, "/poda/start", ()), (1.0, "/poda/speed", (0.03,)), (1.5, "/poda/turn", (4.0,)),
           (2.0, "/poda/gait", ("walk",)), (2.0, "/poda/posture", ("sit",)), (12.0, "/poda/posture", ("stand",)),
           (8.0, "/poda/stop", ())]


@pytest.mark.slow
@pytest.mark.live
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_a_scripted_osc_session_drives_the_puppet_and_the_bus_goals_follow_each_command(monkeypatch, tmp_path):
    """issue 14's "done when": `poda drive servo_quadruped --rig dxl_quadruped --port emulated --input osc`
    follows a session a separate OSC client sends (start, speed, turn, gait, sit, stand, stop). Each
    command takes effect (the commands table, from osc, in order; the trot→walk change within the
    XL430s' speed, its transfers stretched over the phase shift), none is refused; the goals the emulated servo received
    are the frames sent; a re-run of the recorded performance gives those frames; and each command
    (but start and stop, which a walking or standing puppet already does) changes the goals from the run
    without it."""
    pytest.importorskip("pythonosc", reason="pythonosc not installed: pip install 'poda_hw[live]'")
    from pythonosc.udp_client import SimpleUDPClient
    watch = BusWatch(monkeypatch)
    opened = inputs_opened(monkeypatch)

    def session():
        if not watch.torque_on.wait(60):
            return
        client = SimpleUDPClient(*opened[0].address)
        for gap, address, args in SESSION:
            time.sleep(gap)
            client.send_message(address, list(args))
        time.sleep(9.0)
        sigint_while_running(watch)
    out = tmp_path / "session.npz"
    code, err = drive_over_osc(session, tmp_path, out, ["--gait", "trot"])
    assert code == 130, err
    rec = load(out)
    got = [(str(s), json.loads(str(j))) for s, j in zip(rec.command_source, rec.command_json)]
    # every command takes effect, the gait change too (its transfers stretched over the phase shift)
    want = [["start"], ["speed", pytest.approx(0.03)], ["turn", 4.0], ["gait", "walk"], ["posture", "sit"],
            ["posture", "stand"], ["stop"]]
    assert [c for s, c in got if s == "osc"] == want, err
    assert not [line for line in err.splitlines() if line.startswith("refused")], err
    assert got[-1] == ("signal", ["posture", "rest"])
    # the bus: the first servo's goals are the stream's, frame by frame (after the soft start's)
    sent = [int(g) for g in rec.cmd_ticks[:, 0]]
    assert watch.goals_first[-len(sent):] == sent
    # the frames are the commands' (re-run), and each command changes the goals
    perf = Performance.of(rec, "session.npz")
    q, worst = check_rerun(rec, perf, "session.npz")
    assert worst <= 1e-9
    rig = load_rig("dxl_quadruped")
    index = {int(k): r for r, k in enumerate(rec.frame_index)}
    for i, cue in enumerate(perf.script.cues):
        if cue.command.kind in ("start", "stop") or cue.source != "osc":
            continue    # a walking puppet starting, a standing one stopping: nothing to change
        without = Script(perf.script.cues[:i])
        ref = [f.q for f in run_script(perf.engine(), without, cue.frame + 150)][cue.frame:]
        differ = [k for k, qk in enumerate(ref, cue.frame) if k in index and
                  np.any(np.rint(rig.ticks(qk)) != np.rint(rig.ticks(rec.q[index[k]])))]
        assert differ and differ[0] - cue.frame < 150, (cue.command, "the goals did not change")


def twin_moved(err: str) -> tuple[float, float]:
    """(body, least foot) horizontal travel (m) from the twin's last line."""
    m = re.search(r"MuJoCo twin: the body moved ([\d.]+) m, the feet ([\d.]+)-[\d.]+ m, .* upright [\d.]+$", err,
                  re.MULTILINE)
    assert m and "FELL" not in err, err
    return float(m.group(1)), float(m.group(2))


@pytest.mark.slow
@pytest.mark.parametrize("rig", [[], ["--rig", "dxl_quadruped", "--port", "emulated"]], ids=["engine", "emulated-bus"])
@pytest.mark.realtime
def test_the_twin_walks_with_the_drive(rig):
    """`poda drive --twin`: without a rig the engine's frames drive a MuJoCo model of the figure; with
    the emulated rig its physics moves the emulated servos (in a process of their own, on ptys) and
    the stream reads them back. Either way the twin walks: its body and every foot move forward
    (3 s at 0.03 m/s: 0.09 m commanded), it stays up, and the run ends with exit 0."""
    pytest.importorskip("mujoco", reason="mujoco not installed: pip install 'poda_hw[sim]'")
    code, err = run_cli(["drive", "servo_quadruped", "--seconds", "3", "--rate", "50", "--twin", *rig,
                         # with the rig's 100 ms bus watchdog: real-time where permitted, as a show would run
                         *(["--soft-start", "0.2", "--preflight", "1", "--realtime", "20"] if rig else [])])
    assert code == 0, err
    body_m, foot_m = twin_moved(err)
    assert 0.04 < body_m < 0.2 and foot_m > 0.03, err
    if rig:
        assert "MuJoCo twin of servo_quadruped moves the emulated servos" in err


def test_the_twin_needs_emulated_servos():
    code, err = run_cli(["drive", "servo_quadruped", "--rig", "dxl_quadruped", "--port", "/dev/null", "--twin"])
    assert code == 1 and err.count("\n") == 1 and "--twin: the twin moves emulated servos" in err, err
