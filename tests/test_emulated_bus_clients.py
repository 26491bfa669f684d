"""Third-party servo programs from the registry against the emulator over its pty (issue 17, Done-when):
python-st3215 and st3215-bus (Rust) on an STS3215 bus, rustypot (Rust) on STS3215 and XL430, pypot's
protocol 1.0 IO on AX-12A, and the ROBOTIS read_write example's sequence of calls. Each client is used as
its documentation shows; the emulator is the only peer. The clients come with `pip install
'poda_hw[clients]'` (in the dev extra); a missing one skips its test."""

from __future__ import annotations

import time

import pytest

from poda_hw.sim.bus import EmulatedBus
from tests.conftest import needs


def _client(module: str):
    return pytest.importorskip(module, reason=f"{module} not installed: pip install 'poda_hw[clients]'")


def _until(bus: EmulatedBus, key: str, n: int, timeout_s: float = 5.0) -> None:
    """Wait until the bus has counted `n` packets of `key` (a write no status acknowledges)."""
    end = time.monotonic() + timeout_s
    while bus.stats[key] < n:
        assert time.monotonic() < end, f"{key}: {bus.stats[key]} of {n} arrived"
        time.sleep(0.002)


@pytest.fixture
def sts_pty():
    with EmulatedBus("sts", {1: "STS3215", 2: "STS3215"}) as bus:
        bus.step(0.0)  # lock-step: the servos move only by bus.step
        yield bus, bus.open_pty()


@pytest.mark.slow  # ListServos pings ids 0-253, each absent one a timeout: ~13 s
@pytest.mark.feetech
@pytest.mark.realtime
def test_python_st3215_lists_moves_defines_the_middle_and_rotates(sts_pty):
    st3215 = _client("st3215")
    bus, path = sts_pty
    servo = st3215.ST3215(path)
    assert servo.ListServos() == [1, 2]
    assert servo.MoveTo(2, 2500) is True  # speed 2400 steps/s, acc 50: no torque enable before it
    bus.step(2.0)
    assert servo.ReadPosition(2) == 2500 and servo.IsMoving(2) is False
    assert servo.DefineMiddle(2) is True  # Torque Enable 128
    assert servo.ReadPosition(2) == 2048 and servo.ReadCorrection(2) == 452
    assert servo.Rotate(1, 500)[:2] == (0, 0)  # mode 1 (wheel), goal speed 500 steps/s
    bus.step(1.0)
    assert servo.ReadSpeed(1)[0] == 500 and servo.ReadMode(1) == 1 and servo.IsMoving(1) is True


@pytest.mark.feetech
def test_st3215_bus_pings_sync_writes_goals_and_reads_registers(sts_pty):
    st3215_bus = _client("st3215_bus")
    bus, path = sts_pty
    buses = st3215_bus.Buses({"arm": path}, timeout_ms=20)
    assert buses.ping(highest_id=3) == {"arm": [1, 2]}
    buses.write_goals({"arm": {1: 1000, 2: 3000}})
    _until(bus, "sync_write", 1)
    bus.step(2.0)
    assert buses.read_positions([1, 2]) == {"arm": {1: 1000, 2: 3000}}
    assert buses.read_register("Lock", [1, 2]) == {"arm": {1: 1, 2: 1}}
    assert buses.read_register("TorqueEnable", [1]) == {"arm": {1: 1}}  # the goal write turned it on


@pytest.mark.feetech
def test_rustypot_reads_the_factory_registers_and_drives_an_sts3215(sts_pty):
    rustypot = _client("rustypot")
    bus, path = sts_pty
    c = rustypot.Sts3215PyController(path, 1_000_000, 0.1)
    assert c.read_maximum_acceleration(1) == [254]  # address 85 (issue 17 item 7)
    assert c.read_present_position(1) == [0.0]  # rustypot: 2048 ticks is 0 rad
    c.write_goal_position(1, 1.0)
    bus.step(2.0)
    assert c.read_present_position(1)[0] == pytest.approx(1.0, abs=2 * 3.1416 / 4096)
    assert c.read_torque_enable(1) == [True]


