"""SIGINT and SIGTERM mid-stream: `poda walk --rig --port <pty>` in a subprocess, the emulated bus served
by this test. Torque goes off on every servo soon after the signal, the exit status is 128 + signal, and
the recording holds every frame up to the last one sent. How soon torque goes off is bench/'s to measure:
here a generous bound only guards against a hang."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from poda_hw.bridge.recording import load
from poda_hw.bridge.rig import load_rig
from poda_hw.bridge.shutdown import Interrupted, Signals, exit_code
from tests.conftest import emulated_bus

POD = Path(sys.executable).with_name("poda")


def wait_for(cond, timeout_s: float, step_s: float = 0.0005) -> float | None:
    """Seconds until cond() held (None on timeout)."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout_s:
        if cond():
            return time.perf_counter() - t0
        time.sleep(step_s)
    return None


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.dynamixel
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_mid_stream_turns_torque_off_and_keeps_the_recording(tmp_path, signum, code):
    rig = load_rig("dxl_quadruped")
    ids = [s.id for s in rig.buses[0].servos]
    out = tmp_path / "run.npz"
    with emulated_bus(rig.buses[0], instant=True) as bus:
        pty = bus.open_pty()
        proc = subprocess.Popen([str(POD), "walk", "servo_quadruped", "--rig", "dxl_quadruped", "--port", pty,
                                 "--seconds", "0", "--preflight", "3", "--period", "2.5", "--rate", "50",
                                 "--soft-start", "0.1", "--feedback-every", "5", "--record", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert wait_for(lambda: all(bus.servo(i).torque_enabled for i in ids), 30.0) is not None, \
                proc.stderr.read() if proc.poll() is not None else "torque never came on"
            time.sleep(0.6)  # streaming frames now
            proc.send_signal(signum)
            off = wait_for(lambda: not any(bus.servo(i).torque_enabled for i in ids), 10.0)  # hang guard
            rc = proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
        err = proc.stderr.read()
        last_goal = np.array([bus.servo(i).goal_ticks for i in ids])
    assert off is not None, "torque still on 10 s after the signal"
    assert rc == code, err
    assert "Traceback" not in err
    rec = load(out)
    assert rec.settings["stream"]["reason"] == signal.Signals(signum).name
    assert len(rec) > 10
    assert np.array_equal(rec.cmd_ticks[-1], last_goal)  # the last frame sent is the last row
    assert np.all(np.diff(rec.frame_index) >= 1)


def test_signals_outside_the_loop_raise_and_inside_only_flag():
    with Signals() as s:
        with pytest.raises(Interrupted) as e:
            signal.raise_signal(signal.SIGTERM)
        assert e.value.signum == signal.SIGTERM and exit_code(e.value.signum) == 143
    with Signals() as s:
        s.looping = True
        signal.raise_signal(signal.SIGINT)
        assert s.signum == signal.SIGINT
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
