"""The bus held safely (issue 13): one process per port, hardware errors on servos that hold still,
baud rates the servo models support, late replies never taken for another instruction's answer.
Bus-side facts are measured from the emulator's side."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.bridge.safety import Safety
from poda_hw.bridge.stream import EXIT_FAULT, Stream, StreamOptions
from poda_hw.drivers.base import BusFault, BusSpec, ServoSpec
from poda_hw.drivers.models import MODELS
from poda_hw.drivers.registry import load_driver
from poda_hw.errors import ConfigError, PodaError
from poda_hw.sim.bus import EmulatedBus
from tests.conftest import emulated_bus, rig_on_emulated_buses

POD = Path(sys.executable).with_name("poda")
RATE = 50.0


# -- item 4: the port is one process's -------------------------------------------------------------------

def watch_goals(servo) -> list[tuple[str, int]]:
    """Log, in the bus's order, what `servo` is written: ("goal", ticks) or ("torque", 0|1)."""
    log: list[tuple[str, int]] = []
    goal, torque = servo.model.reg("goal_position").addr, servo.model.reg("torque_enable").addr
    write = servo.bus_write

    def bus_write(addr: int, data: bytes):
        if addr == goal:
            log.append(("goal", int.from_bytes(data[:4], "little", signed=True)))
        elif addr == torque:
            log.append(("torque", data[0]))
        return write(addr, data)

    servo.bus_write = bus_write
    return log


def wait_for(cond, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.01)
    return False


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.dynamixel
def test_a_second_process_on_a_streaming_port_is_refused_and_sends_nothing(tmp_path):
    rig = load_rig("dxl_quadruped")
    ids = [s.id for s in rig.buses[0].servos]
    cap = Safety(rig, RATE).cap
    # a copy: calibrate's output would land beside it; no bus watchdog, so that a stall of this busy
    # machine's CPU does not end the first stream (and free the port) before the others try it
    rig_copy = tmp_path / "dxl_quadruped.toml"
    rig_copy.write_text(resolve_rig("dxl_quadruped").read_text().replace("watchdog_ms = 100", "watchdog_ms = 0"))
    first_err = tmp_path / "first.err"
    with emulated_bus(rig.buses[0], instant=True, capture=1_000_000) as bus:
        pty = bus.open_pty()
        with first_err.open("w") as err:
            first = subprocess.Popen([str(POD), "walk", "servo_quadruped", "--rig", str(rig_copy), "--port", pty,
                                      "--seconds", "0", "--preflight", "3", "--period", "2.5", "--rate", str(RATE),
                                      "--soft-start", "0.1"], stdout=subprocess.DEVNULL, stderr=err)
        try:
            assert wait_for(lambda: all(bus.servo(i).torque_enabled for i in ids), 120.0), \
                first_err.read_text() if first.poll() is not None else "torque never came on"
            logs = {i: watch_goals(bus.servo(i)) for i in ids}
            time.sleep(0.3)  # streaming now
            seen = len(bus.requests())
            seconds = [
                ["walk", "servo_quadruped", "--rig", str(rig_copy), "--port", pty, "--seconds", "1"],
                ["scan", "--port", pty, "--ids", "1-3"],
                ["calibrate", str(rig_copy), "--port", pty, "--yes"],
            ]
            for argv in seconds:
                assert first.poll() is None, first_err.read_text()  # the first stream still holds the port
                second = subprocess.run([str(POD), *argv], capture_output=True, text=True, timeout=60)
                lines = second.stderr.strip().splitlines()
                assert second.returncode == 1, (argv, second.stderr)
                assert len(lines) == 1 and pty in lines[0] and "in use" in lines[0], (argv, second.stderr)
                assert f"process {first.pid}" in lines[0] and "walk" in lines[0]
            instructions = {p[7] for p in bus.requests()[seen:]}  # 2.0: FF FF FD 00 ID LEN LEN INST
            streaming = all(bus.servo(i).torque_enabled for i in ids)
            first.send_signal(signal.SIGINT)
            rc = first.wait(30)
        finally:
            if first.poll() is None:
                first.kill()
    assert rc == 130, first_err.read_text()
    assert streaming
    assert instructions <= {0x8A, 0x83}, instructions  # only the first stream's fast sync read / sync write
    assert not (tmp_path / "dxl_quadruped.calibration.json").exists()
    for k, i in enumerate(ids):
        log = logs[i]
        off = log.index(("torque", 0))  # the first stream's own end, after SIGINT
        goals = np.array([v for what, v in log[:off] if what == "goal"])
        assert not any(what == "torque" for what, _ in log[:off]), log[:off]
        assert len(goals) > 10 and np.abs(np.diff(goals)).max() <= cap[k], (i, np.abs(np.diff(goals)).max())


@pytest.mark.dynamixel
def test_the_emulators_own_fd_does_not_keep_the_first_client_out():
    spec = BusSpec("main", "dynamixel", "", 1_000_000, "2.0",
                   (ServoSpec(1, MODELS["XL430-W250"], 1024, 3072, "j1"),), latency_timer_ms=1)
    with EmulatedBus("2.0", {1: "XL430-W250"}, instant=True) as bus:
        spec = dataclasses.replace(spec, port=bus.open_pty())
        for _ in range(2):  # opened, closed, opened again by the same process (and by a next one)
            drv = load_driver("dynamixel")(spec)
            drv.open()
            assert [i.id for i in drv.scan([1, 2])] == [1]
            other = load_driver("dynamixel")(spec)
            with pytest.raises(PodaError, match="in use"):
                other.open()
            drv.close()


# -- item 7: a hardware error on a servo that holds still -------------------------------------------------

