"""`poda jog`: one joint moved by a small angle and back, slowly, torque on for its servo only and off
on every exit; what the builder should see, from the figure and the mounting. On an emulated bus on a pty."""

from __future__ import annotations

import math
import signal
import subprocess
import threading
import time

import pytest

from poda_hw.bridge.rig import load_rig
from poda_hw.cli import main
from poda_hw.sim.bus import EmulatedBus
from tests.test_setup_tools import POD, one_line


def goals_sent(bus: EmulatedBus) -> list[tuple[int, int]]:
    """(id, goal ticks) of every Protocol 2.0 sync write of Goal Position (116) the bus received:
    FF FF FD 00 FE LEN LEN 83 ADDR ADDR DLEN DLEN then ID + 4 bytes per servo."""
    out = []
    for p in bus.requests():
        if p[7] == 0x83 and p[8] | p[9] << 8 == 116:
            for i in range(12, len(p) - 2, 5):
                out.append((p[i], int.from_bytes(p[i + 1:i + 5], "little", signed=True)))
    return out


@pytest.mark.dynamixel
@pytest.mark.parametrize("joint, sid, by, says", [
    ("front_left.hip", 2, 10, "front_left.hip turns +10° about its axis +y (body axes: x forward, y left, z up): "
                              "the servo's horn (shaft +y) turns counter-clockwise as you face it; the "
                              "front_left foot moves up 23 mm, back 8 mm, then back."),  # from 30°
    ("front_right.knee", 6, -8, "turns clockwise as you face it; the front_right foot moves")])
def test_jog_moves_one_servo_by_the_angle_and_back_and_says_which_way(joint, sid, by, says, capsys):
    rig = load_rig("dxl_quadruped")
    with EmulatedBus("2.0", {s.id: s.model.name for s in rig.buses[0].servos}, instant=True, capture=5000) as bus:
        bus.step(0.0)
        j = next(x for x in rig.joints if x.name == joint)
        bus.servo(sid).set_present(round(j.ticks(math.radians(-30 if by < 0 else 30))))
        start = bus.servo(sid).present_ticks
        assert main(["jog", "dxl_quadruped", joint, "--by", str(by), "--speed", "200", "--yes",
                     "--port", bus.open_pty()]) == 0
        out = capsys.readouterr().out
        assert says in out
        goals = goals_sent(bus)
        assert {i for i, _ in goals} == {sid}  # that servo only
        ticks = [g for _, g in goals]
        far = round(j.ticks(math.radians((-30 if by < 0 else 30) + by)))
        assert ticks[0] == start and ticks[-1] == start and (max(ticks) if j.sign * by > 0 else min(ticks)) == far
        assert max(abs(b - a) for a, b in zip(ticks, ticks[1:])) <= j.model.ticks_per_rad * math.radians(200) / 50 + 1
        assert not any(s.torque_enabled for s in bus.servos)
        torque_writes = {p[4] for p in bus.requests() if p[7] == 0x03 and p[8] == 64}
        assert torque_writes == {sid}


@pytest.mark.dynamixel
def test_jog_refuses_a_move_past_the_limits_before_any_torque(capsys):
    with EmulatedBus("2.0", {i: "XL430-W250" for i in range(1, 13)}, instant=True) as bus:
        assert main(["jog", "dxl_quadruped", "front_left.knee", "--by", "-10", "--yes", "--port", bus.open_pty()]) == 1
        line = one_line(capsys)
        assert "--by -10: front_left.knee stands at 0.0°" in line and "limits [0, 150]°" in line and "--by 10" in line
        assert not any(p[7] == 0x03 and p[8] == 64 and p[10] == 1 for p in bus.requests())


@pytest.mark.parametrize("joint, by, why", [
    ("front_left.toe", "5", "JOINT front_left.toe: not a joint of servo_quadruped"),
    ("front_left.knee", "90", "--by: must be in [-45, 45] deg")])
def test_jog_names_a_bad_joint_or_angle(joint, by, why, capsys):
    assert main(["jog", "dxl_quadruped", joint, "--by", by, "--port", "emulated"]) == 1
    assert why in one_line(capsys)


@pytest.mark.slow
@pytest.mark.dynamixel
def test_jog_turns_torque_off_on_sigterm():
    with EmulatedBus("2.0", {i: "XL430-W250" for i in range(1, 13)}, instant=True) as bus:
        proc = subprocess.Popen([str(POD), "jog", "dxl_quadruped", "front_left.hip", "--speed", "2", "--yes",
                                 "--port", bus.open_pty()], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 30
        while bus.servo(2).goal_ticks == 2048 and time.monotonic() < deadline:  # moving off its centre
            time.sleep(0.02)
        assert bus.servo(2).torque_enabled
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        assert "Traceback" not in err
        assert proc.returncode != 0 and not bus.servo(2).torque_enabled  # stopped mid-move, torque off


def test_jog_on_a_maestro_starts_from_the_reference_angle_and_moves_that_channel_only(capsys):
    from poda_hw.cli._drivers import emulated_maestro
    rig = load_rig("maestro_quadruped")
    j = next(x for x in rig.joints if x.name == "front_left.knee")
    maestro = emulated_maestro(rig.buses[0], instant=True)
    seen: dict[int, set[int]] = {ch: set() for ch in range(12)}
    done = threading.Event()

    def watch():  # the pulses each channel sends while the jog runs
        while not done.is_set():
            for ch in seen:
                seen[ch].add(maestro.channel(ch).target_q)
            time.sleep(0.005)
    with maestro:
        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        code = main(["jog", "maestro_quadruped", j.name, "--by", "10", "--speed", "100", "--yes",
                     "--port", maestro.open_pty()])
        done.set()
        watcher.join()
        err = capsys.readouterr().err
        assert code == 0, err
        assert "reports no positions: the servo first jumps to its reference angle, 69.3°" in err
        start_q = 4 * round(j.ticks(rig.figure.reference_q[j.index]))
        far_q = 4 * round(j.ticks(rig.figure.reference_q[j.index] + math.radians(10)))
        assert {start_q, far_q} <= seen[j.id] and max(seen[j.id]) == max(start_q, far_q)
        assert all(seen[ch] == {0} for ch in seen if ch != j.id)  # every other channel stays off
        deadline = time.monotonic() + 2.0  # the emulator reads the pty in its own thread: the last bytes may
        while maestro.channel(j.id).target_q != 0 and time.monotonic() < deadline:  # still be in it
            time.sleep(0.005)
        assert maestro.channel(j.id).target_q == 0  # off at the end