@pytest.mark.dynamixel
def test_rustypot_indirect_and_goal_on_an_xl430():
    rustypot = _client("rustypot")
    with EmulatedBus("2.0", {1: "XL430-W250"}, instant=True) as bus:
        c = rustypot.Xl430PyController(bus.open_pty(), 1_000_000, 0.1)
        # Indirect Address 1-4 ← Goal Position's four bytes (issue 17 item 1)
        c.write_raw_data(1, 168, [116, 0, 117, 0, 118, 0, 119, 0])
        c.write_torque_enable(1, True)
        c.write_raw_data(1, 224, list((3000).to_bytes(4, "little")))  # Indirect Data 1-4
        assert bus.servo(1).goal_ticks == 3000
        assert c.read_present_position(1) == [3000]  # rustypot's XL430 positions are raw ticks


@pytest.mark.dynamixel
def test_pypot_scans_an_ax12a_bus_and_sync_writes_goals():
    """pypot's DxlIO (protocol 1.0). pypot flushes the port's output before every packet; on a pty that
    discards what the emulator has not read yet (docs/emulated-bus.md, "Output flush"): one sync write at
    a time here, each seen arriving before the next."""
    pypot_dxl = _client("pypot.dynamixel")
    with EmulatedBus("1.0", {i: "AX-12A" for i in range(1, 5)}, instant=True) as bus:
        io = pypot_dxl.DxlIO(bus.open_pty(), baudrate=1_000_000, use_sync_read=False)
        try:
            assert io.scan(range(1, 7)) == [1, 2, 3, 4]
            assert io.get_model((1, 4)) == ("AX-12", "AX-12")
            io.enable_torque(range(1, 5))  # a sync write too
            _until(bus, "sync_write", 1)
            assert all(bus.servo(i).torque_enabled for i in range(1, 5))
            for k, degrees in enumerate((30.0, -45.0)):
                io.set_goal_position({i: degrees for i in range(1, 5)})
                _until(bus, "sync_write", k + 2)
                assert io.get_present_position((1, 4)) == pytest.approx((degrees, degrees), abs=0.3)
        finally:
            io.close()


@pytest.mark.dynamixel
@pytest.mark.realtime
def test_the_robotis_read_write_example_sequence_over_the_pty():
    """The DynamixelSDK protocol 2.0 read_write example, call for call (e-manual, "Read Write" Python
    tutorial): open the port, set the baud, Torque Enable 1, then for each goal write Goal Position and read
    Present Position until within the moving threshold (20), Torque Enable 0, close — in real time. As
    the example does, a failed read is reported and the loop goes on (a loaded machine can hold the
    emulator's thread past the SDK's ~34 ms reply window now and then)."""
    dxl = needs("dynamixel")
    with EmulatedBus("2.0", {1: "XL430-W250"}) as bus:
        port = dxl.PortHandler(bus.open_pty())
        ph = dxl.PacketHandler(2.0)
        assert port.openPort() and port.setBaudRate(1_000_000)
        try:
            assert ph.write1ByteTxRx(port, 1, 64, 1) == (dxl.COMM_SUCCESS, 0)
            for goal in (1000, 3000):  # DXL_MINIMUM/MAXIMUM_POSITION_VALUE of the example: 0 and 4095
                assert ph.write4ByteTxRx(port, 1, 116, goal) == (dxl.COMM_SUCCESS, 0)
                end = time.monotonic() + 5.0
                while True:
                    present, result, error = ph.read4ByteTxRx(port, 1, 132)
                    assert error == 0 and result in (dxl.COMM_SUCCESS, dxl.COMM_RX_TIMEOUT)
                    if result == dxl.COMM_SUCCESS and abs(goal - present) <= 20:
                        break
                    assert time.monotonic() < end
            assert ph.write1ByteTxRx(port, 1, 64, 0) == (dxl.COMM_SUCCESS, 0)
        finally:
            port.closePort()