@pytest.mark.parametrize("rig_name", [pytest.param("dxl_quadruped", marks=pytest.mark.dynamixel),
                                      pytest.param("ax_hexapod", marks=pytest.mark.dynamixel),
                                      pytest.param("sts_quadruped", marks=pytest.mark.feetech)])
@pytest.mark.realtime
def test_an_overload_on_a_servo_holding_still_stops_the_run_naming_it(rig_name):
    rig = load_rig(rig_name)
    servo = rig.buses[0].servos[2]
    buses, drivers = rig_on_emulated_buses(rig, instant=True, faults=f"error={servo.id}:0x20@0.8")
    still = [SimpleNamespace(index=k, t=k / RATE, q=rig.figure.reference_q) for k in range(int(1.5 * RATE))]
    with Stream(rig, drivers, StreamOptions(rate_hz=RATE, soft_start_s=0.2)) as s:  # no --health-every
        s.open()
        result = s.run(still)
    summary = "\n".join(s.summary(result))
    assert result.exit_code == EXIT_FAULT
    assert f"servo {servo.id} ({servo.joint})" in result.message
    assert "servo reported an error 0x20 (overload)" in result.message
    assert "bus faults: 0" not in summary and s.faults.total > 0
    assert not any(x.torque_enabled for b in buses for x in b.servos)


# -- the baud a rig gives must be one its servo models support ---------------------------------------------

@pytest.mark.parametrize("rig_name, baud", [("dxl_quadruped", "500_000"), ("ax_hexapod", "4_000_000"),
                                            ("sts_quadruped", "19200")])
def test_a_baud_the_servo_model_does_not_support_is_refused_at_load(tmp_path, rig_name, baud):
    text = resolve_rig(rig_name).read_text()
    path = tmp_path / f"{rig_name}.toml"
    path.write_text(text.replace("baud = 1_000_000", f"baud = {baud}"))
    line = 1 + text.splitlines().index("baud = 1_000_000")
    with pytest.raises(ConfigError) as e:
        load_rig(path)
    problems = [str(p) for p in e.value.problems]
    assert any(p.startswith(f"{path}:{line}: ") and "baud" in p and "supports" in p for p in problems), problems


def test_every_model_supports_the_shipped_rigs_baud():
    # every wire protocol's rigs at 1 Mbps but the LX-16A's, which speaks 115 200 baud only
    assert all(1_000_000 in m.bauds for m in MODELS.values() if m.protocol != "lx16a")
    assert MODELS["LX-16A"].bauds == (115_200,) and load_rig("lx16a_hexapod").buses[0].baud == 115_200


# -- late replies ----------------------------------------------------------------------------------------

#: the late-reply buses' latency timer (ms): a reply window of 2 × 20 + 2 ms plus the packet's bytes (~42 ms,
#: the SDK drivers' formula, drivers/sdkbus.py) instead of ~4 ms at the shipped rigs' 1 ms
LATENCY_MS = 20
#: how late a status comes (ms): after its window (~42 ms) and before the driver's drain after the timeout
#: has been quiet for one more window (~84 ms). Each side has ~21 ms to spare, so a worker descheduled for
#: a few ms on a loaded machine neither reads the late status inside its window nor misses it in the drain
#: (at 1 ms and 6 ms late the margins were ~2 ms: under load the status was read as on time)
LATE_MS = 63


def late_bus(protocol: str, model: str, faults: str):
    bus = EmulatedBus(protocol, {1: model, 2: model}, instant=True, faults=faults)
    bus.step(0.0)
    m = MODELS[model]
    servos = tuple(ServoSpec(i, m, m.centre_ticks - m.ticks // 4, m.centre_ticks + m.ticks // 4, f"j{i}")
                   for i in (1, 2))
    driver = "feetech" if protocol in ("sts", "scs") else "dynamixel"
    spec = BusSpec("main", driver, "emulated", 1_000_000, protocol, servos, latency_timer_ms=LATENCY_MS)
    drv = load_driver(driver)(spec, serial_factory=bus.serial)
    drv.open()
    return bus, drv


@pytest.mark.dynamixel
@pytest.mark.realtime
def test_a_late_reply_is_not_taken_for_the_next_ping():
    # servo 1's second status (identify's firmware read) comes LATE_MS late, after its window, and
    # so does the third (the next identify's ping): the stale firmware status came first in that
    # ping's window, and the ping read its CRC as the model number
    bus, drv = late_bus("2.0", "XL430-W250", f"late=1:{LATE_MS}:2,late=1:{LATE_MS}:3")
    try:
        with pytest.raises(BusFault) as e:
            drv.identify()
        assert (e.value.kind, e.value.servo_id) == ("timeout", 1)
        assert [i.model for i in drv.identify()] == ["XL430-W250", "XL430-W250"]  # not "model 46894"
        assert bus.stats["late"] == 2
    finally:
        drv.close()


@pytest.mark.parametrize("protocol, model", [pytest.param("1.0", "AX-12A", marks=pytest.mark.dynamixel),
                                             pytest.param("sts", "STS3215", marks=pytest.mark.feetech)])
def test_scan_finds_a_servo_whose_ping_answer_came_late(protocol, model):
    bus, drv = late_bus(protocol, model, f"late=1:{LATE_MS}")
    try:
        assert [(i.id, i.model) for i in drv.scan([1, 2, 3])] == [(1, model), (2, model)]
    finally:
        drv.close()


@pytest.mark.parametrize("text", ["late=1", "late=1:x", "late=1:5:0", "late=300:5", "late=1:nan"])
def test_a_bad_late_fault_is_named(text):
    from poda_hw.sim.faults import FaultSpec
    with pytest.raises(PodaError, match="late"):
        FaultSpec.parse(text)
